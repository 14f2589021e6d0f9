name: random11-2
wheels:
- x: 0.6095
  y: 0.0
- x: 0.4338
  y: 0.3889
- x: 0.0267
  y: 0.553
- x: -0.3943
  y: 0.4221
- x: -0.6077
  y: -0.043
- x: -0.4369
  y: -0.386
- x: -0.0421
  y: -0.5522
- x: 0.4454
  y: -0.3779
caster_offset: 0.0188
wheel_radius: 0.1102
limits:
  drive_velocity: 1.411
  drive_acceleration: 0.495
  steer_velocity: 1.583
control:
  rate_hz: 75

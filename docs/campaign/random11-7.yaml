name: random11-7
wheels:
- x: 0.7332
  y: 0.0
- x: 0.5516
  y: 0.3664
- x: -0.0717
  y: 0.5535
- x: -0.481
  y: 0.4198
- x: -0.7323
  y: 0.0279
- x: -0.5328
  y: -0.3821
- x: -0.0631
  y: -0.5541
- x: 0.5547
  y: -0.3637
caster_offset: 0.0716
wheel_radius: 0.1069
limits:
  drive_velocity: 0.744
  drive_acceleration: 0.748
  steer_velocity: 1.697
control:
  rate_hz: 50

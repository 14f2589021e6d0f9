name: random11-6
wheels:
- x: 0.4948
  y: 0.0
- x: 0.1919
  y: 0.3321
- x: -0.2951
  y: 0.2892
- x: -0.4944
  y: 0.015
- x: -0.2545
  y: -0.309
- x: 0.2263
  y: -0.3204
caster_offset: 0.0682
wheel_radius: 0.0663
limits:
  drive_velocity: 0.636
  drive_acceleration: 0.361
  steer_velocity: 2.51
control:
  rate_hz: 75

# random7-18, drawn for robot mpo700 (swmrctl sweep); beyond its bounds
name: random7-18
path:
  type: circle
  center:
  - 0.0
  - 0.0
  radius: 0.3416
  start_angle_deg: 10.28
  turns: -0.847
orientation:
  mode: inward
  center:
  - 1.0625
  - 0.6217
timing:
  duration: 3.824
  profile: smooth
  ramp: 1.364

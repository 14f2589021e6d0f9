# random7-18, drawn for robot duo2 (swmrctl sweep); within its bounds
name: random7-18
path:
  type: circle
  center:
  - 0.0
  - 0.0
  radius: 0.4277
  start_angle_deg: 34.57
  turns: 0.922
orientation:
  mode: inward
  center:
  - 1.4295
  - 0.8522
timing:
  duration: 15.929
  profile: smooth
  ramp: 4.961

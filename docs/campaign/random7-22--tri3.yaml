# random7-22, drawn for robot tri3 (swmrctl sweep); within its bounds
name: random7-22
path:
  type: waypoints
  points:
  - - 0.0
    - 0.0
  - - 0.1227
    - -0.0326
  - - 0.2291
    - 0.0205
  - - 0.2346
    - 0.18
orientation:
  mode: tangent
  offset: 1.156
timing:
  duration: 6.419
  profile: smooth
  ramp: 2.494

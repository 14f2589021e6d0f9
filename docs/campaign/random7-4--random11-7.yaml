# random7-4, drawn for robot random11-7 (swmrctl sweep); within its bounds
name: random7-4
path:
  type: waypoints
  points:
  - - 0.0
    - 0.0
  - - -0.133
    - -0.0282
  - - -0.1129
    - -0.1822
  - - -0.0585
    - -0.3895
  - - 0.0435
    - -0.5448
orientation:
  mode: rate
  rate: 0.199894
timing:
  duration: 12.697
  profile: smooth
  ramp: 3.038

# random7-21, drawn for robot random11-6 (swmrctl sweep); within its bounds
name: random7-21
path:
  type: line
  from:
  - 0.0
  - 0.0
  to:
  - -0.788
  - -0.6339
orientation:
  mode: rate
  rate: -0.117664
timing:
  duration: 19.097
  profile: smooth
  ramp: 4.611

# random7-5, drawn for robot random11-7 (swmrctl sweep); within its bounds
name: random7-5
path:
  type: samples
  file: random7-5--random11-7.csv
orientation:
  mode: tangent
  offset: -0.3
timing:
  duration: 23.4
  profile: smooth
  ramp: 5.584

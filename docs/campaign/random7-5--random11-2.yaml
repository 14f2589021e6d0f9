# random7-5, drawn for robot random11-2 (swmrctl sweep); within its bounds
name: random7-5
path:
  type: samples
  file: random7-5--random11-2.csv
orientation:
  mode: tangent
  offset: 0.525
timing:
  duration: 9.043
  profile: smooth
  ramp: 3.288

# random7-8, drawn for robot mpo700 (swmrctl sweep); within its bounds
name: random7-8
path:
  type: lemniscate
  center:
  - 0.0
  - 0.0
  size: 0.4703
  loops: 1.0
orientation:
  mode: rate
  rate: -0.082278
timing:
  duration: 24.648
  profile: smooth
  ramp: 5.811

# random7-16, drawn for robot random11-6 (swmrctl sweep); within its bounds
name: random7-16
path:
  type: waypoints
  points:
  - - 0.0
    - 0.0
  - - -0.0903
    - 0.1456
  - - -0.0017
    - 0.2555
  - - 0.0245
    - 0.4489
  - - 0.0839
    - 0.6042
  - - -0.0254
    - 0.767
  - - -0.1909
    - 0.7706
orientation:
  mode: fixed
  offset: -1.761
timing:
  duration: 22.292
  profile: smooth
  ramp: 8.401

# Figure-eight (lemniscate of Bernoulli) with tangent orientation: the ICR sweeps from one side of the
# robot to the other and through infinity at the crossing. Not in the paper; a test of curvature changes.
name: lemniscate
path:
  type: lemniscate
  center: [0.0, 0.0]         # the path starts here, at the crossing
  size: 1.2                  # m, half-width
  loops: 1.0
orientation:
  mode: tangent
timing:
  duration: 30.0             # s
  profile: smooth
  ramp: 3.0                  # s

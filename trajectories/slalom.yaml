# Slalom with tangent orientation (paper Sect. V, Table II): one sine period, slow enough to be feasible
# within the MPO-700's bounds. The ICR passes through infinity at the inflections.
name: slalom
path:
  type: slalom
  start: [0.0, 0.0]
  heading_deg: 0
  length: 4.0                # m
  amplitude: 0.4             # m
  periods: 1.0
orientation:
  mode: tangent
timing:
  duration: 22.0             # s
  profile: smooth
  ramp: 3.0                  # s

# Quick slalom with tangent orientation (paper Sect. IV, Figs. 5-7): a sine wave driven faster than the
# MPO-700's wheels allow, so the NMPC runs into the driving-velocity bound. The ICR passes through infinity
# at every inflection. The default trajectory of `swmrctl track`.
name: quick-slalom
path:
  type: slalom
  start: [0.0, 0.0]
  heading_deg: 0             # the slalom's axis points along x
  length: 4.0                # m along the axis
  amplitude: 0.4             # m, lateral offset amplitude · sin(2π · periods · s)
  periods: 1
orientation:
  mode: tangent              # the robot's front follows the path's direction
timing:
  duration: 9.0              # s
  profile: smooth            # starts and ends at rest
  ramp: 3.5                  # s: a long, gentle stop, within the robot's deceleration bound

# Straight line driven sideways: the path runs at atan2(1, 2) ≈ 0.46 rad while the heading stays fixed at
# 2.0 rad, so the robot moves at about 90° to its front (1.54 rad) and the ICR stays at infinity.
# A test of omnidirectional motion.
name: line
path:
  type: line
  from: [0.0, 0.0]
  to: [2.0, 1.0]
orientation:
  mode: fixed
  offset: 2.0                # rad, the heading itself
timing:
  duration: 10.0             # s
  profile: smooth
  ramp: 2.5                  # s

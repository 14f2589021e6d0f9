# Circle with tangent orientation (paper Sect. V, Fig. 8a, Table II): one counter-clockwise turn of radius
# 1 m, starting at the origin heading along x. The ICR moves from infinity to the circle's center.
name: circle-tangent
path:
  type: circle
  center: [0.0, 1.0]
  radius: 1.0                # m
  start_angle_deg: -90       # start below the center, at the origin
  turns: 1.0                 # negative: clockwise
orientation:
  mode: tangent
  offset: 0.0                # rad
timing:
  duration: 25.0             # s
  profile: smooth
  ramp: 3.0                  # s

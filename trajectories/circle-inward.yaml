# Circle with inward orientation (paper Sect. V, Figs. 8b and 9, Table II): the same circle, the robot's
# front always pointing at the center, so it drives sideways round it.
name: circle-inward
path:
  type: circle
  center: [0.0, 1.0]
  radius: 1.0                # m
  start_angle_deg: -90
  turns: 1.0
orientation:
  mode: inward               # towards the circle's center
timing:
  duration: 25.0             # s
  profile: smooth
  ramp: 3.0                  # s

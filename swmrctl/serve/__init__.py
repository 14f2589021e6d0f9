"""`swmrctl serve`: swmrctl as a node of a robot's ROS 2 stack (docs/serve.md).

    paths.py     a received nav_msgs/Path, checked and made into a trajectory file and its samples
    stops.py     the tracker that can be told to stop (an empty path, a newer one, a lost map transform)
    observed.py  a followed path's run folder, its log teed to the streams and the bag
    target.py    the robot as serve drives it (odometry out on a simulator, the map frame, the bag), its settings
    server.py    the loop: hold at rest, follow, say what it does
    command.py   the command: options, the robot, the DDS bus, the loop
    track.py     `track`'s streams (on a ROS target) and bag (--record)
"""

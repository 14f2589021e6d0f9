"""The shipped defaults of every command: the robot, the trajectory and the NMPC backend of `swmrctl track`."""

from solvers import DEFAULT as SOLVER  # noqa: F401  (the backends' registry names its default)

ROBOT = "mpo700"
TRAJECTORY = "quick-slalom"

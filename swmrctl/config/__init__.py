"""Validated configuration: the robot and trajectory files (documented in docs/files.md), loaded from YAML.

Every problem in an input file raises ConfigError, whose one-paragraph message names the file, the dotted
key (`limits.drive_velocity`, `wheels[2].x`) and the line, so the command line can print it and exit with
status 2.

    errors.py      ConfigError
    values.py      value rules shared by the files (finite numbers, vectors, names)
    yaml_nodes.py  the YAML node walk that keeps every key's line; validation -> ConfigError; file lookup
    hardware.py    the robot file's `hardware` section (ROS 2 joints, topics, names)
    robot.py       the robot file
    trajectory.py  the trajectory file
    samples.py     the samples CSV of a `samples` path, read when the reference is built
"""

from .errors import ROBOT_FILE, SAMPLES_FILE, TRAJECTORY_FILE, ConfigError
from .hardware import DriveJoint, HardwareConfig, SteerJoint, TopicsConfig, WheelJoints, ros_name_problem
from .robot import ControlConfig, Limits, MassConfig, NmpcConfig, RobotConfig, WheelPos, load_robot, robot_from_dict, shipped_robots
from .samples import Samples, read_samples
from .trajectory import (
    CirclePath,
    LemniscatePath,
    LinePath,
    OrientationConfig,
    PathConfig,
    SamplesPath,
    SlalomPath,
    SmoothingConfig,
    TimingConfig,
    TrajectoryConfig,
    WaypointsPath,
    load_trajectory,
    shipped_trajectories,
    trajectory_from_dict,
)

__all__ = [
    "ROBOT_FILE",
    "TRAJECTORY_FILE",
    "SAMPLES_FILE",
    "ConfigError",
    "RobotConfig",
    "WheelPos",
    "Limits",
    "MassConfig",
    "ControlConfig",
    "NmpcConfig",
    "HardwareConfig",
    "WheelJoints",
    "DriveJoint",
    "SteerJoint",
    "TopicsConfig",
    "ros_name_problem",
    "TrajectoryConfig",
    "CirclePath",
    "SlalomPath",
    "LemniscatePath",
    "LinePath",
    "WaypointsPath",
    "SamplesPath",
    "PathConfig",
    "OrientationConfig",
    "TimingConfig",
    "SmoothingConfig",
    "Samples",
    "read_samples",
    "load_robot",
    "load_trajectory",
    "robot_from_dict",
    "trajectory_from_dict",
    "shipped_robots",
    "shipped_trajectories",
]

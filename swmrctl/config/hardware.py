"""The `hardware` section of a robot file: how the real robot is driven over ROS 2 (targets mpo700, ros2-control).

Which ROS interface drives the wheels (`neobotix`: Neobotix's MPO-700 drive driver; `ros2_control`: two forward
command controllers), joint names, signs and offsets of every wheel in the paper's wheel order, the namespace,
the topics (their defaults depend on the interface), the odometry swmrctl publishes, and the timeouts
(see docs/files.md).
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Callable, Literal

from pydantic import BeforeValidator, Field, field_validator, model_validator

from .errors import invalid, show
from .values import ANGLE, WHEELS, In, Name, Range, count, is_number, positive, vector, integer
from .yaml_nodes import Section

# A ROS 2 name: tokens of letters, digits and underscores (not starting with a digit) joined by /.
_ROS_NAME = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")
# A tf2 frame id: the same parts, but never with a leading / (tf2 rejects those).
_FRAME_ID = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def ros_name_problem(value: Any, namespace: bool = False) -> str | None:
    """Why `value` is not a valid ROS 2 topic name (or namespace, which may be empty); None if it is."""
    if namespace and value == "":
        return None
    if not isinstance(value, str) or not _ROS_NAME.fullmatch(value) or (namespace and value == "/"):
        what = "a ROS 2 namespace ('' for none)" if namespace else "a ROS 2 topic name"
        return f"must be {what}: letters, digits and _ in parts joined by /, got {show(value)}"
    return None


def _ros_name(namespace: bool) -> Callable[[Any], str]:
    def check(value: Any) -> str:
        problem = ros_name_problem(value, namespace)
        if problem:
            raise invalid(problem)
        return value

    return check


def _sign(value: Any) -> int:
    if not is_number(value) or value not in (1, -1):
        raise invalid(f"must be 1 or -1, got {show(value)}")
    return int(value)


def _frame_id(value: Any) -> str:
    if not isinstance(value, str) or not _FRAME_ID.fullmatch(value):
        raise invalid(f"must be a tf2 frame id: letters, digits and _ in parts joined by /, no leading /, "
                      f"got {show(value)}")
    return value


Sign = Annotated[int, BeforeValidator(_sign)]
FrameId = Annotated[str, BeforeValidator(_frame_id)]
# The diagonal of a 6x6 covariance over (x, y, z, rotation about x, y, z), as ros2_controllers' odometry sets it.
# A variance of 1e6 or more is ROS's "unknown"; nothing larger means anything more.
COVARIANCE = Range(0.0, 1e9)
CovarianceDiagonal = Annotated[tuple[float, ...], BeforeValidator(vector("a list of 6 variances", 6, COVARIANCE))]
TopicName = Annotated[str, BeforeValidator(_ros_name(namespace=False))]
Namespace = Annotated[str, BeforeValidator(_ros_name(namespace=True))]


class DriveJoint(Section):
    """A wheel's driving joint: commanded and measured in rad/s, ω_drive = sign · v_iW / r."""

    joint: Name
    sign: Sign = 1


class SteerJoint(Section):
    """A wheel's steering joint: commanded and measured in rad, position = sign · β_i + offset."""

    joint: Name
    sign: Sign = 1
    offset: In(ANGLE) = 0.0  # rad


class WheelJoints(Section):
    drive: DriveJoint
    steer: SteerJoint


# The ROS interfaces that drive the wheels, and the topics of each with their defaults (None: off unless named).
INTERFACES = ("neobotix", "ros2_control")
TOPIC_DEFAULTS: dict[str, dict[str, str | None]] = {
    "neobotix": {
        "joint_trajectory": "drives/joint_trajectory",  # trajectory_msgs/JointTrajectory, commands out
        "joint_states": "drives/joint_states",  # sensor_msgs/JointState, measurements in
        "emergency_stop_state": "emergency_stop_state",  # neo_msgs2/EmergencyStopState
    },
    "ros2_control": {
        "joint_states": "joint_states",  # sensor_msgs/JointState (joint_state_broadcaster)
        "steering_commands": "steering_controller/commands",  # std_msgs/Float64MultiArray, positions [rad]
        "drive_commands": "drive_controller/commands",  # std_msgs/Float64MultiArray, velocities [rad/s]
        "emergency_stop": None,  # std_msgs/Bool, true: stop
    },
}


class TopicsConfig(Section):
    """ROS 2 topics of the robot's drivers, relative to the namespace unless they start with /. Which keys apply,
    and their defaults, depend on `hardware.interface` (TOPIC_DEFAULTS); HardwareConfig fills them in."""

    joint_trajectory: TopicName | None = None
    joint_states: TopicName | None = None
    emergency_stop_state: TopicName | None = None
    steering_commands: TopicName | None = None
    drive_commands: TopicName | None = None
    emergency_stop: TopicName | None = None


class OdometryConfig(Section):
    """The odometry swmrctl publishes while it drives, as Neobotix's neo_omnidrive_node did: nav_msgs/Odometry on
    `topic` and the odom -> base transform on `tf_topic` (tf2_msgs/TFMessage)."""

    publish: bool = True  # false: neither odometry nor tf
    topic: TopicName = "odom"  # relative to the namespace unless it starts with /
    broadcast_tf: bool = True  # false: odometry only
    tf_topic: TopicName = "/tf"  # as tf2_ros: /tf whatever the namespace; `tf` for a namespaced tf tree
    odom_frame: FrameId = "odom"
    base_frame: FrameId = "base_link"
    # x, y [m^2], z, roll, pitch (not estimated by a planar base: "unknown"), yaw [rad^2]
    pose_covariance_diagonal: CovarianceDiagonal = (1e-3, 1e-3, 1e6, 1e6, 1e6, 1e-3)
    # v_x, v_y [(m/s)^2], v_z, roll and pitch rates (unknown), yaw rate [(rad/s)^2]
    twist_covariance_diagonal: CovarianceDiagonal = (1e-4, 1e-4, 1e6, 1e6, 1e6, 1e-4)

    @model_validator(mode="after")
    def _distinct_frames(self) -> OdometryConfig:
        if self.odom_frame == self.base_frame:
            raise invalid(f"must differ from odom_frame, got {show(self.base_frame)} for both", "base_frame")
        return self


class ServeTopicsConfig(Section):
    """The topics of `swmrctl serve` (and the streams `track` publishes on a ROS target), relative to the
    namespace unless they start with /."""

    path: TopicName = "swmrctl/path"  # nav_msgs/Path in: the paths to follow (an empty one: stop)
    status: TopicName = "swmrctl/status"  # std_msgs/String out: one JSON object (docs/serve.md)
    reference: TopicName = "swmrctl/reference"  # nav_msgs/Path out, transient local: the timed reference
    plan: TopicName = "swmrctl/plan"  # nav_msgs/Path out, every step: the NMPC's predicted poses
    reference_pose: TopicName = "swmrctl/reference_pose"  # geometry_msgs/PoseStamped out, every step
    limits: TopicName = "swmrctl/limits"  # std_msgs/Float64MultiArray out, transient local: the joints' velocity bounds


class ServeConfig(Section):
    """`swmrctl serve`: its topics, when a path starts at the robot, how a geometric path is timed, what a new
    path does to the one being followed (docs/serve.md)."""

    topics: ServeTopicsConfig = Field(default_factory=ServeTopicsConfig)
    start_distance: In(positive(10.0, "m")) = 0.1  # m: the path's first pose this close to the robot, or rejected
    start_angle: In(positive(math.pi, "rad")) = 0.3  # rad: likewise for the heading
    # A geometric path (no times): timed at most this fast along it, with the `smooth` profile of the
    # trajectory file (ramps of min(3 s, duration/4)); the duration is the longer of the two.
    speed: In(positive(10.0, "m/s")) = 0.3  # m/s
    angular_speed: In(positive(10.0, "rad/s")) = 0.5  # rad/s
    new_path: Literal["replace", "reject"] = "replace"  # a path while one is followed: stop, then start it; or reject it
    status_period: In(positive(10.0, "s")) = 1.0  # s: the status is published at least this often


class HardwareConfig(Section):
    """How the real robot is driven over ROS 2: through Neobotix's driver (`neobotix`, target mpo700) or two
    ros2_control forward command controllers (`ros2_control`, target ros2-control)."""

    interface: Literal["neobotix", "ros2_control"] = "neobotix"
    namespace: Namespace = ""
    wheels: Annotated[list[WheelJoints], BeforeValidator(count(*WHEELS, "wheels"))]  # the joints of every wheel, in the paper's wheel order (as the robot's `wheels`)
    topics: TopicsConfig = Field(default_factory=TopicsConfig)
    odometry: OdometryConfig = Field(default_factory=OdometryConfig)
    joint_state_timeout: In(positive(10.0, "s")) = 0.1  # s: no joint state for this long stops the robot
    startup_timeout: In(positive(600.0, "s")) = 5.0  # s: how long to wait for the driver's topics before giving up
    # s: no e-stop state for this long is an e-stop (emergency_stop_state, or topics.emergency_stop when named)
    emergency_stop_timeout: In(positive(10.0, "s")) = 0.5
    # s: how far the robot's clock (the joint states' stamps) and this computer's may differ, message latency
    # included: a stamp further ahead, or older than joint_state_timeout plus this, is rejected
    clock_tolerance: In(positive(10.0, "s")) = 0.05
    # rejected joint-state stamps: more than this many within stamp_window stops the robot
    rejected_stamp_limit: Annotated[int, BeforeValidator(integer(0, 1000))] = 10
    stamp_window: In(positive(60.0, "s")) = 1.0  # s
    # s: joint states that do not change at all for this long while the wheels move or are told to stop the robot
    frozen_joint_state_timeout: In(positive(10.0, "s")) = 0.3
    # s: a control step that starts more than this after its period stops the robot (the loop stalled)
    control_overrun: In(positive(10.0, "s")) = 0.1
    serve: ServeConfig = Field(default_factory=ServeConfig)  # swmrctl serve
    # The pose fed to the controller for a path in `map_frame`: `tf` (map -> odom from /tf, composed with the
    # wheel odometry) or `odometry` (paths only in the odometry's frame)
    pose_source: Literal["odometry", "tf"] = "odometry"
    map_frame: FrameId = "map"
    tf_timeout: In(positive(60.0, "s")) = 0.5  # s: no map -> odom transform for this long stops the robot

    @field_validator("wheels")
    @classmethod
    def _distinct_joints(cls, wheels: list[WheelJoints]) -> list[WheelJoints]:
        seen: dict[str, str] = {}
        for i, wheel in enumerate(wheels):
            for kind in ("drive", "steer"):
                name = getattr(wheel, kind).joint
                if name in seen:
                    raise invalid(f"names joint {show(name)} already used by {seen[name]}", i, kind, "joint")
                seen[name] = f"wheels[{i}].{kind}"
        return wheels

    @field_validator("interface", mode="before")
    @classmethod
    def _known_interface(cls, value: Any) -> Any:
        if value not in INTERFACES:
            raise invalid(f"must be one of {', '.join(INTERFACES)}, got {show(value)}")
        return value

    @model_validator(mode="after")
    def _interface_topics(self) -> HardwareConfig:
        """Only the interface's own topics may be named; the others it has take their defaults."""
        defaults = TOPIC_DEFAULTS[self.interface]
        for key in self.topics.model_fields_set:
            if key not in defaults:
                raise invalid(f"is not a topic of interface {self.interface}; its topics: {', '.join(defaults)}",
                              "topics", key)
        named = {key: getattr(self.topics, key) for key in self.topics.model_fields_set}
        self.topics = TopicsConfig.model_construct(**{**defaults, **named})
        return self

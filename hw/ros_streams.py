"""What `swmrctl serve` (and `track` on a ROS target) says and hears on ROS 2 besides the robot's own topics, over
plain DDS (the `cyclonedds` package, no ROS installation needed), with the topics of `hardware.serve.topics`:

- out: `swmrctl/status` (std_msgs/String, one JSON object), `swmrctl/reference` (nav_msgs/Path of the timed
  reference being followed; transient local, so that a late subscriber gets it), `swmrctl/plan` (nav_msgs/Path,
  the NMPC's predicted poses, every control step), `swmrctl/reference_pose` (geometry_msgs/PoseStamped, every
  step), `swmrctl/limits` (std_msgs/Float64MultiArray, transient local: every joint's velocity bounds, limits_message);
  and for a simulator, the odometry (`odom`, `/tf`) as a ROS target publishes it;
- in: `swmrctl/path` (nav_msgs/Path: the paths to follow), and with `hardware.pose_source: tf` the map -> odom
  transform on the odometry's tf topic (tf2_msgs/TFMessage, as AMCL and slam_toolbox broadcast it).

Nothing non-finite is published.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from .ros_dds import QOS
from .ros_types import (
    Float64MultiArray,
    Header,
    MultiArrayDimension,
    MultiArrayLayout,
    Path,
    Point,
    Pose,
    PoseStamped,
    Quaternion,
    String,
    TFMessage,
    Time,
    dds_topic,
)

# The reference stays with the topic for late subscribers (ROS's transient local durability, depth 1).
LATCHED = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(1),
)


def quaternion(theta: float) -> Quaternion:
    """A rotation by theta about z."""
    return Quaternion(0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta))


def wheel_joint_names(n: int) -> list[str]:
    """The joints of a robot file without a `hardware` section: wheel1_drive, wheel1_steer, wheel2_drive, ..."""
    return [f"wheel{i + 1}_{kind}" for i in range(n) for kind in ("drive", "steer")]


def limits_message(robot) -> Float64MultiArray:
    """Every joint's velocity bounds in its own units (a drive joint's rad/s of spin, a steer joint's rad/s, each
    with its joint's sign, hw/joint_map.py), in the order of the joint states: data[k] the minimum of joint k,
    data[2n + k] its maximum (the layout's two dimensions, the second labelled with the joint names). What a plot
    of the joint states sets against its limits (docs/foxglove-layout.json)."""
    from .joint_map import JointMap

    n = robot.n
    if robot.hardware is not None:
        joints = JointMap.from_robot(robot)
        names, drive_sign, steer_sign = joints.names, joints.drive_sign, joints.steer_sign
    else:
        names, drive_sign, steer_sign = wheel_joint_names(n), np.ones(n), np.ones(n)
    bounds = robot.bounds
    drive = np.outer(drive_sign, np.asarray(bounds.drive_velocity, float)) / robot.wheel_radius
    steer = np.outer(steer_sign, np.asarray(bounds.steer_velocity, float))
    low, high = np.empty(2 * n), np.empty(2 * n)
    low[0::2], high[0::2] = drive.min(axis=1), drive.max(axis=1)
    low[1::2], high[1::2] = steer.min(axis=1), steer.max(axis=1)
    layout = MultiArrayLayout([MultiArrayDimension("bound (min, max)", 2, 4 * n),
                               MultiArrayDimension("joint velocity of " + ",".join(names), 2 * n, 2 * n)])
    return Float64MultiArray(layout, low.tolist() + high.tolist())


def pose_message(pose, stamp: Time, frame: str) -> PoseStamped:
    x, y, theta = (float(v) for v in pose)
    return PoseStamped(Header(stamp, frame), Pose(Point(x, y, 0.0), quaternion(theta)))


def path_message(poses: np.ndarray, stamps: np.ndarray, stamp: Time, frame: str) -> Path:
    """A nav_msgs/Path of (m, 3) poses, each stamped with its time [s]; non-finite poses left out."""
    keep = np.all(np.isfinite(poses), axis=1) & np.isfinite(stamps)
    return Path(Header(stamp, frame), [pose_message(p, Time.from_seconds(float(t)), frame)
                                       for p, t in zip(poses[keep], stamps[keep])])


def path_input(msg: Path) -> dict:
    """A received nav_msgs/Path as numbers: the fields of swmrctl.serve.paths.PathInput, which checks them."""
    poses = msg.poses
    return dict(
        frame_id=msg.header.frame_id,
        stamp=msg.header.stamp.seconds(),
        times=np.array([p.header.stamp.seconds() for p in poses], float),
        positions=np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in poses],
                           float).reshape(-1, 3),
        orientations=np.array([[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                                p.pose.orientation.w] for p in poses], float).reshape(-1, 4),
    )


def write_serialized(writer: DataWriter, data: bytes) -> None:
    """Publish one sample already serialised (CDR, its encapsulation header first, as rosbags' serialiser makes it
    for the writer's type): a nav_msgs/Path of the plan, every control step, costs a quarter of cyclonedds' own
    serialisation of the same message (0.5 ms against 1.8 ms, 21 poses)."""
    from cyclonedds._clayer import ddspy_write

    data = bytes(data)
    data = data.ljust((len(data) + 3) & ~3, b"\0")
    if ddspy_write(writer._ref, data) < 0:
        raise RuntimeError(f"cannot write on {writer.topic.name}")


@dataclass
class MapTransform:
    """The latest map -> odom transform heard: (x, y, theta), when it came (monotonic s), its stamp."""

    pose: np.ndarray
    received: float
    stamp: float


class ServeBus:
    """The serve topics on one DDS participant of their own (see the module's doc)."""

    def __init__(self, domain_id: int, namespace: str, topics, *, listen: bool = True, tf_topic: str | None = None,
                 map_frame: str = "map", odom_frame: str = "odom", participant: DomainParticipant | None = None):
        # A ROS target's own participant when there is one (a second one in the process costs its threads and
        # discovery on every step's machine).
        self.participant = p = participant if participant is not None else DomainParticipant(domain_id)
        self.namespace = namespace
        self.topic_names = {key: dds_topic(namespace, value) for key, value in topics.model_dump().items()}
        names = self.topic_names

        def writer(key, data_type, qos=QOS):
            return DataWriter(p, Topic(p, names[key], data_type, qos=qos), qos=qos)

        self._status = writer("status", String)
        self._reference = writer("reference", Path, LATCHED)
        self._plan = writer("plan", Path)
        self._reference_pose = writer("reference_pose", PoseStamped)
        self._limits = writer("limits", Float64MultiArray, LATCHED)
        self._paths = DataReader(p, Topic(p, names["path"], Path, qos=QOS), qos=QOS) if listen else None
        self._tf = None
        self.map_frame, self.odom_frame = map_frame, odom_frame
        self.map_transform: MapTransform | None = None
        if tf_topic is not None:
            tf = dds_topic(namespace, tf_topic)
            self._tf = DataReader(p, Topic(p, tf, TFMessage, qos=QOS), qos=QOS)

    # ------------------------------------------------------------------ in
    def paths(self) -> list[dict]:
        """The paths received since the last call, oldest first (path_input)."""
        if self._paths is None:
            return []
        return [path_input(msg) for msg in self._paths.take(N=100) if isinstance(msg, Path)]

    def take_tf(self) -> MapTransform | None:
        """Take the tf messages received; the latest map -> odom transform (None: none yet)."""
        if self._tf is None:
            return None
        for msg in self._tf.take(N=500):
            if not isinstance(msg, TFMessage):
                continue
            for tr in msg.transforms:
                if tr.header.frame_id.lstrip("/") == self.map_frame and tr.child_frame_id.lstrip("/") == self.odom_frame:
                    q, v = tr.transform.rotation, tr.transform.translation
                    theta = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
                    pose = np.array([v.x, v.y, theta], float)
                    if np.all(np.isfinite(pose)):
                        self.map_transform = MapTransform(pose, time.monotonic(), tr.header.stamp.seconds())
        return self.map_transform

    # ------------------------------------------------------------------ out
    def status(self, status: dict) -> None:
        self._status.write(String(json.dumps(status, allow_nan=False)))

    def reference(self, msg: Path) -> None:
        self._reference.write(msg)

    def plan(self, msg: Path | bytes) -> None:
        """The plan: a Path, or one serialised already (write_serialized)."""
        if isinstance(msg, (bytes, memoryview)):
            write_serialized(self._plan, msg)
        else:
            self._plan.write(msg)

    def reference_pose(self, msg: PoseStamped) -> None:
        self._reference_pose.write(msg)

    def limits(self, msg: Float64MultiArray) -> None:
        self._limits.write(msg)

    def close(self) -> None:
        for name in list(vars(self)):
            if isinstance(getattr(self, name), (DataReader, DataWriter)):
                setattr(self, name, None)
        self.participant = None

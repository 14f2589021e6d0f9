"""`--record`: every run as a ROS 2 bag, `run.mcap` in its run folder.

A rosbag2 MCAP file (profile `ros2`, CDR messages, each type's message definition embedded as rosbag2 writes it,
`ros2msg`), readable by `ros2 bag`, Foxglove, PlotJuggler and the `rosbags` package. The messages are made and
serialised by `rosbags` (its typestore of ROS 2 Jazzy: the definitions, their hashes, CDR); the file is written
here, record by record (McapFile), because it must stay readable while the run goes: once a second the messages
since the last flush are appended as a chunk with its message indexes and the file closed again behind them with
a data-end record and a footer (whose summary offset 0 tells a reader to scan the records). A run killed at any
moment leaves a bag that holds every message up to its last flush; a run that ends gets the summary section
(schemas, channels, statistics, chunk indexes, summary offsets) that rosbag2's MCAP storage and Foxglove's indexed
reader use. Channels carry rosbag2's `offered_qos_profiles` and `topic_type_hash` metadata.

Topics (ROS names, in the robot's namespace as the topics themselves are): the odometry and /tf (odom -> base,
and map -> odom as heard), the joint states (a ROS target's as received; a simulator's made from its wheels),
the commands as sent in their ROS types (trajectory_msgs/JointTrajectory for the MPO-700's driver, two
std_msgs/Float64MultiArray for ros2_control's controllers; a simulator's in its robot file's interface, else as
a JointTrajectory), swmrctl/reference, swmrctl/plan, swmrctl/reference_pose, swmrctl/limits, swmrctl/status and, on a
simulator, `truth` (geometry_msgs/PoseStamped: the true pose). Every message is logged at its control step's
time (a simulator's: simulated time from a fixed epoch).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import struct
import time
import zlib
from pathlib import Path

import numpy as np

BAG_FILE = "run.mcap"
MAGIC = b"\x89MCAP0\r\n"
FLUSH_INTERVAL = 1.0  # s between appends to the file
LIBRARY = "swmrctl"


# ------------------------------------------------------------------------------------------- the file

def _string(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack("<I", len(data)) + data


def _record(opcode: int, content: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(content)) + content


def _map(pairs: bytes) -> bytes:
    return struct.pack("<I", len(pairs)) + pairs


# The ROS 2 QoS a channel was offered with, as rosbag2 writes it (`ros2 bag play` publishes with it): the streams'
# reliable, keep-last writers; the reference's transient local, depth 1 (hw/ros_streams.py's LATCHED).
_INFINITE = "\n    sec: 9223372036\n    nsec: 854775807"  # rmw's infinite duration


def offered_qos(latched: bool = False) -> str:
    return (f"- history: keep_last\n  depth: {1 if latched else 10}\n  reliability: reliable\n"
            f"  durability: {'transient_local' if latched else 'volatile'}\n  deadline:{_INFINITE}\n"
            f"  lifespan:{_INFINITE}\n  liveliness: automatic\n  liveliness_lease_duration:{_INFINITE}\n"
            "  avoid_ros_namespace_conventions: false")


class McapFile:
    """An MCAP file of profile ros2 written as it goes (see the module's doc).

    Each flush appends one chunk (uncompressed) of the messages since the last one, with its message indexes,
    and ends the file with a data-end record and a footer without a summary (a reader scans the records); `close`
    ends it instead with the summary section that rosbag2 and Foxglove's indexed readers use: the schemas, the
    channels, the statistics and a chunk index per chunk, then the summary offsets and a footer pointing at both."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._file = open(self.path, "xb")
        self._end = 0  # where the next records go (the tail follows them)
        self._crc = 0  # of the data section so far
        self._schema_records: list[bytes] = []
        self._channel_records: list[bytes] = []
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._pending = io.BytesIO()  # schemas and channels since the last flush (written before its chunk)
        self._chunk = io.BytesIO()  # messages since the last flush
        self._index: dict[int, list[tuple[int, int]]] = {}  # the chunk's messages: channel -> (log time, offset)
        self._chunk_times: list[int] = []
        self._chunk_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._times: tuple[int, int] | None = None
        self._sequence = 0
        self._flushed_at = time.monotonic()
        self.messages = 0
        self._append(MAGIC + _record(0x01, _string("ros2") + _string(LIBRARY)))
        self.flush()

    def schema(self, name: str, definition: str) -> int:
        if name not in self._schemas:
            self._schemas[name] = k = len(self._schemas) + 1
            record = _record(0x03, struct.pack("<H", k) + _string(name) + _string("ros2msg") + _string(definition))
            self._schema_records.append(record)
            self._pending.write(record)
        return self._schemas[name]

    def channel(self, topic: str, schema: int, metadata: dict[str, str]) -> int:
        key = (topic, str(schema))
        if key not in self._channels:
            self._channels[key] = k = len(self._channels) + 1
            pairs = b"".join(_string(a) + _string(b) for a, b in metadata.items())
            record = _record(0x04, struct.pack("<HH", k, schema) + _string(topic) + _string("cdr") + _map(pairs))
            self._channel_records.append(record)
            self._pending.write(record)
        return self._channels[key]

    def message(self, channel: int, log_time_ns: int, data: bytes) -> None:
        self._sequence += 1
        self._index.setdefault(channel, []).append((log_time_ns, self._chunk.tell()))
        self._chunk.write(_record(0x05, struct.pack("<HIQQ", channel, self._sequence, log_time_ns, log_time_ns)
                                  + bytes(data)))
        self._chunk_times.append(log_time_ns)
        self._counts[channel] = self._counts.get(channel, 0) + 1
        self.messages += 1
        if time.monotonic() - self._flushed_at >= FLUSH_INTERVAL:
            self.flush()

    def _append(self, data: bytes) -> None:
        f = self._file
        f.seek(self._end)
        f.write(data)
        self._end = f.tell()
        self._crc = zlib.crc32(data, self._crc)

    def _write_chunk(self) -> None:
        """The messages since the last flush as a chunk, its message indexes after it, and its chunk index kept
        for the summary."""
        records = self._chunk.getvalue()
        if not records:
            return
        start, end = min(self._chunk_times), max(self._chunk_times)
        body = (struct.pack("<QQQI", start, end, len(records), zlib.crc32(records)) + _string("")
                + struct.pack("<Q", len(records)) + records)
        chunk = _record(0x06, body)
        chunk_at = self._end
        offsets, indexes = [], []
        at = chunk_at + len(chunk)
        for channel, entries in sorted(self._index.items()):
            pairs = b"".join(struct.pack("<QQ", t, o) for t, o in entries)
            index = _record(0x07, struct.pack("<H", channel) + _map(pairs))
            offsets.append(struct.pack("<HQ", channel, at))
            indexes.append(index)
            at += len(index)
        self._append(chunk + b"".join(indexes))
        self._chunk_indexes.append(_record(0x08, struct.pack("<QQQQ", start, end, chunk_at, len(chunk))
                                           + _map(b"".join(offsets))
                                           + struct.pack("<Q", at - chunk_at - len(chunk)) + _string("")
                                           + struct.pack("<QQ", len(records), len(records))))
        self._times = (start, end) if self._times is None else (min(self._times[0], start), max(self._times[1], end))
        self._chunk.seek(0)
        self._chunk.truncate()
        self._index.clear()
        self._chunk_times.clear()

    def flush(self) -> None:
        """Append what came since the last flush, then the tail: the file on disk is a whole MCAP file again."""
        pending = self._pending.getvalue()
        self._pending.seek(0)
        self._pending.truncate()
        self._append(pending)
        self._write_chunk()
        f = self._file
        f.seek(self._end)  # the tail (data end and a footer without a summary) is not part of the data section
        f.write(_record(0x0F, struct.pack("<I", 0)) + _record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC)
        f.truncate()
        f.flush()
        self._flushed_at = time.monotonic()

    def _summary(self, start: int) -> bytes:
        """The summary section at `start` (the schemas, channels, statistics and chunk indexes, each a group),
        its summary offsets and the footer."""
        start_time, end_time = self._times or (0, 0)
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in sorted(self._counts.items()))
        statistics = _record(0x0B, struct.pack("<QHIIIIQQ", self.messages, len(self._schemas), len(self._channels),
                                               0, 0, len(self._chunk_indexes), start_time, end_time) + _map(counts))
        groups = [(0x03, b"".join(self._schema_records)), (0x04, b"".join(self._channel_records)),
                  (0x0B, statistics), (0x08, b"".join(self._chunk_indexes))]
        summary, offsets, at = b"", b"", start
        for opcode, data in groups:
            if data:
                offsets += _record(0x0E, struct.pack("<BQQ", opcode, at, len(data)))
                summary += data
                at += len(data)
        footer_head = struct.pack("<BQQQ", 0x02, 20, start, at)
        crc = zlib.crc32(summary + offsets + footer_head)
        return summary + offsets + footer_head + struct.pack("<I", crc) + MAGIC

    def close(self) -> None:
        if self._file.closed:
            return
        try:
            self.flush()
            f = self._file
            data_end = _record(0x0F, struct.pack("<I", self._crc))
            f.seek(self._end)
            f.write(data_end + self._summary(self._end + len(data_end)))
            f.truncate()
        finally:
            self._file.close()


# --------------------------------------------------------------------------------------- the messages

_TYPESTORE = None


def typestore():
    """rosbags' typestore of ROS 2 Jazzy (the definitions of every type recorded)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore

        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def ros_type_name(msg) -> str:
    """`pkg/msg/Name` of one of hw/ros_types.py's DDS structs (`pkg::msg::dds_::Name_`)."""
    pkg, _, _, name = msg.__idl_typename__.split("::")
    return f"{pkg}/msg/{name[:-1]}"


def to_rosbags(msg, store=None):
    """A DDS message of hw/ros_types.py as the same message of rosbags' typestore (field by field: structs and
    sequences of structs or strings as such, sequences and arrays of numbers as numpy arrays)."""
    store = store or typestore()
    cls = store.types[ros_type_name(msg)]
    kinds = _field_kinds(type(msg))
    values = {}
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        kind = kinds[f.name]
        if kind == "struct":
            value = to_rosbags(value, store)
        elif kind == "structs":
            value = [to_rosbags(v, store) for v in value]
        elif kind == "strings":
            value = list(value)
        elif kind == "numbers":
            value = np.array(value, dtype=np.float64)
        values[f.name] = value
    return cls(**values)


_KINDS: dict[type, dict[str, str]] = {}


def _field_kinds(cls: type) -> dict[str, str]:
    """Each field of a DDS struct: struct, structs, strings, numbers (a sequence or array of float64), or plain."""
    if cls not in _KINDS:
        import typing

        from cyclonedds.idl import IdlStruct
        from cyclonedds.idl import types as idl

        hints = typing.get_type_hints(cls, include_extras=True)
        kinds = {}
        for name, hint in hints.items():
            kind = "plain"
            if isinstance(hint, type) and issubclass(hint, IdlStruct):
                kind = "struct"
            elif typing.get_origin(hint) is typing.Annotated:
                meta = typing.get_args(hint)[1]
                if isinstance(meta, (idl.sequence, idl.array)):
                    sub = meta.subtype
                    if isinstance(sub, type) and issubclass(sub, IdlStruct):
                        kind = "structs"
                    elif sub is str:
                        kind = "strings"
                    else:
                        kind = "numbers"
            kinds[name] = kind
        _KINDS[cls] = kinds
    return _KINDS[cls]


def serialize(msg) -> bytes:
    """A message of hw/ros_types.py in CDR, as rosbags serialises it (what the bag holds)."""
    store = typestore()
    return store.serialize_cdr(to_rosbags(msg, store), ros_type_name(msg))


class Bag:
    """A run.mcap: messages of hw/ros_types.py by ROS topic name, each serialised by rosbags."""

    def __init__(self, path: Path, latched: tuple[str, ...] = ()):
        self.file = McapFile(path)
        self.latched = latched  # the topics published transient local
        self._channels: dict[str, tuple[int, str]] = {}

    def write(self, topic: str, msg, stamp: float) -> None:
        self.write_cdr(topic, ros_type_name(msg), serialize(msg), stamp)

    def write_cdr(self, topic: str, name: str, data: bytes, stamp: float) -> None:
        """A message of type `name` (pkg/msg/Name) serialised already (CDR, as rosbags' serialiser makes it)."""
        store = typestore()
        if topic not in self._channels:
            definition, _ = store.generate_msgdef(name, ros_version=2)
            schema = self.file.schema(name, definition)
            metadata = {"offered_qos_profiles": offered_qos(topic in self.latched),
                        "topic_type_hash": store.hash_rihs01(name)}
            self._channels[topic] = (self.file.channel(topic, schema, metadata), name)
        channel, _ = self._channels[topic]
        from hw.ros_types import Time

        at = Time.from_seconds(stamp)  # as the messages' own stamps are made of the same time
        self.file.message(channel, at.sec * 1_000_000_000 + at.nanosec, data)

    def close(self) -> None:
        self.file.close()


def path_cdr(poses: np.ndarray, stamps: np.ndarray, stamp: float, frame: str) -> bytes:
    """A nav_msgs/Path of (m, 3) poses, each stamped with its time [s] (the header at `stamp`), serialised by
    rosbags (what hw/ros_streams.path_message makes, at a fraction of its cost: the plan, every control step)."""
    from hw.ros_types import Time

    store = typestore()
    t = store.types
    time_, header, point, quaternion, pose, pose_stamped, path = (
        t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"], t["geometry_msgs/msg/Point"],
        t["geometry_msgs/msg/Quaternion"], t["geometry_msgs/msg/Pose"], t["geometry_msgs/msg/PoseStamped"],
        t["nav_msgs/msg/Path"])

    def head(seconds: float):
        at = Time.from_seconds(seconds)
        return header(time_(at.sec, at.nanosec), frame)

    keep = np.all(np.isfinite(poses), axis=1) & np.isfinite(stamps)
    msg = path(head(stamp), [
        pose_stamped(head(s), pose(point(x, y, 0.0), quaternion(0.0, 0.0, math.sin(0.5 * th), math.cos(0.5 * th))))
        for (x, y, th), s in zip(poses[keep].tolist(), stamps[keep].tolist())])
    return store.serialize_cdr(msg, "nav_msgs/msg/Path")


# ------------------------------------------------------------------------------------------ recording

def _warm_up() -> None:
    """rosbags' typestore and its serialisers of every type recorded, made now, not at a run's first steps (their
    code is generated on first use: half a second, and a control step may take 0.1 s at most)."""
    from hw import ros_types as rt

    store = typestore()
    for cls in (rt.Odometry, rt.TFMessage, rt.JointState, rt.JointTrajectory, rt.Float64MultiArray, rt.PoseStamped,
                rt.String, rt.Path):
        msg = cls()
        store.serialize_cdr(to_rosbags(msg, store), ros_type_name(msg))
        store.generate_msgdef(ros_type_name(msg), ros_version=2)


class Recorder:
    """What a run records (the module's doc), fed by the serve loop or `track`: `begin` with the run folder,
    then every step's odometry (`odometry`), joint states (`joint_state`), commands and streams (`step`),
    status (`status`), `end`."""

    def __init__(self, robot, target, target_name: str, namespace: str, odometry, streams):
        from hw.ros_types import dds_topic

        self.robot, self.target, self.target_name = robot, target, target_name
        self.namespace = namespace
        self.odometry_config = odometry
        self.topic = lambda name: dds_topic(namespace, name)[2:]  # the ROS name: rt/ns/x -> /ns/x
        self.streams = {key: self.topic(value) for key, value in streams.model_dump().items()}
        self.bag: Bag | None = None
        _warm_up()
        self.simulated = target_name in ("sim", "mujoco")
        self._odometry = None
        self._joints = None
        self._rolling = np.zeros(robot.n)
        self._last_t: float | None = None
        self._frame = odometry.odom_frame
        if robot.hardware is not None:
            from hw.joint_map import JointMap

            self._joints = JointMap.from_robot(robot)
        from hw.odometry_out import OdometryOut, covariance

        class _Messages(OdometryOut):  # the odometry out's messages, without its writers
            def __init__(self, config):
                self.config = config
                self._pose_covariance = covariance(config.pose_covariance_diagonal)
                self._twist_covariance = covariance(config.twist_covariance_diagonal)

        self._odometry = _Messages(odometry)
        if target_name in ("mpo700", "ros2-control"):
            target.joint_state_observer = self.joint_state

    @classmethod
    def for_target(cls, robot, target, target_name: str, settings) -> Recorder:
        return cls(robot, target, target_name, settings.namespace, settings.odometry, settings.serve.topics)

    @property
    def recording(self) -> bool:
        return self.bag is not None

    def begin(self, folder: Path, reference=None, frame: str | None = None) -> None:
        self.bag = Bag(Path(folder) / BAG_FILE, latched=(self.streams["reference"], self.streams["limits"]))
        self._frame = frame or self.odometry_config.odom_frame
        self._last_t = None

    def end(self) -> None:
        if self.bag is not None:
            self.bag.close()
            self.bag = None

    # ------------------------------------------------------------------ fed as the run goes
    def joint_state(self, msg) -> None:
        """A ROS target's joint state as received (stamped by the robot: logged at its own stamp)."""
        if self.bag is not None:
            self.bag.write(self.topic(self.robot.hardware.topics.joint_states), msg, msg.header.stamp.seconds())

    def odometry(self, meas, stamp: float, map_transform=None) -> None:
        """The odometry of a step (odom frame) and its transforms on /tf."""
        self._now_stamp = stamp
        if self.bag is None:
            return
        from hw.ros_types import Header, Time, TransformStamped

        time_msg = Time.from_seconds(stamp)
        twist = meas.twist if meas.twist is not None else np.zeros(3)
        odometry, tf = self._odometry.messages(time_msg, meas.pose, twist)
        c = self.odometry_config
        self.bag.write(self.topic(c.topic), odometry, stamp)
        if map_transform is not None:
            from hw.ros_streams import quaternion
            from hw.ros_types import Transform, Vector3

            x, y, theta = (float(v) for v in map_transform)
            tf.transforms.append(TransformStamped(Header(time_msg, self.map_frame), c.odom_frame,
                                                  Transform(Vector3(x, y, 0.0), quaternion(theta))))
        self.bag.write(self.topic(c.tf_topic), tf, stamp)
        if self.simulated:
            self._simulated_joint_state(meas, stamp)

    map_frame = "map"

    def _simulated_joint_state(self, meas, stamp: float) -> None:
        """The simulated wheels as a driver would report them: steering angles and rates, wheel angles and spin."""
        from hw.ros_types import Header, JointState, Time

        target = self.target
        if hasattr(target, "joint_states") and callable(target.joint_states):  # MuJoCo's encoders
            steer, steer_rate, drive = target.joint_states()
        else:
            steer = np.asarray(getattr(target, "beta", meas.beta), float)
            steer_rate = np.asarray(getattr(target, "steer_rate", np.zeros(self.robot.n)), float)
            drive = np.asarray(getattr(target, "drive_velocity", np.zeros(self.robot.n)), float)
        if self._last_t is not None:
            self._rolling = self._rolling + drive / self.robot.wheel_radius * (meas.t - self._last_t)
        self._last_t = meas.t
        names, positions, velocities = self._joint_values(self._rolling, steer, steer_rate, drive)
        self.bag.write(self.topic(self._joint_states_topic()), JointState(Header(Time.from_seconds(stamp), ""), names,
                                                                          positions, velocities, []), stamp)

    def _joint_states_topic(self) -> str:
        return self.robot.hardware.topics.joint_states if self.robot.hardware is not None else "joint_states"

    def _joint_values(self, rolling, beta, steer_rate, drive) -> tuple[list[str], list[float], list[float]]:
        if self._joints is not None:
            positions, velocities = self._joints.to_joints(rolling, beta, steer_rate, drive)
            return list(self._joints.names), positions.tolist(), velocities.tolist()
        n = self.robot.n
        from hw.ros_streams import wheel_joint_names

        names = wheel_joint_names(n)
        positions = np.empty(2 * n)
        velocities = np.empty(2 * n)
        positions[0::2], positions[1::2] = rolling, beta
        velocities[0::2], velocities[1::2] = np.asarray(drive) / self.robot.wheel_radius, steer_rate
        return names, positions.tolist(), velocities.tolist()

    def step(self, row, stamp: float, *, reference_pose=None, plan=None) -> None:
        """A control step: the commands as sent, the streams, the true pose."""
        if self.bag is None:
            return
        for topic, msg in self._commands(row.cmd, stamp):
            self.bag.write(topic, msg, stamp)
        if reference_pose is not None:
            self.bag.write(self.streams["reference_pose"], reference_pose, stamp)
        if isinstance(plan, (bytes, memoryview)):
            self.bag.write_cdr(self.streams["plan"], "nav_msgs/msg/Path", plan, stamp)
        elif plan is not None:
            self.bag.write(self.streams["plan"], plan, stamp)
        if row.true_pose is not None:
            from hw.ros_streams import pose_message
            from hw.ros_types import Time

            self.bag.write(self.topic("truth"), pose_message(row.true_pose, Time.from_seconds(stamp), self._frame),
                           stamp)

    def _commands(self, cmd, stamp: float):
        """The command of a step as the robot's driver gets it: (topic, message) pairs."""
        from hw.ros_types import Duration, Float64MultiArray, Header, JointTrajectory, JointTrajectoryPoint, Time

        target = self.target
        if hasattr(target, "trajectory_message"):  # the MPO-700's driver
            yield self.topic(self.robot.hardware.topics.joint_trajectory), target.trajectory_message(cmd)
            return
        if hasattr(target, "joint_commands"):  # ros2_control's two controllers
            steering, drive = target.joint_commands(cmd)
            topics = self.robot.hardware.topics
            yield self.topic(topics.drive_commands), Float64MultiArray(data=drive)
            yield self.topic(topics.steering_commands), Float64MultiArray(data=steering)
            return
        period = 1.0 / self.robot.control.rate_hz
        beta_end = cmd.beta + cmd.steer_rate * period
        hw = self.robot.hardware
        if hw is not None and hw.interface == "ros2_control":
            yield self.topic(hw.topics.drive_commands), Float64MultiArray(
                data=self._joints.drive_joint_velocity(cmd.drive_velocity).tolist())
            yield self.topic(hw.topics.steering_commands), Float64MultiArray(
                data=self._joints.steer_position(beta_end).tolist())
            return
        names, positions, velocities = self._joint_values(self._rolling, beta_end, cmd.steer_rate, cmd.drive_velocity)
        point = JointTrajectoryPoint(positions=positions, velocities=velocities,
                                     time_from_start=Duration(0, int(round(period * 1e9))))
        topic = hw.topics.joint_trajectory if hw is not None else "drives/joint_trajectory"
        yield self.topic(topic), JointTrajectory(Header(Time.from_seconds(stamp), ""), names, [point])

    def status(self, status: dict) -> None:
        if self.bag is not None:
            from hw.ros_types import String

            self.bag.write(self.streams["status"], String(json.dumps(status)), self._now_stamp)

    serialize = staticmethod(serialize)  # (no state of the recorder's: any thread may call it)

    def reference_cdr(self, data: bytes, stamp: float) -> None:
        """The reference (nav_msgs/Path) serialised already (serialize)."""
        if self.bag is not None:
            self.bag.write_cdr(self.streams["reference"], "nav_msgs/msg/Path", data, stamp)

    def limits(self, msg, stamp: float) -> None:
        if self.bag is not None:
            self.bag.write(self.streams["limits"], msg, stamp)

    _now_stamp = 0.0

    def rest_step(self, meas, stamp: float) -> None:
        """A step between runs (nothing is recorded then: a bag is a run's)."""
        self._now_stamp = stamp

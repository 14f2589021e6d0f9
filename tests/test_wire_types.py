"""Every type swmrctl puts on the wire or reads from it (hw/ros_types.py), proven against ROS 2 itself.

ROS's view comes from the ROS test venv (.venv-ros, made by hw/install-test-deps.sh), through
tests/ros_wire_node.py:
  - field lists: each type's .msg file parsed by rosidl_adapter, its .idl file parsed by rosidl_parser, and the
    class rclpy generated from it, against our dataclass: names, types and order, constants, defaults. The types
    of common_interfaces come from their Jazzy wheels; tf2_msgs/TFMessage and neo_msgs2/EmergencyStopState,
    which no wheel brings, from their interface definitions kept in tests/ros_interfaces (built there into
    real message packages with ROS's generators); their nested types from the wheels' own .msg and .idl files;
  - the wire: a real rclpy node (Fast DDS) echoes a message of every type that we send with cyclonedds, on
    loopback; what it reads, field by field, and what comes back must be what we sent;
  - the e-stop: a real rclpy node publishes neo_msgs2/EmergencyStopState, EMFREE then EMSTOP, and
    `swmrctl track --target mpo700` must run on EMFREE and end with exit 1 on EMSTOP.
A mutated copy of each type (a field added, removed, renamed, retyped or moved) must fail the comparison.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import random
import re
import subprocess
import sys
import time
import types
import typing
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from dds_loopback import LOOPBACK, REPO, ROS_PYTHON, ros_node_env  # noqa: E402

os.environ["CYCLONEDDS_URI"] = LOOPBACK  # before this process's first participant

from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl import types as idl  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

import hw.ros_types as rt  # noqa: E402
from hw.ros_dds import QOS  # noqa: E402
from swmrctl.config import load_robot  # noqa: E402

NODE = REPO / "tests" / "ros_wire_node.py"
INTERFACES = REPO / "tests" / "ros_interfaces"

# Every type of hw/ros_types.py, by its ROS name.
WIRE_TYPES: dict[str, type] = {
    "builtin_interfaces/msg/Time": rt.Time,
    "builtin_interfaces/msg/Duration": rt.Duration,
    "std_msgs/msg/Header": rt.Header,
    "std_msgs/msg/Bool": rt.Bool,
    "std_msgs/msg/String": rt.String,
    "std_msgs/msg/MultiArrayDimension": rt.MultiArrayDimension,
    "std_msgs/msg/MultiArrayLayout": rt.MultiArrayLayout,
    "std_msgs/msg/Float64MultiArray": rt.Float64MultiArray,
    "sensor_msgs/msg/JointState": rt.JointState,
    "trajectory_msgs/msg/JointTrajectoryPoint": rt.JointTrajectoryPoint,
    "trajectory_msgs/msg/JointTrajectory": rt.JointTrajectory,
    "geometry_msgs/msg/Point": rt.Point,
    "geometry_msgs/msg/Vector3": rt.Vector3,
    "geometry_msgs/msg/Quaternion": rt.Quaternion,
    "geometry_msgs/msg/Pose": rt.Pose,
    "geometry_msgs/msg/PoseStamped": rt.PoseStamped,
    "geometry_msgs/msg/PoseWithCovariance": rt.PoseWithCovariance,
    "geometry_msgs/msg/Twist": rt.Twist,
    "geometry_msgs/msg/TwistWithCovariance": rt.TwistWithCovariance,
    "geometry_msgs/msg/Transform": rt.Transform,
    "geometry_msgs/msg/TransformStamped": rt.TransformStamped,
    "nav_msgs/msg/Odometry": rt.Odometry,
    "nav_msgs/msg/Path": rt.Path,
    "tf2_msgs/msg/TFMessage": rt.TFMessage,
    "neo_msgs2/msg/EmergencyStopState": rt.EmergencyStopState,
}
# The constants of a type that hw/ros_types.py defines at module level.
CONSTANTS = {"neo_msgs2/msg/EmergencyStopState": {"EMFREE": rt.EMFREE, "EMSTOP": rt.EMSTOP,
                                                  "EMCONFIRMED": rt.EMCONFIRMED}}
SOURCES = ("msg", "idl", "class")  # .msg via rosidl_adapter, .idl via rosidl_parser, rclpy's generated class

needs_ros = pytest.mark.skipif(not ROS_PYTHON.exists(), reason=f"no ROS 2 Jazzy wheels at {ROS_PYTHON} "
                               "(hw/install-test-deps.sh creates that venv; SWMRCTL_ROS_PYTHON names another)")


# ------------------------------------------------------------------------------ our side, as ROS writes it

PRIMITIVES = {"int8": "int8", "uint8": "uint8", "int16": "int16", "uint16": "uint16", "int32": "int32",
              "uint32": "uint32", "int64": "int64", "uint64": "uint64", "float32": "float", "float64": "double",
              "byte": "octet", "char": "char"}


def ros_name(cls: type) -> str:
    """`pkg/msg/Name` of a DDS struct named `pkg::msg::dds_::Name_`."""
    m = re.fullmatch(r"([a-z][a-z0-9_]*)::msg::dds_::([A-Z][A-Za-z0-9]*)_", cls.__idl_typename__)
    if not m:
        raise ValueError(f"{cls.__name__}: DDS type name {cls.__idl_typename__!r} is not of a ROS 2 message")
    return f"{m[1]}/msg/{m[2]}"


def field_type(annotation) -> str:
    """A cyclonedds field annotation, written as rclpy's get_fields_and_field_types() writes a ROS type."""
    if isinstance(annotation, type) and issubclass(annotation, IdlStruct):
        pkg, _, name = ros_name(annotation).split("/")
        return f"{pkg}/{name}"
    if annotation is bool:
        return "boolean"
    if annotation is str:
        return "string"
    if typing.get_origin(annotation) is typing.Annotated:
        meta = typing.get_args(annotation)[1]
        if isinstance(meta, str) and meta in PRIMITIVES:
            return PRIMITIVES[meta]
        if isinstance(meta, idl.sequence):
            inner = field_type(meta.subtype)
            return f"sequence<{inner}, {meta.max_length}>" if meta.max_length else f"sequence<{inner}>"
        if isinstance(meta, idl.array):
            return f"{field_type(meta.subtype)}[{meta.length}]"
        if isinstance(meta, idl.bounded_str):
            return f"string<{meta.max_length}>"
    raise TypeError(f"no ROS type for the annotation {annotation!r}")


def our_fields(cls: type) -> list[list[str]]:
    hints = typing.get_type_hints(cls, include_extras=True)
    return [[f.name, field_type(hints[f.name])] for f in dataclasses.fields(cls)]


def mismatches(cls: type, ros: dict) -> list[str]:
    """How our type differs from each of ROS's definitions of it (`ros`: ros_wire_node.py's entry for it)."""
    name = ros_name(cls)
    ours = our_fields(cls)
    found = []
    for source in SOURCES:
        if source not in ros:
            found.append(f"{name}: ROS has no {source} definition ({ros.get('class_error', 'not installed')}; "
                         "hw/install-test-deps.sh installs them)")
            continue
        theirs = ros[source]["fields"]
        if ours != theirs:
            found.append(f"{name}: ours {ours} != {source} {theirs} ({ros[source]['source']})")
        if ros[source]["constants"] != CONSTANTS.get(name, {}):
            found.append(f"{name}: constants {CONSTANTS.get(name, {})} != {source} {ros[source]['constants']}")
    if "class" in ros:
        slot_types = [t for _, t in ours]
        if ros["class"]["slot_types"] != slot_types:
            found.append(f"{name}: ours {slot_types} != SLOT_TYPES {ros['class']['slot_types']}")
    return found


# --------------------------------------------------------------------------------------------- ROS's side

def run_node(*args: str, timeout: float = 60) -> str:
    out = subprocess.run([str(ROS_PYTHON), str(NODE), *args], capture_output=True, text=True, timeout=timeout,
                         env={**os.environ, "CYCLONEDDS_URI": LOOPBACK})
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.fixture(scope="module")
def ros_definitions() -> dict:
    if not ROS_PYTHON.exists():
        pytest.skip(f"no ROS 2 Jazzy wheels at {ROS_PYTHON}")
    return json.loads(run_node("fields", "--interfaces", str(INTERFACES), *WIRE_TYPES))


def test_every_type_of_ros_types_is_checked():
    defined = {obj for obj in vars(rt).values() if isinstance(obj, type) and issubclass(obj, IdlStruct)
               and obj.__module__ == rt.__name__}
    assert defined == set(WIRE_TYPES.values())
    assert all(ros_name(cls) == name for name, cls in WIRE_TYPES.items())
    for cls in WIRE_TYPES.values():  # and so every type nested in one
        for _, t in our_fields(cls):
            nested = re.sub(r"^sequence<(.*?)(, \d+)?>$|\[\d+\]$", r"\1", t)
            if "/" in nested:
                pkg, name = nested.split("/")
                assert f"{pkg}/msg/{name}" in WIRE_TYPES, f"{cls.__name__} nests {nested}, which is not checked"


def test_interface_definitions_kept_as_test_data():
    """tests/ros_interfaces holds the definitions of the types no wheel brings, as their packages have them."""
    estop = (INTERFACES / "neo_msgs2" / "msg" / "EmergencyStopState.msg").read_text()
    lines = [line.split("#")[0].strip() for line in estop.splitlines()]
    assert [line for line in lines if line] == [
        "std_msgs/Header header", "int16 EMFREE = 0", "int16 EMSTOP = 1", "int16 EMCONFIRMED = 2",
        "bool emergency_button_stop", "bool scanner_stop", "bool software_stop", "int16 emergency_state"]
    tf = (INTERFACES / "tf2_msgs" / "msg" / "TFMessage.msg").read_text()
    assert [line for line in tf.splitlines() if line and not line.startswith("#")] == [
        "geometry_msgs/TransformStamped[] transforms"]


@needs_ros
@pytest.mark.parametrize("name", WIRE_TYPES)
def test_fields_are_those_of_ros(name, ros_definitions):
    ros = ros_definitions[name]
    assert mismatches(WIRE_TYPES[name], ros) == []
    # The sources are ROS's: the wheels' files, or for the two packages without a wheel, tests/ros_interfaces.
    where = str(INTERFACES if name.split("/")[0] in ("neo_msgs2", "tf2_msgs") else ROS_PYTHON.parents[1])
    assert ros["msg"]["source"].startswith(where)
    # Same defaults as ROS's (e.g. a quaternion's w is 1).
    assert dataclasses.asdict(WIRE_TYPES[name]()) == ros["class"]["defaults"]


def mutated_copy(cls: type, mutation: str) -> type | None:
    """A copy of `cls` (same DDS type name) with one change to its fields; None if the change does not apply."""
    hints = typing.get_type_hints(cls, include_extras=True)
    items = [(f.name, hints[f.name]) for f in dataclasses.fields(cls)]
    if mutation == "added":
        items.append(("extra_field", bool))
    elif mutation == "removed":
        items.pop()
    elif mutation == "renamed":
        items[0] = (items[0][0] + "s", items[0][1])
    elif mutation == "retyped":
        items[-1] = (items[-1][0], idl.int32 if items[-1][1] == idl.int16 else idl.int16)
    elif mutation == "reordered":
        if len(items) < 2:
            return None
        items[0], items[1] = items[1], items[0]
    body = {"__annotations__": dict(items), "__module__": __name__}
    copy = types.new_class(cls.__name__, (IdlStruct,), {"typename": cls.__idl_typename__},
                           lambda ns: ns.update(body))
    return dataclasses.dataclass(copy)


MUTATIONS = [(name, mutation) for name, cls in WIRE_TYPES.items()
             for mutation in ("added", "removed", "renamed", "retyped", "reordered")
             if mutated_copy(cls, mutation) is not None]  # a type of one field cannot be reordered


@needs_ros
@pytest.mark.parametrize("name,mutation", MUTATIONS)
def test_a_changed_field_fails_the_comparison(name, mutation, ros_definitions):
    cls = WIRE_TYPES[name]
    copy = mutated_copy(cls, mutation)
    assert our_fields(copy) != our_fields(cls)
    assert mismatches(copy, ros_definitions[name]) != []


def test_ros_names_need_the_dds_spelling():
    for typename in ("sensor_msgs::msg::JointState", "sensor_msgs::msg::dds_::JointState",
                     "sensor_msgs::dds_::JointState_", "JointState"):
        bad = dataclasses.dataclass(types.new_class("Bad", (IdlStruct,), {"typename": typename},
                                                    lambda ns: ns.update({"__annotations__": {"a": bool}})))
        with pytest.raises(ValueError, match="is not of a ROS 2 message"):
            ros_name(bad)


# ------------------------------------------------------------------------------------------- on the wire

def sample(annotation, counter):
    """A message whose every value differs from its neighbours and from the defaults."""
    if isinstance(annotation, type) and issubclass(annotation, IdlStruct):
        hints = typing.get_type_hints(annotation, include_extras=True)
        return annotation(**{f.name: sample(hints[f.name], counter) for f in dataclasses.fields(annotation)})
    kind = field_type(annotation)
    if kind.startswith("sequence<"):
        inner = typing.get_args(annotation)[1].subtype
        return [sample(inner, counter) for _ in range(3)]
    if kind.endswith("]"):
        meta = typing.get_args(annotation)[1]
        return [sample(meta.subtype, counter) for _ in range(meta.length)]
    k = next(counter)
    if kind == "boolean":
        return k % 2 == 1
    if kind == "string":
        return f"s{k}"
    if kind in ("double", "float"):
        return k + 0.375
    return -k if kind.startswith("int") else k


class Echo:
    """The rclpy echo node of ros_wire_node.py, and this process's participant in its domain."""

    def __init__(self, tmp: Path):
        self.domain = random.Random().randrange(1, 233)
        self.namespace = f"swmrctl_wire_{os.getpid()}"
        self.out = tmp / "echo.out"
        self.err = tmp / "echo.err"
        self.process = subprocess.Popen(
            [str(ROS_PYTHON), str(NODE), "echo", "--namespace", self.namespace, *WIRE_TYPES],
            stdout=open(self.out, "w"), stderr=open(self.err, "w"),
            env=ros_node_env(self.domain, tmp / "fastdds.xml"))
        self.participant = DomainParticipant(self.domain)
        # Every topic, reader and writer lives as long as the participant: entities garbage-collected while the
        # participant's threads still serve them crashed cyclonedds once (a segfault in a later Topic()).
        self.entities: list = []
        wait_until(lambda: "ready" in self.out.read_text() or self.process.poll() is not None, 30)
        assert self.process.poll() is None, self.err.read_text()

    def received(self, name: str) -> list[dict]:
        lines = [json.loads(line) for line in self.out.read_text().splitlines() if line.startswith("{")]
        return [line["message"] for line in lines if line.get("type") == name]

    def close(self) -> None:
        self.process.kill()
        self.process.wait()


@pytest.fixture(scope="module")
def echo(tmp_path_factory):
    if not ROS_PYTHON.exists():
        pytest.skip(f"no ROS 2 Jazzy wheels at {ROS_PYTHON}")
    e = Echo(tmp_path_factory.mktemp("echo"))
    yield e
    e.close()


def wait_until(condition, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


@needs_ros
@pytest.mark.parametrize("name", WIRE_TYPES)
def test_a_ros_node_reads_and_writes_our_messages(name, echo):
    cls = WIRE_TYPES[name]
    pkg, _, msg = name.split("/")
    topic = rt.dds_topic(echo.namespace, f"wire/{pkg}/{msg}")
    p = echo.participant
    topic_in, topic_out = Topic(p, topic + "/in", cls, qos=QOS), Topic(p, topic + "/out", cls, qos=QOS)
    writer = DataWriter(p, topic_in, qos=QOS)
    reader = DataReader(p, topic_out, qos=QOS)
    echo.entities += [topic_in, topic_out, writer, reader]
    wait_until(lambda: writer.get_matched_subscriptions() and reader.get_matched_publications(), 20)
    sent = sample(cls, itertools.count(1))
    back = []
    deadline = time.monotonic() + 20
    while not back and time.monotonic() < deadline:
        writer.write(sent)
        time.sleep(0.2)
        back = [m for m in reader.take(N=10) if isinstance(m, cls)]
    assert back, f"no {name} came back from the ROS node: {echo.err.read_text()}"
    assert back[0] == sent
    # What the ROS node read, with ROS's field names: exactly what we sent.
    assert echo.received(name)[0] == dataclasses.asdict(sent)


# ---------------------------------------------------------------------------------------- the e-stop

ROBOT = load_robot("mpo700")
JOINTS = [name for w in ROBOT.hardware.wheels for name in (w.drive.joint, w.steer.joint)]


@needs_ros
def test_mpo700_runs_on_a_ros_emfree_and_stops_on_its_emstop(tmp_path):
    domain = random.Random().randrange(1, 233)
    namespace = f"swmrctl_estop_{os.getpid()}"
    topics = ROBOT.hardware.topics
    free_commands = 30
    node = subprocess.Popen(
        [str(ROS_PYTHON), str(NODE), "estop", "--namespace", namespace, "--joints", ",".join(JOINTS),
         "--joint-states", topics.joint_states, "--joint-trajectory", topics.joint_trajectory,
         "--emergency-stop-state", topics.emergency_stop_state, "--free-commands", str(free_commands)],
        stdout=open(tmp_path / "ros.out", "w"), stderr=open(tmp_path / "ros.err", "w"),
        env=ros_node_env(domain, tmp_path / "fastdds.xml"))
    track = subprocess.Popen(
        [sys.executable, "-m", "swmrctl.cli", "track", "--target", "mpo700", "--namespace", namespace,
         "--domain-id", str(domain), "--quiet", "--out", str(tmp_path / "run"), "--trajectory", "circle-tangent"],
        stdout=open(tmp_path / "track.out", "w"), stderr=subprocess.STDOUT, cwd=tmp_path,
        env={**os.environ, "CYCLONEDDS_URI": LOOPBACK})
    try:
        assert track.wait(timeout=120) == 1
        output = (tmp_path / "track.out").read_text()
        assert "the robot's emergency stop is EMSTOP (button)" in output and "brought to rest" in output, output
        assert "Traceback" not in output
        assert node.wait(timeout=30) == 0, (tmp_path / "ros.err").read_text()
    finally:
        for process in (track, node):
            if process.poll() is None:
                process.kill()
            process.wait()
    lines = [json.loads(line) for line in (tmp_path / "ros.out").read_text().splitlines()]
    commands, graph = lines[:-1], lines[-1]["topics"]
    # It ran on EMFREE: the commands up to EMSTOP; it stopped the drives after.
    assert [c["emergency_state"] for c in commands[:free_commands]] == [rt.EMFREE] * free_commands
    assert all(c["joint_names"] == JOINTS for c in commands)
    assert commands[-1]["emergency_state"] == rt.EMSTOP
    assert commands[-1]["velocities"][0::2] == [0.0] * ROBOT.n
    # swmrctl's participant spoke the ROS node's types: one type per topic.
    ns = "/" + namespace
    assert graph[f"{ns}/{topics.emergency_stop_state}"] == ["neo_msgs2/msg/EmergencyStopState"]
    assert graph[f"{ns}/{topics.joint_trajectory}"] == ["trajectory_msgs/msg/JointTrajectory"]
    assert graph[f"{ns}/{topics.joint_states}"] == ["sensor_msgs/msg/JointState"]

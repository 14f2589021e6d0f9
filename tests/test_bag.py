"""--record: every run's run.mcap, a rosbag2 MCAP file, read back by the `rosbags` package's reader (not ours):
its topics and their ROS types with the definitions embedded, the odometry's last pose the run's final pose, the
true pose on a simulator, the stamps the control steps' simulated time; a run killed midway leaves a bag that
reads up to about its last second. And the writer's own invariants: the file is a whole MCAP file after every
flush."""

from __future__ import annotations

import csv
import json
import math
import re
import signal
import struct

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from swmrctl.bag import BAG_FILE, McapFile  # noqa: E402

STORE = get_typestore(Stores.ROS2_JAZZY)


def read_bag(path):
    """{topic: (msgtype, [(log time ns, message)])} by rosbags' reader."""
    out = {}
    with Reader(path) as reader:
        for connection, timestamp, raw in reader.messages():
            entry = out.setdefault(connection.topic, (connection.msgtype, []))
            entry[1].append((timestamp, STORE.deserialize_cdr(raw, connection.msgtype)))
    return out


def read_with_mcap(path):
    """(summary or None, {topic: (schema name, [(log time ns, message)])}): Foxglove's own MCAP reader (PyPI `mcap`)
    and ROS 2 decoder (`mcap-ros2-support`, from the ros2msg definitions embedded in the file; CRCs checked)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
            assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert message.publish_time == message.log_time
            entry = out.setdefault(channel.topic, (schema.name, []))
            entry[1].append((message.log_time, decoded))
    return summary, out


def assert_mcap_reads_as_rosbags(path, closed: bool):
    """The `mcap` reader's topics, types, counts and messages are rosbags' (the odometry's poses, the JSON of the
    statuses), the log times of each topic increase, and a closed bag has the summary rosbag2 and Foxglove's indexed
    readers use (statistics of every message, a chunk index with message indexes per chunk) while a killed one has
    none (a reader scans it)."""
    summary, bag = read_with_mcap(path)
    theirs = read_bag(path)
    assert {t: (kind, len(m)) for t, (kind, m) in bag.items()} == {t: (kind, len(m)) for t, (kind, m) in theirs.items()}
    for topic, (kind, messages) in bag.items():
        times = [t for t, _ in messages]
        assert times == [t for t, _ in theirs[topic][1]]
        assert all(b >= a for a, b in zip(times, times[1:])), topic
        if kind == "nav_msgs/msg/Odometry":
            for (_, a), (_, b) in zip(messages, theirs[topic][1]):
                assert (a.pose.pose.position.x, a.pose.pose.orientation.z) == (b.pose.pose.position.x,
                                                                              b.pose.pose.orientation.z)
        if kind == "std_msgs/msg/String":
            assert [json.loads(m.data) for _, m in messages] == [json.loads(m.data) for _, m in theirs[topic][1]]
    if not closed:
        assert summary is None
        return bag
    by_id = {c.id: c.topic for c in summary.channels.values()}
    stats = summary.statistics
    assert stats.message_count == sum(len(m) for _, m in bag.values())
    assert {by_id[c]: n for c, n in stats.channel_message_counts.items()} == {t: len(m) for t, (_, m) in bag.items()}
    assert stats.message_start_time == min(m[0][0] for _, m in bag.values())
    assert stats.message_end_time == max(m[-1][0] for _, m in bag.values())
    assert stats.chunk_count == len(summary.chunk_indexes) > 1
    assert all(ci.message_index_length > 0 and ci.message_index_offsets for ci in summary.chunk_indexes)
    assert {s.name for s in summary.schemas.values()} == {kind for kind, _ in bag.values()}
    for schema in summary.schemas.values():  # the dependent types' definitions after rosbag2's separator lines
        text = schema.data.decode()
        assert schema.encoding == "ros2msg" and text == STORE.generate_msgdef(schema.name, ros_version=2)[0]
        if "/" in text.split("=" * 80)[0]:
            assert "\n" + "=" * 80 + "\nMSG: " in text, schema.name
    return bag


def last_log_row(run) -> dict:
    with open(run / "log.csv", newline="") as f:
        return list(csv.DictReader(f))[-1]


def test_the_file_is_whole_after_every_flush(tmp_path):
    """Header, schema, channel and messages, then data end and footer after each flush: rosbags reads it at any
    flush, and a flush appends (the earlier bytes are kept, but the tail)."""
    from swmrctl.bag import Bag, to_rosbags
    from hw.ros_types import Header, String, Time

    bag = Bag(tmp_path / "a.mcap")
    for k in range(3):
        bag.write("/s", String(f"m{k}"), 10.0 + k)
    bag.file.flush()
    first = read_bag(tmp_path / "a.mcap")
    assert [m.data for _, m in first["/s"][1]] == ["m0", "m1", "m2"] and first["/s"][0] == "std_msgs/msg/String"
    size = (tmp_path / "a.mcap").stat().st_size
    bag.write("/s", String("m3"), 13.0)
    bag.close()
    again = read_bag(tmp_path / "a.mcap")
    assert [t for t, _ in again["/s"][1]] == [10_000_000_000, 11_000_000_000, 12_000_000_000, 13_000_000_000]
    assert (tmp_path / "a.mcap").stat().st_size > size
    data = (tmp_path / "a.mcap").read_bytes()
    assert data[:8] == data[-8:] == b"\x89MCAP0\r\n"
    assert to_rosbags(Header(Time(3, 4), "f")).stamp.nanosec == 4


@pytest.fixture
def bus(sim_serve_bus):
    return sim_serve_bus


def test_serve_records_every_run_and_a_killed_run_still_reads(bus):
    from serve_bus import Serve, arc_path, wait_for

    serve = Serve(bus, "--record")
    status = serve.outcome(serve.send(arc_path()))
    assert status["state"] == "succeeded", status
    [run] = serve.run_folders()
    bag = read_bag(run / BAG_FILE)
    ns = "/" + bus.namespace
    types = {topic: kind for topic, (kind, _) in bag.items()}
    assert types == {
        f"{ns}/odom": "nav_msgs/msg/Odometry", "/tf": "tf2_msgs/msg/TFMessage",
        f"{ns}/drives/joint_states": "sensor_msgs/msg/JointState",
        f"{ns}/drives/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
        f"{ns}/swmrctl/reference": "nav_msgs/msg/Path", f"{ns}/swmrctl/plan": "nav_msgs/msg/Path",
        f"{ns}/swmrctl/reference_pose": "geometry_msgs/msg/PoseStamped", f"{ns}/swmrctl/status": "std_msgs/msg/String",
        f"{ns}/truth": "geometry_msgs/msg/PoseStamped", f"{ns}/swmrctl/limits": "std_msgs/msg/Float64MultiArray",
    }, types
    # The odometry's last pose is the run's final pose (log.csv's last row), and the true pose's too.
    row = last_log_row(run)
    odom = bag[f"{ns}/odom"][1][-1][1]
    q = odom.pose.pose.orientation
    assert odom.pose.pose.position.x == pytest.approx(float(row["x"]), abs=1e-9)
    assert odom.pose.pose.position.y == pytest.approx(float(row["y"]), abs=1e-9)
    assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z) == pytest.approx(math.remainder(float(row["theta"]), 2 * math.pi), abs=1e-9)
    truth = bag[f"{ns}/truth"][1][-1][1]
    assert truth.pose.position.x == pytest.approx(float(row["x_true"]), abs=1e-9)
    # Stamps: simulated time from the fixed epoch, one odometry per control step, log time = header stamp.
    steps = len(open(run / "log.csv").read().splitlines()) - 1
    odoms = bag[f"{ns}/odom"][1]
    assert len(odoms) == steps
    stamps = np.array([t for t, _ in odoms]) * 1e-9
    np.testing.assert_allclose(np.diff(stamps), 1 / 75, atol=1e-6)
    assert all(t == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for t, m in odoms)
    assert stamps[0] > 1e9
    # Commands as the driver gets them: a JointTrajectory of every joint; the statuses as JSON.
    commands = bag[f"{ns}/drives/joint_trajectory"][1]
    assert len(commands) == steps and len(commands[-1][1].joint_names) == 8
    states = [json.loads(m.data)["state"] for _, m in bag[f"{ns}/swmrctl/status"][1]]
    assert "moving" in states and states[-1] in ("stopping", "succeeded")
    # The reference once, the plan every step.
    assert len(bag[f"{ns}/swmrctl/reference"][1]) == 1 and len(bag[f"{ns}/swmrctl/plan"][1]) == steps
    # AnyReader (rosbags' high-level reader, from the definitions embedded in the file) reads it too.
    with AnyReader([run / BAG_FILE]) as reader:
        assert {c.topic for c in reader.connections} == set(types)

    # Killed midway: the bag reads, up to about its last second.
    since = serve.send(arc_path(3.0, 0.2, start=tuple(serve.statuses()[-1]["pose"])))
    wait_for(lambda: any(s["state"] == "moving" and (s["progress"] or 0) > 0.3 for s in serve.statuses()[since:]))
    serve.process.send_signal(signal.SIGKILL)
    serve.process.wait(timeout=30)
    killed = [r for r in serve.run_folders() if r != run]
    assert len(killed) == 1 and not (killed[0] / "summary.json").exists()
    partial = read_bag(killed[0] / BAG_FILE)
    odoms = partial[f"{ns}/odom"][1]
    rows = len(open(killed[0] / "log.csv").read().splitlines()) - 1
    assert len(odoms) > 75 and len(odoms) >= rows - 2 * 75  # both written about once a second
    # Foxglove's readers: the closed bag by its summary, the killed one by scanning it.
    assert_mcap_reads_as_rosbags(run / BAG_FILE, closed=True)
    partial = assert_mcap_reads_as_rosbags(killed[0] / BAG_FILE, closed=False)
    assert set(partial) == set(types)


def test_track_records_its_run(tmp_path):
    """`track --record` on the simulator: run.mcap beside log.csv, its odometry ending on the run's final pose, its
    truth on the true final pose, a message of each stream every step."""
    import subprocess
    import sys

    run = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", "swmrctl.cli", "track", "--record", "--quiet", "--out", str(run),
                          "--trajectory", "circle-tangent", "--steer-lag", "0.05"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    bag = read_bag(run / BAG_FILE)
    row = last_log_row(run)
    steps = len(open(run / "log.csv").read().splitlines()) - 1
    odom = bag["/odom"][1]
    assert len(odom) == steps
    assert odom[-1][1].pose.pose.position.x == pytest.approx(float(row["x"]), abs=1e-9)
    assert odom[-1][1].pose.pose.position.y == pytest.approx(float(row["y"]), abs=1e-9)
    assert bag["/truth"][1][-1][1].pose.position.y == pytest.approx(float(row["y_true"]), abs=1e-9)
    assert len(bag["/swmrctl/plan"][1]) == len(bag["/swmrctl/reference_pose"][1]) == steps
    assert max(len(p.poses) for _, p in bag["/swmrctl/plan"][1]) > 5
    # Foxglove's own reader and decoder: the same topics, types and counts, every message decoded, the odometry's
    # last pose the run's final pose.
    theirs = assert_mcap_reads_as_rosbags(run / BAG_FILE, closed=True)
    assert {t: kind for t, (kind, _) in theirs.items()} == {
        "/odom": "nav_msgs/msg/Odometry", "/tf": "tf2_msgs/msg/TFMessage",
        "/drives/joint_states": "sensor_msgs/msg/JointState",
        "/drives/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
        "/swmrctl/reference": "nav_msgs/msg/Path", "/swmrctl/plan": "nav_msgs/msg/Path",
        "/swmrctl/reference_pose": "geometry_msgs/msg/PoseStamped", "/truth": "geometry_msgs/msg/PoseStamped",
        "/swmrctl/limits": "std_msgs/msg/Float64MultiArray"}
    pose = theirs["/odom"][1][-1][1].pose.pose
    assert (pose.position.x, pose.position.y) == pytest.approx((float(row["x"]), float(row["y"])), abs=1e-9)
    q = pose.orientation
    assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z) == pytest.approx(
        math.remainder(float(row["theta"]), 2 * math.pi), abs=1e-9)
    # The shipped Foxglove layout shows topics of this bag, and joint indices it has.
    from pathlib import Path as FilePath

    layout = json.loads((FilePath(__file__).parents[1] / "docs" / "foxglove-layout.json").read_text())
    named = set(layout["configById"]["3D!swmrctl"]["topics"])
    plotted = {}
    for key, panel in layout["configById"].items():
        for path in panel.get("paths", []):
            topic, field, index = re.fullmatch(r"(/[\w/]+)\.(\w+)\[(\d+)\]", path["value"]).groups()
            named.add(topic)
            assert int(index) < len(getattr(bag[topic][1][-1][1], field)), path["value"]
            plotted.setdefault(key, set()).add((topic, field, int(index)))
    assert named <= set(bag), named - set(bag)  # (and its status panel shows serve's /swmrctl/status)
    assert layout["configById"]["RawMessages!status"]["topicPath"] == "/swmrctl/status.data"
    # Against their limits: each plot of joint velocities plots every one of those joints' two bounds, which are
    # the robot's (swmrctl/limits: the minima, then the maxima, in the joint states' order), once a second.
    from swmrctl.config import load_robot

    robot = load_robot("mpo700")
    limits = bag["/swmrctl/limits"][1]
    assert bag["/swmrctl/limits"][0] == "std_msgs/msg/Float64MultiArray"
    assert len(limits) == pytest.approx(float(row["t"]) + 1, abs=2)
    data, names = np.array(limits[-1][1].data), bag["/drives/joint_states"][1][-1][1].name
    n = robot.n
    assert limits[-1][1].layout.dim[1].label.endswith(",".join(names)) and len(data) == 4 * n
    v_lo, v_hi = robot.bounds.drive_velocity
    w_lo, w_hi = robot.bounds.steer_velocity
    for k in range(n):
        assert sorted([data[2 * k], data[2 * n + 2 * k]]) == pytest.approx(sorted(
            np.array([v_lo, v_hi]) / robot.wheel_radius * robot.hardware.wheels[k].drive.sign))
        assert sorted([data[2 * k + 1], data[2 * n + 2 * k + 1]]) == pytest.approx(sorted(
            np.array([w_lo, w_hi]) * robot.hardware.wheels[k].steer.sign))
    for key in ("Plot!steer_rate", "Plot!drive"):
        joints = {i for topic, field, i in plotted[key] if topic == "/drives/joint_states"}
        assert joints and all(field == "velocity" for t, field, _ in plotted[key] if t == "/drives/joint_states")
        bounds = {i for topic, _, i in plotted[key] if topic == "/swmrctl/limits"}
        assert bounds == {j for i in joints for j in (i, 2 * n + i)}, key
    ref = bag["/swmrctl/reference_pose"][1][-1][1].pose.position
    summary = json.loads((run / "summary.json").read_text())
    assert math.hypot(ref.x - float(row["x_ref"]), ref.y - float(row["y_ref"])) < 1e-9 and summary["result"]["ok"]

"""--record: every run's run.mcap, a rosbag2 MCAP file, read back by the `rosbags` package's reader (not ours):
its topics and their ROS types with the definitions embedded, the odometry's last pose the run's final pose, the
true pose on a simulator, the stamps the control steps' simulated time; a run killed midway leaves a bag that
reads up to about its last second. And the writer's own invariants: the file is a whole MCAP file after every
flush."""

from __future__ import annotations

import csv
import json
import math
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
        f"{ns}/truth": "geometry_msgs/msg/PoseStamped",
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
    # The shipped Foxglove layout shows topics of this bag, and joint indices it has.
    from pathlib import Path as FilePath

    layout = json.loads((FilePath(__file__).parents[1] / "docs" / "foxglove-layout.json").read_text())
    named = set(layout["configById"]["3D!swmrctl"]["topics"])
    for key, panel in layout["configById"].items():
        for path in panel.get("paths", []):
            topic, _, field = path["value"].partition(".")
            named.add(topic)
            index = int(field.split("[")[1].rstrip("]"))
            assert index < len(bag[topic][1][-1][1].name)
    assert named <= set(bag), named - set(bag)  # (and its status panel shows serve's /swmrctl/status)
    assert layout["configById"]["RawMessages!status"]["topicPath"] == "/swmrctl/status.data"
    ref = bag["/swmrctl/reference_pose"][1][-1][1].pose.position
    summary = json.loads((run / "summary.json").read_text())
    assert math.hypot(ref.x - float(row["x_ref"]), ref.y - float(row["y_ref"])) < 1e-9 and summary["result"]["ok"]

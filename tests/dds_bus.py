"""One DDS test's bus, for the tests of the ROS targets (test_mpo700.py, test_ros2_control.py): its own domain id
(drawn at random per run) and namespace, so that concurrent runs on one machine do not hear each other; spies on
topics, writers, the processes it starts (a fake robot, `swmrctl track`, an rclpy node of the ROS test venv).
And the tests both targets run alike (target_tests).

Importing it sets CYCLONEDDS_URI to the loopback configuration of dds_loopback.py, before any participant exists;
every process it starts gets it too.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import random
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import pytest
from dds_loopback import LOOPBACK, REPO, ROS_PYTHON, ros_node_env

os.environ["CYCLONEDDS_URI"] = LOOPBACK  # Cyclone reads it when this process creates its first domain

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

from hw.ros_options import RosOptions  # noqa: E402
from hw.ros_dds import QOS  # noqa: E402
from hw.ros_types import dds_topic  # noqa: E402

from conftest import with_approaches  # noqa: E402

DOMAINS = iter(random.Random().sample(range(1, 233), 232))
RUNS = itertools.count()
WIRE_NODE = REPO / "tests" / "ros_wire_node.py"
# A spy keeps every sample (QOS but keep-all): on a loaded machine its thread may fall behind, but must not lose any.
SPY_QOS = Qos(Policy.Reliability.Reliable(0), Policy.Durability.Volatile, Policy.History.KeepAll)
NO_ROS = f"no ROS 2 Jazzy wheels at {ROS_PYTHON} (hw/install-test-deps.sh creates that venv; SWMRCTL_ROS_PYTHON " \
         "names another)"


# A short trajectory that turns and translates: a quarter circle of radius 0.8 m, heading along it (8 s to rest).
QUARTER_TURN = """\
name: quarter-turn
path: {type: circle, center: [0.0, 0.8], radius: 0.8, start_angle_deg: -90, turns: 0.25}
orientation: {mode: tangent}
timing: {duration: 5.0, profile: smooth, ramp: 2.0}
"""


def quarter_turn(folder: Path) -> Path:
    path = folder / "quarter-turn.yaml"
    path.write_text(QUARTER_TURN)
    return path


def run_baseline(bus, controller: str, trajectory: Path) -> dict:
    """`swmrctl track --controller` against the bus's fake robot, whose wheels stand off the trajectory's start:
    the summary, after checking the run's FSM states (NoICR first, Starting and Stopping for dfl only) and that
    the exit status is its result's (0 only for a tracked trajectory: the kinematic baseline clamps its commands)."""
    bus.start_fake()
    track = bus.start_track("--trajectory", str(trajectory), "--controller", controller)
    status = track.wait(timeout=60)
    summary = json.loads((bus.tmp / "run" / "summary.json").read_text())
    assert status == (0 if summary["result"]["ok"] else 1), bus.output("track")
    assert summary["target"] == bus.target and summary["controller"] == controller
    moving = ["Moving"] if controller == "kinematic" else ["Starting", "Moving", "Stopping"]
    if controller == "kinematic" and summary["fault"]:  # stopped by a command beyond 3 times a limit (issue 25)
        moving = ["Moving", "Stopping"]
    assert summary["fsm_states"] == with_approaches(["Ready", "NoICR", "Ready", *moving, "Ready"], summary)
    return summary


def target_tests(trajectory: Callable[[Path], Path]) -> tuple[Callable, Callable]:
    """The tests every ROS target's file runs against its fake robot (the file's `bus` fixture), for the file to
    bind to names of its own that begin with test_:

    - each baseline controller tracks `trajectory(folder)` from wheels that stand off its start (run_baseline);
    - a real ROS 2 node hears the run's odometry and /tf (skipped without the ROS test venv).
    """

    @pytest.mark.parametrize("controller", ["kinematic", "dfl"])
    def each_baseline(bus, controller):
        """--controller on the target: the same run folder, the wheels steered into the start configuration first."""
        summary = run_baseline(bus, controller, trajectory(bus.tmp))
        if not summary["fault"]:
            assert summary["tracking"]["e_p_max"] < 0.05 and summary["final"]["e_p"] < 0.02
        assert_baseline_result(summary)

    @pytest.mark.skipif(not ROS_PYTHON.exists(), reason=NO_ROS)
    def odometry_and_tf_heard(bus):
        assert_odometry_is_the_run(bus.odometry_heard_during_a_run(), bus.tmp / "run", bus.namespace)

    return each_baseline, odometry_and_tf_heard


def assert_baseline_result(summary) -> None:
    """dfl tracks; the kinematic baseline (a ROS-style twist follower) asks the wheels for more than they can (69
    clamped commands and 4 flips on the short line, 325 clamped on a ros2_control base's quarter turn): exit 1,
    though it ends on the goal."""
    reasons = summary["result"]["reasons"]
    if summary["controller"] == "dfl":
        assert reasons == [], reasons
    else:
        if summary["fault"]:  # it asked a wheel for more than 3 times a limit: a fault, not clamped (issue 25)
            assert "more than 3 times its limit" in summary["fault"], summary["fault"]
            assert summary["bounds"]["violations"] == 0 and reasons[0].startswith("a fault: "), reasons
            return
        assert summary["bounds"]["violations"] > 0 and reasons, reasons
        assert all("beyond the wheel limits" in why or "steering flip" in why for why in reasons), reasons


def wait_until(condition, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


class Spy:
    """Every message on a topic, with the monotonic time it arrived, taken by a thread of this process."""

    def __init__(self, reader: DataReader, data_type):
        self.reader, self.data_type = reader, data_type
        self.messages: list[tuple[float, object]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for msg in self.reader.take(N=100):
                if isinstance(msg, self.data_type):
                    self.messages.append((time.monotonic(), msg))
            time.sleep(0.002)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


class Bus:
    """One test's DDS domain and namespace, for a robot file (`robot`: its topics), seen from this process."""

    def __init__(self, tmp_path: Path, robot, target: str, fake: str):
        self.robot, self.target, self.fake = robot, target, fake
        self.domain = next(DOMAINS)
        self.namespace = f"swmrctl_test_{os.getpid()}_{next(RUNS)}"
        self.tmp = tmp_path
        self.participant = DomainParticipant(self.domain)
        self.processes: list[subprocess.Popen] = []
        self._topics: dict[str, Topic] = {}
        self._spies: list[Spy] = []
        self.ros = RosOptions(namespace=self.namespace, domain_id=self.domain)  # how this process's targets reach it

    def topic(self, key: str, data_type) -> Topic:
        """The topic of the robot file's `hardware.topics.<key>`, or of a ROS name (`odom`, `/tf`)."""
        name = dds_topic(self.namespace, getattr(self.robot.hardware.topics, key, None) or key)
        if name not in self._topics:
            self._topics[name] = Topic(self.participant, name, data_type, qos=QOS)
        return self._topics[name]

    def spy(self, key: str, data_type) -> Spy:
        spy = Spy(DataReader(self.participant, self.topic(key, data_type), qos=SPY_QOS), data_type)
        self._spies.append(spy)
        return spy

    def writer(self, key: str, data_type) -> DataWriter:
        return DataWriter(self.participant, self.topic(key, data_type), qos=QOS)

    def start(self, name: str, *argv: str, executable: str = sys.executable, env=None) -> subprocess.Popen:
        out, err = open(self.tmp / f"{name}.out", "w"), open(self.tmp / f"{name}.err", "w")
        process = subprocess.Popen([executable, *argv], stdout=out, stderr=err, cwd=self.tmp,
                                   env=env or {**os.environ, "CYCLONEDDS_URI": LOOPBACK})
        self.processes.append(process)
        return process

    def output(self, name: str) -> str:
        return (self.tmp / f"{name}.out").read_text() + (self.tmp / f"{name}.err").read_text()

    def start_fake(self, *args: str, robot: str | None = None) -> subprocess.Popen:
        """The fake robot (module `hw.<fake>`), ready."""
        process = self.start("fake", "-m", f"hw.{self.fake}", "--robot", robot or self.robot.source,
                             "--namespace", self.namespace, "--domain-id", str(self.domain), *args)
        wait_until(lambda: f"{self.fake}: ready" in self.output("fake") or process.poll() is not None, 20)
        assert process.poll() is None, self.output("fake")
        return process

    def start_track(self, *args: str) -> subprocess.Popen:
        return self.start("track", "-m", "swmrctl.cli", "track", "--target", self.target, "--robot",
                          self.robot.source, "--namespace", self.namespace, "--domain-id", str(self.domain),
                          "--quiet", "--out", str(self.tmp / "run"), *args)

    def start_odometry_listener(self) -> subprocess.Popen:
        """An rclpy node of the ROS test venv that subscribes odometry and /tf (ros_wire_node.py), subscribed."""
        env = ros_node_env(self.domain, self.tmp / "fastdds.xml")
        process = self.start("ros", str(WIRE_NODE), "odometry", "--namespace", self.namespace,
                             executable=str(ROS_PYTHON), env=env)
        wait_until(lambda: '"ready"' in self.output("ros") or process.poll() is not None, 30)
        assert process.poll() is None, self.output("ros")
        return process

    def odometry_heard_during_a_run(self) -> dict:
        """A run along QUARTER_TURN on the fake robot, and what the odometry listener heard meanwhile."""
        listener = self.start_odometry_listener()
        self.start_fake()
        track = self.start_track("--trajectory", str(quarter_turn(self.tmp)))
        assert track.wait(timeout=60) == 0, self.output("track")
        assert listener.wait(timeout=30) == 0, self.output("ros")  # it ends 2 s after the last message
        return json.loads((self.tmp / "ros.out").read_text().splitlines()[-1])

    def close(self) -> None:
        for process in self.processes:
            if process.poll() is None:
                process.kill()
            process.wait()
        for spy in self._spies:
            spy.close()


def assert_dry_run_table(output: str, robot, columns: tuple[str, ...], shifted: int) -> None:
    """A dry run's per-wheel table (its columns after the wheel number: `columns`, of "drive", "velocity", "steer",
    "position", "beta") on a robot file whose wheel `shifted` has steer sign -1 and offset 1.5, its wheels all at
    beta = 0.3 and at rest: every wheel's joints, beta 0.3, drive velocity 0, steer position 0.3 (-0.3 + 1.5 on
    wheel `shifted`)."""
    rows = {int(line.split()[0]): line.split()[1:] for line in output.splitlines() if line.strip()[:1].isdigit()}
    assert sorted(rows) == list(range(1, robot.n + 1)), output
    for i, wheel in enumerate(robot.hardware.wheels, 1):
        row = dict(zip(columns, rows[i]))
        assert (row["drive"], row["steer"]) == (wheel.drive.joint, wheel.steer.joint)
        assert abs(float(row["beta"]) - 0.3) < 1e-3 and float(row["velocity"]) == 0.0
        assert abs(float(row["position"]) - (1.2 if i == shifted else 0.3)) < 1e-3


def last_logged_pose(run: Path) -> tuple[float, float, float]:
    """x, y, theta of the last row of a run folder's log.csv."""
    import csv

    with open(run / "log.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    return tuple(float(rows[-1][key]) for key in ("x", "y", "theta"))


def assert_odometry_is_the_run(heard: dict, run: Path, namespace: str, frames=("odom", "base_link")) -> None:
    """The listener heard nav_msgs/Odometry and tf2_msgs/TFMessage during the run, with the frames and the
    chosen covariances, and the last odometry pose (and the last transform) is the run's last pose."""
    assert heard["topics"][f"/{namespace}/odom"] == ["nav_msgs/msg/Odometry"]
    assert heard["topics"]["/tf"] == ["tf2_msgs/msg/TFMessage"]
    # One of each a control step; the node may miss the first ones while it discovers swmrctl's writers.
    steps = len(open(run / "log.csv").read().splitlines()) - 1
    counts = (heard["odometry"]["count"], heard["tf"]["count"])
    assert min(counts) >= 0.5 * steps and max(counts) <= steps, (counts, steps)
    odometry = heard["odometry"]["last"]
    [transform] = heard["tf"]["last"]["transforms"]
    assert (odometry["header"]["frame_id"], odometry["child_frame_id"]) == frames
    assert (transform["header"]["frame_id"], transform["child_frame_id"]) == frames
    assert odometry["header"]["stamp"] == transform["header"]["stamp"] and odometry["header"]["stamp"]["sec"] > 0
    x, y, theta = last_logged_pose(run)
    for pose in (odometry["pose"]["pose"], {"position": transform["transform"]["translation"],
                                             "orientation": transform["transform"]["rotation"]}):
        q = pose["orientation"]
        assert (q["x"], q["y"]) == (0.0, 0.0)
        yaw = 2 * math.atan2(q["z"], q["w"])
        assert abs(pose["position"]["x"] - x) < 1e-8 and abs(pose["position"]["y"] - y) < 1e-8
        assert abs(math.remainder(yaw - theta, 2 * math.pi)) < 1e-8
    pose_cov, twist_cov = odometry["pose"]["covariance"], odometry["twist"]["covariance"]
    assert [pose_cov[7 * k] for k in range(6)] == [1e-3, 1e-3, 1e6, 1e6, 1e6, 1e-3]
    assert [twist_cov[7 * k] for k in range(6)] == [1e-4, 1e-4, 1e6, 1e6, 1e6, 1e-4]
    assert sum(pose_cov) == sum(pose_cov[7 * k] for k in range(6))  # diagonal
    assert odometry["twist"]["twist"]["linear"]["z"] == 0.0

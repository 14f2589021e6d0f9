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
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np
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
from hw.ros_types import Float64MultiArray, JointState, JointTrajectory, Odometry, Time, dds_topic  # noqa: E402

from conftest import LOADED_OVERRUN, LOADED_STATE_TIMEOUT, with_approaches  # noqa: E402

DOMAINS = iter(random.Random().sample(range(1, 233), 232))
RUNS = itertools.count()
WIRE_NODE = REPO / "tests" / "ros_wire_node.py"
INTEROP_NODE = REPO / "tests" / "ros2_interop_node.py"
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
            # (the commands before it may have been clamped: the follower clamps by design; beside a busy CPU a
            # quarter turn clamped one, then faulted)
            assert reasons[0].startswith("a fault: "), reasons
            assert all(why.startswith(("a fault: ", "it ended ")) or "beyond the wheel limits" in why
                       or "steering flip" in why for why in reasons[1:]), reasons
            return
        assert summary["bounds"]["violations"] > 0 and reasons, reasons
        assert all("beyond the wheel limits" in why or "steering flip" in why for why in reasons), reasons


def assert_in_real_time(summary: dict, rate_hz: float) -> None:
    """One control step per period: the run never ahead of the period's grid, and behind it only by what the loop
    watch's summary accounts for (`control_loop`: steps that missed their period, the time lost). On an idle
    machine nothing is lost (the run lasts its steps' periods within 2 %); beside two CPU-bound processes steps
    miss their period, and this still holds."""
    loop, nominal = summary["control_loop"], summary["steps"] / rate_hz
    assert loop["steps"] == summary["steps"], loop
    assert summary["duration_s"] >= 0.98 * nominal, (summary["duration_s"], nominal)
    assert loop["behind_s"] == pytest.approx(summary["duration_s"] - nominal, abs=2.0 / rate_hz), loop
    if summary["duration_s"] > 1.02 * nominal:
        assert loop["late_steps"] > 0 and loop["interval_max_s"] > 1.5 / rate_hz, loop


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

    def start_track(self, *args: str, overrun: float | None = LOADED_OVERRUN,
                    state_timeout: float | None = LOADED_STATE_TIMEOUT) -> subprocess.Popen:
        """`swmrctl track` on the bus's target and robot file, with `hardware.control_overrun` at `overrun` and
        `hardware.joint_state_timeout` at `state_timeout` (None: the file's own; a `--robot` among `args` is used
        as given)."""
        return self.start("track", "-m", "swmrctl.cli", "track", "--target", self.target, "--robot",
                          self.robot_file(overrun, state_timeout), "--namespace", self.namespace, "--domain-id",
                          str(self.domain), "--quiet", "--out", str(self.tmp / "run"), *args)

    def robot_file(self, overrun: float | None = LOADED_OVERRUN,
                   state_timeout: float | None = LOADED_STATE_TIMEOUT) -> str:
        """The bus's robot file, or a copy of it with `hardware.control_overrun` and `joint_state_timeout` set."""
        if overrun is None and state_timeout is None:
            return str(self.robot.source)
        import yaml

        data = yaml.safe_load(Path(self.robot.source).read_text())
        for key, value in (("control_overrun", overrun), ("joint_state_timeout", state_timeout)):
            if value is not None:
                data["hardware"][key] = value
        path = self.tmp / f"{Path(self.robot.source).stem}-loaded-{overrun}-{state_timeout}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        return str(path)

    def start_odometry_listener(self) -> subprocess.Popen:
        """An rclpy node of the ROS test venv that subscribes odometry and /tf (ros_wire_node.py), subscribed."""
        env = ros_node_env(self.domain, self.tmp / "fastdds.xml")
        process = self.start("ros", str(WIRE_NODE), "odometry", "--namespace", self.namespace,
                             executable=str(ROS_PYTHON), env=env)
        wait_until(lambda: '"ready"' in self.output("ros") or process.poll() is not None, 30)
        assert process.poll() is None, self.output("ros")
        return process

    def odometry_heard_during_a_run(self) -> dict:
        """A run along QUARTER_TURN on the fake robot, and what the odometry listener heard meanwhile. The run
        comes to rest on its own (exit 0; or exit 1 with the run completed: on a loaded machine, load 4-6, the
        tracker ended a quarter turn 0.17 m off its goal; how well it tracks is the closed-loop tests' concern,
        what is published here is this one's)."""
        listener = self.start_odometry_listener()
        self.start_fake()
        track = self.start_track("--trajectory", str(quarter_turn(self.tmp)))
        status = track.wait(timeout=60)
        assert status == 0 or (status == 1 and json.loads((self.tmp / "run" / "summary.json").read_text())
                               ["result"]["completed"]), self.output("track")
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


# ------------------------------------------------------------------------------ how a run stops, measured


def drive_command_spy(bus: Bus) -> Spy:
    """A spy on the topic that carries the bus target's drive commands."""
    if bus.target == "mpo700":
        return bus.spy("joint_trajectory", JointTrajectory)
    return bus.spy("drive_commands", Float64MultiArray)


def commanded_speeds(bus: Bus, spy: Spy) -> list[tuple[float, np.ndarray]]:
    """(arrival time, every wheel's commanded drive speed |v_iW| [m/s]) of each drive command the spy heard."""
    radius = bus.robot.wheel_radius
    if bus.target == "mpo700":  # the drive joints' velocities, in the robot file's joint order
        return [(t, np.abs(np.asarray(m.points[0].velocities[0::2])) * radius) for t, m in spy.messages]
    return [(t, np.abs(np.asarray(m.data)) * radius) for t, m in spy.messages]


def wait_until_travelled(odometry: Spy, track: subprocess.Popen, distance: float = 0.1) -> None:
    """Until the run's odometry (a spy on `odom`) has the base `distance` [m] from where it started (or `swmrctl
    track` ended): it is under way, past steering its wheels into the start."""

    def travelled() -> float:
        poses = [m.pose.pose.position for _, m in odometry.messages[:1] + odometry.messages[-1:]]
        return math.dist((poses[0].x, poses[0].y), (poses[-1].x, poses[-1].y)) if poses else 0.0

    wait_until(lambda: travelled() >= distance or track.poll() is not None, 60)


def robot_writer(states: Spy) -> int:
    """The publication handle of the first writer the joint-state spy heard (the fake robot, started first)."""
    return states.messages[0][1].sample_info.publication_handle


def measured_speeds(bus: Bus, states: Spy) -> list[tuple[float, np.ndarray]]:
    """(arrival time, every wheel's drive speed [m/s]) of each joint state the fake robot published."""
    joints = [w.drive.joint for w in bus.robot.hardware.wheels]
    robot = robot_writer(states)
    return [(t, np.abs([m.velocity[m.name.index(j)] for j in joints]) * bus.robot.wheel_radius)
            for t, m in list(states.messages) if m.sample_info.publication_handle == robot]


def assert_ramped_to_rest(bus: Bus, commands: Spy, failed_at: float, begins_within: float,
                          states: Spy | None = None) -> dict:
    """After a failure at `failed_at` (monotonic): the drive commands never beyond the drive limit; from
    `begins_within` s after it on, every wheel's commanded speed never rises and falls no faster than the drive
    deceleration bound allows (a = robot bounds.drive_acceleration, on the times the commands arrived, with two
    periods' slack for the spy's thread); the rest command (every drive 0) comes within `begins_within` + v/a
    (v: the fastest commanded speed at the failure) + 0.15 s, and within the issue's v_max/a + 1 s; and the fake
    robot's own joint states (`states`) show every drive at rest (< 0.01 m/s) by then + 0.3 s. Returns the
    measured times [s after the failure]."""
    wait_until(lambda: commands.messages and not np.any(commanded_speeds(bus, commands)[-1][1]), 10)
    cmds = commanded_speeds(bus, commands)
    v_max = bus.robot.bounds.drive_velocity[1]
    a = bus.robot.bounds.drive_acceleration[1]
    period = 1.0 / bus.robot.control.rate_hz
    assert max(float(np.max(v)) for _, v in cmds) <= v_max + 1e-9
    before = [v for t, v in cmds if t <= failed_at]
    v_failed = float(np.max(before[-1])) if before else 0.0
    ramp = [(t, v) for t, v in cmds if t >= failed_at + begins_within]
    for (t0, v0), (t1, v1) in zip(ramp, ramp[1:]):
        assert np.all(v1 <= v0 + 1e-12), (t1 - failed_at, v0, v1)
        assert np.all(v0 - v1 <= a * (t1 - t0 + 2 * period) + 1e-9), (t1 - failed_at, v0, v1)
    rest = next(t for t, v in cmds if t >= failed_at and not np.any(v)) - failed_at
    assert rest <= begins_within + v_failed / a + 0.15, (rest, v_failed)
    assert rest <= v_max / a + 1.0
    measured = {"commanded_rest_s": rest, "speed_at_failure": v_failed}
    if states is not None:
        wait_until(lambda: states.messages[-1][0] > failed_at + rest + 0.3, 5)
        speeds = measured_speeds(bus, states)
        moving = [t for t, v in speeds if np.any(v >= 0.01)]
        measured["measured_rest_s"] = (moving[-1] if moving else failed_at) - failed_at
        assert measured["measured_rest_s"] <= rest + 0.3, measured
    return measured


# ------------------------------------------------------------------------------ one writer per input


class SecondJointStateWriter:
    """A second DDS writer on the robot's joint-state topic, in this process: once swmrctl's reader has matched it,
    it republishes the fake robot's newest joint state (heard by the spy `states`) with every steering 0.4 rad off,
    every velocity 0 and a fresh stamp, at 100 Hz. `first`: the monotonic time it saw swmrctl's reader matched
    (the reader matches it at the same discovery exchange)."""

    def __init__(self, bus: Bus, states: Spy):
        self.bus, self.states = bus, states
        self.writer = DataWriter(bus.participant, bus.topic("joint_states", JointState), qos=QOS)
        self.first: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _matched_elsewhere(self) -> bool:
        ours = self.bus.participant.get_guid()
        return any(self.writer.get_matched_subscription_data(h).participant_key != ours
                   for h in self.writer.get_matched_subscriptions())

    def _run(self) -> None:
        steer = {w.steer.joint for w in self.bus.robot.hardware.wheels}
        while not self._matched_elsewhere() and not self._stop.wait(0.002):
            pass
        self.first = time.monotonic()
        robot = robot_writer(self.states)
        while not self._stop.is_set():
            newest = next(m for _, m in reversed(self.states.messages)
                          if m.sample_info.publication_handle == robot)
            position = [p + 0.4 if name in steer else p for name, p in zip(newest.name, newest.position)]
            msg = JointState(newest.header, list(newest.name), position, [0.0] * len(position),
                             [0.0] * len(position))
            msg.header.stamp = Time.from_seconds(time.time())
            self.writer.write(msg)
            self._stop.wait(0.01)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def start_interop_writer(bus: Bus, later: bool) -> subprocess.Popen:
    """A real ROS 2 node (ros2_interop_node.py), up, whose rclpy publisher on the robot's joint-state topic (every
    steering 0.4 rad, velocities 0, at 100 Hz, for 30 s) is created at once, or (`later`) when it gets SIGUSR1."""
    joints = [j for w in bus.robot.hardware.wheels for j in (w.drive.joint, w.steer.joint)]
    env = ros_node_env(bus.domain, bus.tmp / "fastdds.xml")
    process = bus.start("ros", str(INTEROP_NODE), "--namespace", bus.namespace, "--topic",
                        bus.robot.hardware.topics.joint_states, "--joints", ",".join(joints),
                        "--steer-positions", ",".join(["0.4"] * bus.robot.n), "--commands", "1000000",
                        *(["--publish-on-sigusr1"] if later else []), executable=str(ROS_PYTHON), env=env)
    wait_until(lambda: '"ready"' in bus.output("ros") or process.poll() is not None, 30)
    assert process.poll() is None, bus.output("ros")
    return process


def second_writer_tests(trajectory: Callable[[Path], Path]) -> tuple[Callable, Callable]:
    """The tests of one writer per input every ROS target's file runs against its fake robot (the file's `bus`
    fixture), for the file to bind to names of its own that begin with test_:

    - a second joint-state writer mid-run (a cyclonedds writer of this process, or an rclpy publisher of a real
      ROS 2 node) is a fault: the stop begins within 0.2 s of its first sample reaching swmrctl (measured: the
      drive commands fall from then on, at the deceleration bound), the base is at rest within v/a of it, exit 1
      with the reason named;
    - a second writer already there refuses the start: exit 1, the reason named, nothing commanded.
    """

    @pytest.mark.parametrize("kind", ["cyclonedds", "rclpy"])
    def mid_run(bus, kind):
        if kind == "rclpy" and not ROS_PYTHON.exists():
            pytest.skip(NO_ROS)
        commands, states = drive_command_spy(bus), bus.spy("joint_states", JointState)
        odometry = bus.spy("odom", Odometry)
        node = start_interop_writer(bus, later=True) if kind == "rclpy" else None
        bus.start_fake()
        track = bus.start_track("--trajectory", str(trajectory(bus.tmp)))
        wait_until_travelled(odometry, track)
        assert track.poll() is None, bus.output("track")
        if kind == "rclpy":  # the node is up: its publisher appears now
            node.send_signal(signal.SIGUSR1)
            wait_until(lambda: second_heard(states) is not None, 10)
            first = second_heard(states)
        else:
            writer = SecondJointStateWriter(bus, states)
            wait_until(lambda: writer.first is not None, 10)
            first = writer.first
        try:
            assert track.wait(timeout=30) == 1, bus.output("track")
            # From the writer's first sample heard here (rclpy) or its creation (cyclonedds): the time includes
            # swmrctl's discovery of it, which Fast DDS's announcements make slower and less regular (0.04-0.4 s).
            measured = assert_ramped_to_rest(bus, commands, first, 0.2 if kind == "cyclonedds" else 0.5, states)
        finally:
            if kind == "cyclonedds":
                writer.close()
        output = bus.output("track")
        topic = dds_topic(bus.namespace, bus.robot.hardware.topics.joint_states)
        assert f"SecondWriter during the run: a second writer on {topic}: " in output, output
        assert "one writer per robot input" in output and "brought to rest" in output and "Traceback" not in output
        print(f"second writer ({kind}): {measured}")

    @pytest.mark.parametrize("kind", ["cyclonedds", "rclpy"])
    def at_start(bus, kind):
        if kind == "rclpy" and not ROS_PYTHON.exists():
            pytest.skip(NO_ROS)
        commands = drive_command_spy(bus)
        bus.start_fake()
        if kind == "rclpy":
            start_interop_writer(bus, later=False)
        else:
            writer = bus.writer("joint_states", JointState)  # matched, silent  # noqa: F841 (kept)
        track = bus.start_track("--trajectory", str(trajectory(bus.tmp)))
        assert track.wait(timeout=60) == 1, bus.output("track")
        output = bus.output("track")
        topic = dds_topic(bus.namespace, bus.robot.hardware.topics.joint_states)
        assert f"error: a second writer on {topic}: " in output and "Nothing was commanded" in output, output
        assert "Traceback" not in output
        time.sleep(0.2)
        assert commands.messages == []

    return mid_run, at_start


def second_heard(states: Spy) -> float | None:
    """When the joint-state spy first heard a writer other than the robot's, or None."""
    robot = robot_writer(states) if states.messages else None
    return next((t for t, m in list(states.messages) if m.sample_info.publication_handle != robot), None)


def stop_tests(trajectory: Callable[[Path], Path]) -> tuple[Callable, Callable]:
    """How a failure mid-run stops the robot, on every ROS target against its fake robot (the file's `bus` fixture),
    for the file to bind to names of its own that begin with test_: from what the wheels measurably do, every drive
    ramped to zero at the deceleration bound, the steering held, at rest within v/a of the failure's detection
    (assert_ramped_to_rest):

    - the joint-state stream lost while the base moves (the fake mutes it for 1 s; the wheels are seen again after);
    - the controller failing mid-run (an exception in the tracker's step, in this process: a solver's failure).
    """

    def lost_stream(bus):
        commands, states = drive_command_spy(bus), bus.spy("joint_states", JointState)
        odometry = bus.spy("odom", Odometry)
        fake = bus.start_fake("--fault", "mute:1.0", "--fault-after", "1e9")
        track = bus.start_track("--trajectory", str(trajectory(bus.tmp)), state_timeout=None)  # that watchdog's test
        wait_until_travelled(odometry, track)
        fake.send_signal(signal.SIGUSR1)  # mute from now on
        assert track.wait(timeout=60) == 1, bus.output("track")
        output = bus.output("track")
        assert "JointStatesLost during the run: no joint state on" in output and "brought to rest" in output, output
        # The last joint state before the gap, found by the fake's stamps (this process's spy may lag on a busy
        # machine, its arrival times do not tell the gap).
        robot = robot_writer(states)

        def gaps() -> list[float]:
            heard = [(t, m.header.stamp.seconds()) for t, m in list(states.messages)
                     if m.sample_info.publication_handle == robot]
            return [t0 for (t0, s0), (_, s1) in zip(heard, heard[1:]) if s1 - s0 > 0.5]

        # (the fake publishes again 1 s after muting: on an idle machine swmrctl has exited before that)
        wait_until(lambda: gaps(), 10)
        lost = gaps()[0]
        measured = assert_ramped_to_rest(bus, commands, lost, bus.robot.hardware.joint_state_timeout + 0.1, states)
        assert measured["speed_at_failure"] > 0.05, measured  # it was moving
        print(f"lost joint-state stream: {measured}")

    def controller_fails(bus, monkeypatch):
        from hw.mpo700 import Mpo700
        from hw.ros2_control import Ros2Control
        from swmrctl.scenario import build_scenario
        from swmrctl.errors import RunFailed
        from swmrctl.run.loop import run_loop

        commands, states = drive_command_spy(bus), bus.spy("joint_states", JointState)
        bus.start_fake()
        scenario = build_scenario(bus.robot.source, trajectory(bus.tmp), "clarabel-rti")
        target = {"mpo700": Mpo700, "ros2-control": Ros2Control}[bus.target](
            scenario.robot, scenario.reference.start_pose(), bus.ros)
        step, failed = scenario.tracker.step, []

        def failing_step(meas):
            cmd, info = step(meas)
            if info.state.name == "MOVING" and float(np.max(np.abs(cmd.drive_velocity))) > 0.05:
                failed.append(time.monotonic())
                raise FloatingPointError("injected")
            return cmd, info

        monkeypatch.setattr(scenario.tracker, "step", failing_step)
        try:
            with pytest.raises(RunFailed, match="FloatingPointError during the run: injected; the robot was brought "
                                                "to rest"):
                run_loop(scenario.tracker, target, 60.0, realtime=True)
        finally:
            target.close()
        measured = assert_ramped_to_rest(bus, commands, failed[0], 0.05, states)
        print(f"controller failure: {measured}")

    return lost_stream, controller_fails

"""Target mpo700 over DDS, on loopback only: against the fake MPO-700 drive node (its own process), its safety
behaviour, the dry run, and interop with a real ROS 2 node.

Every test gets its own domain id (drawn at random per run) and namespace, so that concurrent runs on one
machine do not hear each other. CYCLONEDDS_URI is set to the loopback configuration of dds_loopback.py before any
participant exists, here and in every process the tests start.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from dds_bus import (  # noqa: E402  (sets CYCLONEDDS_URI)
    NO_ROS, Bus, Spy, assert_dry_run_table, assert_in_real_time, assert_ramped_to_rest, second_writer_tests, stop_tests, target_tests, wait_until,
)
from dds_loopback import FASTDDS_LOOPBACK, ROS_PYTHON  # noqa: E402

from swmrctl.interfaces import State, WheelCommand  # noqa: E402
from hw.mpo700 import Mpo700  # noqa: E402
from hw.ros_types import (  # noqa: E402
    EMFREE,
    EmergencyStopState,
    JointState,
    JointTrajectory,
    JointTrajectoryPoint,
    Odometry,
    dds_topic,
)
from swmrctl.scenario import build_scenario  # noqa: E402
from swmrctl.config import load_robot  # noqa: E402
from swmrctl.errors import RunFailed  # noqa: E402
from swmrctl.run.loop import run_loop  # noqa: E402

from conftest import FULL_RUN, ROOT, edited, invoke, shipped_text, write_file  # noqa: E402
from test_baselines import short_line  # noqa: E402

ROBOT = load_robot("mpo700")
JOINTS = [name for w in ROBOT.hardware.wheels for name in (w.drive.joint, w.steer.joint)]


@pytest.fixture
def bus(tmp_path):
    b = Bus(tmp_path, ROBOT, "mpo700", "fake_drive")
    yield b
    b.close()


def drive_velocities(msg: JointTrajectory) -> list[float]:
    return list(msg.points[0].velocities[0::2])


def moving(spy: Spy) -> bool:
    return any(abs(v) > 1e-3 for _, msg in spy.messages for v in drive_velocities(msg))


def assert_brought_to_rest(commands: Spy) -> None:
    """The last command stops every drive and holds every steering angle."""
    last = commands.messages[-1][1]
    assert drive_velocities(last) == [0.0] * ROBOT.n
    assert list(last.points[0].velocities[1::2]) == [0.0] * ROBOT.n


def robot_file(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    return write_file(tmp_path, "robot.yaml", edited(shipped_text("robot", "mpo700"), *edits))


# ----------------------------------------------------------------------------------- command line


@pytest.mark.parametrize("args,needle", [
    (["--target", "sim", "--dry-run"], "--dry-run applies to a real robot"),
    (["--target", "sim", "--namespace", "robot"], "--namespace applies to a real robot"),
    (["--target", "mpo700", "--namespace", "2robot"], "--namespace must be a ROS 2 namespace"),
    (["--target", "mpo700", "--domain-id", "233"], "--domain-id must be in 0..232"),
    (["--target", "mpo700", "--robot", "duo2"], "has no `hardware` section"),
])
def test_bad_robot_options_exit_2(args, needle):
    result = invoke("track", *args, "-q")
    assert result.exit_code == 2, result.output
    assert needle in result.output and "Traceback" not in result.output


def test_bad_ros_domain_id_exits_2(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "robot")
    result = invoke("track", "--target", "mpo700", "-q")
    assert result.exit_code == 2 and "ROS_DOMAIN_ID must be a whole number" in result.output


def test_missing_cyclonedds_names_the_extra(monkeypatch):
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "cyclonedds" else find_spec(name, *a))
    result = invoke("track", "--target", "mpo700", "-q")
    assert result.exit_code == 2
    assert "needs the package cyclonedds" in result.output and "pip install -e '.[mpo700]'" in result.output


# ------------------------------------------------------------------------------------------- a full run


def test_tracks_the_circle_against_the_fake_drive(bus):
    commands = bus.spy("joint_trajectory", JointTrajectory)
    states = bus.spy("joint_states", JointState)
    track = bus.start_track("--trajectory", "circle-tangent")
    time.sleep(1.5)  # swmrctl waits for the driver; it must not publish meanwhile
    assert track.poll() is None, bus.output("track")
    assert commands.messages == []
    bus.start_fake()
    assert track.wait(timeout=150) == 0, bus.output("track")

    summary = json.loads((bus.tmp / "run" / "summary.json").read_text())
    assert summary["target"] == "mpo700"
    # The fake drive's wheels stand parallel (0 rad); the circle starts about its center (0.20-0.29 rad).
    assert summary["fsm_states"] == ["Ready", "NoICR", "Ready", "Starting", "Moving", "Stopping", "Ready"]
    assert summary["bounds"]["violations"] == 0
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["final"]["e_p"] < 0.02
    assert summary["tracking"]["e_p_max"] < 0.05
    # In real time: one step per control period (behind it only by the steps the summary counts as late).
    assert_in_real_time(summary, ROBOT.control.rate_hz)
    span = commands.messages[-1][0] - commands.messages[0][0]
    assert span == pytest.approx(summary["duration_s"], rel=0.05)

    # Nothing before the first joint state (each spy's own thread stamps arrivals: they may lag one another by a
    # few GIL switches on a loaded machine, 0.107 s once in CI; the silence before the robot started is checked above).
    assert commands.messages[0][0] > states.messages[0][0] - 0.5
    assert len(commands.messages) == summary["steps"]
    msg = commands.messages[-1][1]
    assert list(msg.joint_names) == JOINTS and len(msg.points) == 1
    assert len(msg.points[0].positions) == len(msg.points[0].velocities) == 2 * ROBOT.n
    assert msg.points[0].time_from_start.nanosec == round(1e9 / ROBOT.control.rate_hz)
    assert_brought_to_rest(commands)


def test_a_final_approach_over_the_wire(tmp_path):
    """The final approach against the fake drive in real time (steering positions, 100 Hz joint states, odometry):
    with its tolerance set below what the stop lands (0.2 mm / 0.2 mrad), the base at rest after the short line
    is steered in place to the approach's ICR, rolls onto the final pose and is brought to rest again."""
    text = edited(shipped_text("robot", "mpo700"),
                  ("control:\n", "control:\n  approach_distance: 0.0002\n  approach_angle: 0.0002\n"))
    tight = load_robot(str(write_file(tmp_path, "mpo700-tight.yaml", text)))
    bus = Bus(tmp_path, tight, "mpo700", "fake_drive")
    try:
        bus.start_fake()
        track = bus.start_track("--trajectory", str(short_line(tmp_path)))
        assert track.wait(timeout=90) == 0, bus.output("track")
    finally:
        bus.close()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["final_approaches"] >= 1, summary["first_rest"]
    assert summary["fsm_states"][-6:] == ["Stopping", "NoICR", "Ready", "Starting", "Stopping", "Ready"]
    print(f"over the wire: rested {1e3 * summary['first_rest']['e_p']:.2f} mm / "
          f"{1e3 * summary['first_rest']['e_theta']:.2f} mrad off, after {summary['final_approaches']} final "
          f"approach(es) {1e3 * summary['final']['e_p']:.2f} mm / {1e3 * summary['final']['e_theta']:.2f} mrad")
    assert summary["singularity"]["steering_flips"] == 0 and summary["bounds"]["violations"] == 0
    assert summary["final"]["e_p"] <= summary["first_rest"]["e_p"]
    assert summary["final"]["e_p"] < 0.001 and summary["final"]["e_theta"] < 0.001


def test_line_from_parallel_wheels_against_the_fake_drive(bus):
    """Issue 16: the fake drive's wheels stand at 0 rad, 1.54 rad off the line's start configuration. The old
    tracker started along x and chattered (22-309 steering flips, steering rates up to 233 rad/s asked for)."""
    bus.start_fake("--steering", "0,0,0,0")
    track = bus.start_track("--trajectory", "line")
    assert track.wait(timeout=60) == 0, bus.output("track")
    summary = json.loads((bus.tmp / "run" / "summary.json").read_text())
    assert summary["fsm_states"] == ["Ready", "NoICR", "Ready", "Starting", "Moving", "Stopping", "Ready"]
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["bounds"]["violations"] == 0
    assert summary["bounds"]["steer_velocity_max_abs"] <= ROBOT.bounds.steer_velocity[1] + 1e-6
    assert summary["tracking"]["e_p_max"] < 0.05
    assert summary["final"]["e_p"] < 0.02


# each baseline along a short line; the odometry and /tf a ROS 2 node hears (dds_bus.target_tests)
test_each_baseline_against_the_fake_drive, test_a_ros2_node_hears_odometry_and_tf_during_a_run = \
    target_tests(short_line)

# one writer per input: a second joint-state writer mid-run stops the robot, one at start refuses it (dds_bus)
test_a_second_joint_state_writer_stops_the_robot, test_a_second_joint_state_writer_refuses_the_start = \
    second_writer_tests(short_line)

# a lost joint-state stream and a failing controller: the drives ramped to rest from what they do (dds_bus)
test_a_lost_joint_state_stream_ramps_the_robot_to_rest, test_a_failing_controller_ramps_the_robot_to_rest = \
    stop_tests(short_line)


# --------------------------------------------------------------------------------------------- safety


def start_moving(bus, *fake_args: str, **loaded) -> tuple[Spy, subprocess.Popen, subprocess.Popen]:
    commands = bus.spy("joint_trajectory", JointTrajectory)
    fake = bus.start_fake(*fake_args)
    track = bus.start_track("--trajectory", "circle-tangent", **loaded)
    wait_until(lambda: moving(commands) or track.poll() is not None, 30)
    assert track.poll() is None, bus.output("track")
    return commands, fake, track


def test_lost_joint_states_stop_the_robot(bus):
    commands, fake, track = start_moving(bus, state_timeout=None)  # the watchdog at its 0.1 s
    killed = time.monotonic()
    fake.kill()
    assert track.wait(timeout=30) == 1
    output = bus.output("track")
    assert "JointStatesLost during the run: no joint state on" in output and "brought to rest" in output
    assert "Traceback" not in output
    assert "(hardware.joint_state_timeout 0.1 s)" in output
    assert_brought_to_rest(commands)
    assert_ramped_to_rest(bus, commands, killed, ROBOT.hardware.joint_state_timeout + 0.1)


def test_emergency_stop_stops_the_robot(bus):
    """The driver stops the wheels itself; swmrctl's commands ramp down from what they measurably do, at the
    deceleration bound (dds_bus.assert_ramped_to_rest: at rest within v/a of the e-stop)."""
    estop, states = bus.spy("emergency_stop_state", EmergencyStopState), bus.spy("joint_states", JointState)
    commands, fake, track = start_moving(bus, "--emergency-stop-after", "1.0")
    assert track.wait(timeout=30) == 1
    output = bus.output("track")
    assert "the robot's emergency stop is EMSTOP (software)" in output and "brought to rest" in output
    assert "Traceback" not in output
    assert_brought_to_rest(commands)
    pressed = next(t for t, msg in estop.messages if msg.emergency_state != EMFREE)
    assert_ramped_to_rest(bus, commands, pressed, 0.2, states)


def test_sigterm_stops_the_robot(bus):
    commands, fake, track = start_moving(bus)
    track.send_signal(signal.SIGTERM)
    assert track.wait(timeout=30) == 1
    assert "interrupted; the robot was brought to rest" in bus.output("track")
    assert_brought_to_rest(commands)


def test_controller_exception_stops_the_robot(bus, monkeypatch):
    commands = bus.spy("joint_trajectory", JointTrajectory)
    bus.start_fake()
    scenario = build_scenario("mpo700", "circle-tangent", "clarabel-rti")
    previous = signal.getsignal(signal.SIGTERM)
    target = Mpo700(scenario.robot, scenario.reference.start_pose(), bus.ros)
    assert signal.getsignal(signal.SIGTERM) is not previous  # SIGTERM stops the run while the target is open
    step, steps = scenario.tracker.step, itertools.count()

    def failing_step(meas):
        if next(steps) == 75:
            raise FloatingPointError("injected")
        return step(meas)

    monkeypatch.setattr(scenario.tracker, "step", failing_step)
    try:
        with pytest.raises(RunFailed, match="FloatingPointError during the run: injected; the robot was brought to rest"):
            run_loop(scenario.tracker, target, 60.0, realtime=True)
    finally:
        target.close()
    assert signal.getsignal(signal.SIGTERM) is previous
    wait_until(lambda: len(commands.messages) >= 76, 5)
    assert moving(commands)
    assert_brought_to_rest(commands)


def test_wheels_without_an_icr_are_regulated_first(bus):
    # Wheels 1 and 3 along x, 2 and 4 along y: no point is the ICR of all four.
    bus.start_fake("--steering", "0,1.5708,0,1.5708")
    scenario = build_scenario("mpo700", "line", "clarabel-rti")
    tracker = scenario.tracker
    target = Mpo700(scenario.robot, scenario.reference.start_pose(), bus.ros)
    states, beta = [], None
    try:
        deadline = time.monotonic() + 20
        while tracker.state != State.STARTING and time.monotonic() < deadline:
            meas = target.measure()
            beta = meas.beta
            cmd, info = tracker.step(meas)
            target.command(cmd)
            if not states or states[-1] != info.state:
                states.append(info.state)
            time.sleep(tracker.period)
    finally:
        if beta is not None:
            target.bring_to_rest(beta)
        target.close()
    assert states == [State.NOICR, State.READY]
    assert tracker.state == State.STARTING


def test_nothing_is_published_without_joint_states(bus):
    commands = bus.spy("joint_trajectory", JointTrajectory)
    robot = robot_file(bus.tmp, ("  # startup_timeout: 5.0", "  startup_timeout: 1.0"))
    track = bus.start_track("--robot", str(robot))
    assert track.wait(timeout=30) == 1
    output = bus.output("track")
    assert "did not answer within 1 s: no joint states on rt/" in output
    assert "no emergency stop state on" in output and "Nothing was commanded" in output
    time.sleep(0.2)
    assert commands.messages == []
    assert not (bus.tmp / "run").exists()


def test_unknown_joint_names_are_reported(bus):
    robot = robot_file(bus.tmp, ("mpo_700_caster_back_left_joint", "caster_rear_left"))
    bus.start_fake()  # the shipped robot file: its joint names differ from the one swmrctl reads
    track = bus.start_track("--robot", str(robot))
    assert track.wait(timeout=30) == 2
    output = bus.output("track")
    assert "lack the joints caster_rear_left named in the robot file's hardware.wheels" in output
    assert "Nothing was commanded" in output and "Traceback" not in output


# ------------------------------------------------------------------------------------------- dry run


def test_dry_run_reads_the_robot_and_sends_nothing(bus):
    # Signs and offsets apply both ways: the fake drive reports, and swmrctl reads back, beta = 0.3 everywhere.
    robot = robot_file(
        bus.tmp,
        ("steer: {joint: mpo_700_caster_back_left_joint}", "steer: {joint: mpo_700_caster_back_left_joint, "
                                                           "sign: -1, offset: 1.5}"),
        ("drive: {joint: mpo_700_wheel_front_left_joint}", "drive: {joint: mpo_700_wheel_front_left_joint, sign: -1}"),
    )
    commands = bus.spy("joint_trajectory", JointTrajectory)
    odometry = bus.spy("odom", Odometry)
    bus.start_fake("--steering", "0.3,0.3,0.3,0.3", robot=str(robot))
    trajectory = bus.tmp / "line.yaml"
    trajectory.write_text(shipped_text("trajectory", "line") + "start_pose: [1.0, 0.0, 0.0]\n")
    track = bus.start_track("--robot", str(robot), "--trajectory", str(trajectory), "--dry-run")
    assert track.wait(timeout=30) == 0, bus.output("track")
    output = bus.output("track")
    assert "warning: start_pose and start_steering of the trajectory file are ignored on a real robot" in output
    assert f"Would publish on {dds_topic(bus.namespace, 'drives/joint_trajectory')} (nothing was sent)" in output
    assert_dry_run_table(output, ROBOT, ("drive", "velocity", "steer", "position", "beta"), shifted=3)
    time.sleep(0.3)
    assert commands.messages == [] and odometry.messages == []
    assert not (bus.tmp / "run").exists()


# ------------------------------------------------------------------------------------ the fake drive


def test_fake_drive_rejects_malformed_commands(bus):
    states = bus.spy("joint_states", JointState)
    bus.start_fake()
    writer = bus.writer("joint_trajectory", JointTrajectory)
    wait_until(lambda: writer.get_matched_subscriptions(), 10)
    velocities = [2.0 if k % 2 == 0 else 0.0 for k in range(len(JOINTS))]

    def command(velocities, positions=(0.0,) * len(JOINTS)):
        writer.write(JointTrajectory(joint_names=JOINTS, points=[
            JointTrajectoryPoint(positions=list(positions), velocities=list(velocities))]))

    def last_drive_velocities():
        msg = states.messages[-1][1]
        return [msg.velocity[msg.name.index(w.drive.joint)] for w in ROBOT.hardware.wheels]

    for _ in range(25):
        command(velocities)
        time.sleep(0.02)
    assert last_drive_velocities() == pytest.approx([2.0] * ROBOT.n)
    for _ in range(5):
        command(velocities[:6])  # wheel 4's drive joint comes last: it has no velocity
        time.sleep(0.02)
    assert last_drive_velocities() == [0.0] * ROBOT.n
    assert "rejected malformed JointTrajectory: wheel 4 lacks its drive velocity" in bus.output("fake")
    command(velocities, positions=[0.0] * 5)  # wheels 3 and 4 have no steering position
    wait_until(lambda: "wheel 3 lacks its steering position, wheel 4 lacks its steering position"
               in bus.output("fake"), 5)


# ---------------------------------------------------------------------------------- a real ROS 2 node



@pytest.mark.skipif(not ROS_PYTHON.exists(), reason=NO_ROS)
def test_a_ros2_node_sees_our_topics_and_takes_our_commands(bus):
    profile = bus.tmp / "fastdds.xml"
    profile.write_text(FASTDDS_LOOPBACK)
    steer = [0.1, -0.2, 2.9, -3.0]
    out, err = open(bus.tmp / "ros.out", "w"), open(bus.tmp / "ros.err", "w")
    node = subprocess.Popen(
        [str(ROS_PYTHON), str(ROOT / "tests" / "ros2_interop_node.py"), "--namespace", bus.namespace,
         "--joints", ",".join(JOINTS), "--steer-positions", ",".join(map(str, steer)), "--commands", "5"],
        stdout=out, stderr=err,
        env={**os.environ, "ROS_DOMAIN_ID": str(bus.domain), "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
             "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile),
             "FASTDDS_DEFAULT_PROFILES_FILE": str(profile)},
    )
    bus.processes.append(node)
    emergency = bus.writer("emergency_stop_state", EmergencyStopState)
    stop = threading.Event()

    def publish_emergency_free():  # the relay board's part, which no ROS wheel brings (neo_msgs2)
        while not stop.wait(0.1):
            emergency.write(EmergencyStopState())

    publisher = threading.Thread(target=publish_emergency_free, daemon=True)
    publisher.start()
    try:
        target = Mpo700(ROBOT, (0.0, 0.0, 0.0), bus.ros)
        try:
            meas = target.measure()
            np.testing.assert_allclose(meas.beta, steer)
            rate = np.array([0.5, -0.5, 1.0, 0.0])
            drive = np.array([0.09, 0.18, -0.09, 0.0])
            for _ in range(20):
                target.command(WheelCommand(meas.beta, rate, drive))
                time.sleep(0.02)
        finally:
            target.close()
        assert node.wait(timeout=30) == 0, (bus.tmp / "ros.err").read_text()
    finally:
        stop.set()
        publisher.join()
    lines = [json.loads(line) for line in (bus.tmp / "ros.out").read_text().splitlines()]
    graph = lines[-1]["topics"]
    ns = "/" + bus.namespace
    assert graph[f"{ns}/drives/joint_trajectory"] == ["trajectory_msgs/msg/JointTrajectory"]
    assert graph[f"{ns}/drives/joint_states"] == ["sensor_msgs/msg/JointState"]
    assert graph[f"{ns}/emergency_stop_state"] == ["neo_msgs2/msg/EmergencyStopState"]
    commands = [line for line in lines[:-1] if "joint_names" in line]  # after its {"ready": true}
    assert len(commands) >= 5
    for received in commands:
        assert received["joint_names"] == JOINTS and received["points"] == 1
        period = 1 / ROBOT.control.rate_hz
        np.testing.assert_allclose(received["positions"][1::2], np.array(steer) + rate * period)
        np.testing.assert_allclose(received["velocities"][0::2], drive / ROBOT.wheel_radius)
        np.testing.assert_allclose(received["velocities"][1::2], rate)
        assert received["time_from_start"] == pytest.approx(period, abs=1e-9)

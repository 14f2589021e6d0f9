"""The watchdogs of the ROS targets (issue 16 §3, §4), by fault injection against the fake robots (their own
processes; hw/fake_robot.py's --fault) and by signals to `swmrctl track`, on loopback only (dds_bus.py): stamps
the clock does not bear out, a silent e-stop, a stalled control loop, stale, frozen and non-finite joint states,
and every way to stop.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import time

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from dds_bus import LOADED_OVERRUN, Bus, quarter_turn, wait_until  # noqa: E402  (sets CYCLONEDDS_URI)

from hw.mpo700 import Mpo700  # noqa: E402
from hw.ros_types import Float64MultiArray, JointState, JointTrajectory, Odometry  # noqa: E402
from swmrctl.scenario import build_scenario  # noqa: E402
from swmrctl.config import load_robot  # noqa: E402
from swmrctl.errors import RunFailed  # noqa: E402
from swmrctl.run.loop import run_loop  # noqa: E402

from conftest import edited, shipped_data, shipped_text, write_file, write_yaml  # noqa: E402
from test_mpo700 import ROBOT as MPO700, bus, drive_velocities, moving  # noqa: E402,F401  (bus: the fixture)

SWERVE3 = load_robot("swerve3")


def assert_brought_to_rest(commands) -> None:
    """The last command stops every drive and holds every steering angle, with finite values only."""
    point = commands.messages[-1][1].points[0]
    assert drive_velocities(commands.messages[-1][1]) == [0.0] * MPO700.n
    assert list(point.velocities[1::2]) == [0.0] * MPO700.n
    assert all(math.isfinite(v) for v in [*point.positions, *point.velocities])


def start_moving(bus: Bus, *fake_args: str, track_args=(), overrun=LOADED_OVERRUN):
    """The fake drive with `fake_args`, and `swmrctl track` on the quarter turn, moving."""
    commands = bus.spy("joint_trajectory", JointTrajectory)
    fake = bus.start_fake(*fake_args)
    track = bus.start_track("--trajectory", str(quarter_turn(bus.tmp)), *track_args, overrun=overrun)
    wait_until(lambda: moving(commands) or track.poll() is not None, 30)
    assert track.poll() is None, bus.output("track")
    return commands, fake, track


def assert_stopped(bus: Bus, track, commands, *needles: str) -> str:
    assert track.wait(timeout=30) == 1, bus.output("track")
    output = bus.output("track")
    for needle in needles:
        assert needle in output, output
    assert "Traceback" not in output
    assert_brought_to_rest(commands)
    return output


# ------------------------------------------------------------------------- §3: odometry and the stamps


@pytest.mark.parametrize("offset", ["-3600", "zero", "3600"])
def test_a_burst_of_bad_stamps_does_not_throw_the_odometry(bus, offset):
    """Issue 16: a burst stamped an hour ago made the pose jump 36.7 m, a zero stamp 14.9 m; a stamp an hour ahead
    gave 157 flips. Rejected, counted in the summary, and the run tracks as without them."""
    odometry = bus.spy("odom", Odometry)
    commands, fake, track = start_moving(bus, "--fault", f"burst:{offset}", "--fault-after", "3.0")  # moving
    assert track.wait(timeout=60) == 0, bus.output("track")
    summary = json.loads((bus.tmp / "run" / "summary.json").read_text())
    # The odometry published never jumped: consecutive poses at most a step's travel apart.
    poses = [(m.pose.pose.position.x, m.pose.pose.position.y) for _, m in odometry.messages]
    assert max(math.dist(p, q) for p, q in zip(poses, poses[1:])) < 0.05
    # Tracked as without the burst (9-13 mm at most; more on a loaded machine, where the fake lags).
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["final"]["e_p"] < 0.05 and summary["tracking"]["e_p_max"] < 0.2
    assert summary["odometry"]["rejected_stamps"] == 5, summary["odometry"]
    assert summary["odometry"]["accepted_stamps"] > 500


def test_stamps_the_clock_does_not_bear_out_stop_the_robot(bus):
    """A clock step of an hour back on the robot (or a replayed bag only): every stamp rejected."""
    commands, fake, track = start_moving(bus, "--fault", "stamps:-3600", "--fault-after", "1.0")
    assert_stopped(bus, track, commands, "OdometryUntrusted during the run",
                   "rejected within 1 s (more than 10", "the odometry cannot be trusted", "brought to rest")


def test_joint_states_sent_too_long_ago_stop_the_robot(bus):
    """Joint states arriving in time but stamped 0.3 s ago (buffered, or a lagging clock): stale by their stamps."""
    commands, fake, track = start_moving(bus, "--fault", "stamps:-0.3", "--fault-after", "1.0")
    assert_stopped(bus, track, commands, "during the run", "brought to rest")


# ------------------------------------------------------------------------------------------ §4: inputs


def test_a_silent_emergency_stop_topic_is_an_emergency_stop(bus):
    commands, fake, track = start_moving(bus, "--fault", "silent-estop", "--fault-after", "1.0")
    assert_stopped(bus, track, commands, "EmergencyStop during the run: no emergency stop state on",
                   "(hardware.emergency_stop_timeout 0.5 s): a silent emergency stop is a stop", "brought to rest")


def test_a_silent_emergency_stop_topic_stops_a_ros2_control_base(tmp_path):
    base = Bus(tmp_path, SWERVE3, "ros2-control", "fake_ros2_control")
    try:
        robot = str(write_file(base.tmp, "robot.yaml", edited(
            shipped_text("robot", "swerve3"),
            ("  # topics:                  # relative", "  topics: {emergency_stop: emergency_stop}\n  #"))))
        drive = base.spy("drive_commands", Float64MultiArray)
        base.start_fake("--fault", "silent-estop", "--fault-after", "1.0", robot=robot)
        track = base.start_track("--trajectory", str(quarter_turn(base.tmp)), "--robot", robot)
        assert track.wait(timeout=30) == 1, base.output("track")
        output = base.output("track")
    finally:
        base.close()
    assert "a silent emergency stop is a stop" in output and "brought to rest" in output
    assert any(abs(v) > 1e-3 for _, msg in drive.messages for v in msg.data)
    assert list(drive.messages[-1][1].data) == [0.0] * SWERVE3.n


@pytest.mark.parametrize("after", ["1.0", "3.0"])  # while the wheels are steered into the start, and while moving
def test_frozen_joint_states_stop_the_robot(bus, after):
    """Issue 16: joint states frozen for 1 s (a stale second publisher, freshly stamped) gave 0.185 m error."""
    commands, fake, track = start_moving(bus, "--fault", "frozen", "--fault-after", after)
    assert_stopped(bus, track, commands, "JointStatesLost during the run", "have not changed for",
                   "(hardware.frozen_joint_state_timeout 0.3 s)", "brought to rest")


def test_one_nan_drive_velocity_ends_the_run(bus):
    commands, fake, track = start_moving(bus, "--fault", "nan-velocity", "--fault-after", "1.0")
    assert_stopped(bus, track, commands, "has no finite position or velocity for mpo_700_wheel_",
                   "brought to rest")


def test_nan_drive_positions_never_reach_a_command(bus):
    """NaN drive positions in every joint state (not used by the odometry): the run goes on, and no command, the
    rest command at the end included, carries a NaN."""
    commands, fake, track = start_moving(bus, "--fault", "nan-position", "--fault-after", "0.5")
    time.sleep(1.0)
    track.send_signal(signal.SIGTERM)
    assert_stopped(bus, track, commands, "interrupted", "brought to rest")
    for _, msg in commands.messages:
        assert all(math.isfinite(v) for v in [*msg.points[0].positions, *msg.points[0].velocities])


def test_a_stalled_control_loop_brings_the_robot_to_rest(bus):
    """Issue 16: swmrctl stopped for 0.3 s (SIGSTOP) commanded 0.24 m/s at once on resume, from the standstill the
    driver's trajectory_timeout had brought the wheels to."""
    commands, fake, track = start_moving(bus, overrun=None)  # the watchdog at its default 0.1 s
    time.sleep(1.0)
    os.kill(track.pid, signal.SIGSTOP)
    time.sleep(0.3)
    resumed = time.monotonic()
    os.kill(track.pid, signal.SIGCONT)
    assert_stopped(bus, track, commands, "ControlLoopStalled during the run: the control loop stalled",
                   "(more than hardware.control_overrun 0.1 s late)", "brought to rest")
    after = [msg for at, msg in commands.messages if at > resumed]
    assert after and all(drive_velocities(msg) == [0.0] * MPO700.n for msg in after)


def test_a_stall_while_the_joint_states_are_taken_in_is_the_loops(bus, monkeypatch):
    """CI: SIGSTOP landed while a step took in the joint states; the samples that came meanwhile waited in the
    stopped reader, the newest one taken was 0.32 s old, and the run blamed the robot's joint states. The stall
    is ours: reported as the control loop's, and the robot brought to rest."""
    commands = bus.spy("joint_trajectory", JointTrajectory)
    bus.start_fake()
    scenario = build_scenario("mpo700", "circle-tangent", "clarabel-rti")
    target = Mpo700(scenario.robot, scenario.reference.start_pose(), bus.ros)
    receive, steps, resumed = target._receive, itertools.count(), []

    def stalled_receive(*args, **kwargs):
        receive(*args, **kwargs)  # taken in; then the process stops before the watchdogs look
        if next(steps) == 150:
            time.sleep(0.3)
            resumed.append(time.monotonic())

    monkeypatch.setattr(target, "_receive", stalled_receive)
    try:
        with pytest.raises(RunFailed, match="ControlLoopStalled during the run: the control loop stalled: "
                                            r"0\.3\d\d s while a step took in the joint states"):
            run_loop(scenario.tracker, target, 60.0, realtime=True)
    finally:
        target.close()
    wait_until(lambda: len(commands.messages) >= 150, 5)
    assert moving(commands)
    after = [msg for at, msg in commands.messages if at > resumed[0]]
    assert after and all(drive_velocities(msg) == [0.0] * MPO700.n for msg in after)
    assert_brought_to_rest(commands)


def test_a_late_step_within_the_overrun_loses_no_joint_state(bus, tmp_path, monkeypatch):
    """CI at load 8-10: serve's step came 0.17 s late (within its control_overrun), the reader kept only the last
    10 of the 17 joint states published meanwhile, and the odometry saw its stamps jump 0.17 s ("the odometry has a
    gap": the robot's fault, a run failed). A late step within the overrun is the loop's to count, not a gap: the
    reader keeps a second of joint states and every one is integrated."""
    data = shipped_data("robot", "mpo700")
    data["hardware"]["control_overrun"] = 0.4
    robot = write_yaml(tmp_path, "mpo700-overrun.yaml", data)
    bus.start_fake()
    scenario = build_scenario(str(robot), str(quarter_turn(tmp_path)), "clarabel-rti")
    target = Mpo700(scenario.robot, scenario.reference.start_pose(), bus.ros)
    receive, steps, late = target._receive, itertools.count(), []

    def late_receive(*args, **kwargs):
        if next(steps) == 150:
            before = target.intake.stamps.accepted
            time.sleep(0.25)  # 25 joint states at the fake's 100 Hz come meanwhile
            receive(*args, **kwargs)
            late.append(target.intake.stamps.accepted - before)
        else:
            receive(*args, **kwargs)

    monkeypatch.setattr(target, "_receive", late_receive)
    try:
        result = run_loop(scenario.tracker, target, 60.0, realtime=True)
    except RunFailed as failed:
        raise AssertionError(f"{failed} after {next(steps) - 1} steps") from None
    finally:
        target.close()
    assert late and late[0] >= 20, late  # every joint state of the late step's 0.25 s taken in and accepted
    assert result.failure is None, result.failure


# --------------------------------------------------------------------------------------- every way to stop


def test_sighup_brings_the_robot_to_rest(bus):
    commands, fake, track = start_moving(bus)
    track.send_signal(signal.SIGHUP)
    assert_stopped(bus, track, commands, "interrupted; the robot was brought to rest")


def test_a_double_sigint_still_brings_the_robot_to_rest(bus):
    commands, fake, track = start_moving(bus)
    track.send_signal(signal.SIGINT)
    time.sleep(0.002)
    track.send_signal(signal.SIGINT)
    assert_stopped(bus, track, commands, "interrupted; the robot was brought to rest")


def test_sigterm_while_waiting_for_the_driver_exits_1_saying_so(bus):
    commands = bus.spy("joint_trajectory", JointTrajectory)
    states = bus.writer("joint_states", JointState)
    track = bus.start_track("--trajectory", "line")
    wait_until(lambda: states.get_matched_subscriptions() or track.poll() is not None, 60)  # it is waiting
    time.sleep(0.3)
    assert track.poll() is None, bus.output("track")
    track.send_signal(signal.SIGTERM)
    assert track.wait(timeout=30) == 1
    output = bus.output("track")
    assert "interrupted (SIGTERM) while waiting for the MPO-700 driver" in output, output
    assert "Nothing was commanded" in output and "Traceback" not in output
    assert commands.messages == []


def test_an_emergency_stop_pressed_at_start_moves_nothing_and_says_so(bus):
    commands = bus.spy("joint_trajectory", JointTrajectory)
    bus.start_fake("--emergency-stop-pressed")
    track = bus.start_track("--trajectory", "line")
    assert track.wait(timeout=30) == 1
    output = bus.output("track")
    assert "the robot's emergency stop is EMSTOP (software) at start" in output, output
    assert "Nothing was commanded" in output and "brought to rest" not in output and "Traceback" not in output
    time.sleep(0.2)
    assert commands.messages == []


# ------------------------------------------------------------------------ the rules' logic, on a simulated clock


def test_the_ramp_to_rest_falls_at_the_deceleration_bound_on_the_time_that_passed():
    """RestRamp: from the measured drive velocities (one beyond the limit clipped to it), every drive at most the
    limit, falling by the bound times the time that really passed (late steps included), sign kept, to 0 in v/a."""
    from hw.stop_requests import RestRamp

    ramp = RestRamp([0.1, 0.2, 0.3, 0.4], [0.3, -0.9, 1.2, 0.0], deceleration=0.5, limit=0.9, start=100.0)
    assert ramp.duration == pytest.approx(1.8)
    period, previous = 0.01, np.array([0.3, -0.9, 0.9, 0.0])
    for now in [100.0, 100.01, 100.05, 100.3, 100.31, 101.0, 101.79]:  # late steps among them
        cmd = ramp.command(now, period)
        elapsed = now - 100.0 + period
        np.testing.assert_allclose(np.abs(cmd.drive_velocity), np.maximum([0.3 - 0.5 * elapsed, 0.9 - 0.5 * elapsed,
                                                                           0.9 - 0.5 * elapsed, 0.0], 0.0))
        assert np.all(np.abs(cmd.drive_velocity) <= np.abs(previous) + 1e-12)
        assert np.all(cmd.drive_velocity * previous >= 0)  # never reversed
        np.testing.assert_array_equal(cmd.beta, [0.1, 0.2, 0.3, 0.4])
        np.testing.assert_array_equal(cmd.steer_rate, 0.0)
        previous = cmd.drive_velocity
    assert not np.any(ramp.command(101.8, period).drive_velocity)


def test_the_loop_watch_counts_late_steps_on_the_time_that_passed(monkeypatch):
    """A late step (within control_overrun) is counted, not a stall; the summary's behind_s is the time the steps
    fell behind the period's grid."""
    from hw import loop_watch

    clock = iter([0.0, 0.01, 0.02, 0.06, 0.07, 0.08, 0.2])
    monkeypatch.setattr(loop_watch.time, "monotonic", lambda: next(clock))
    watch = loop_watch.LoopWatch(0.01, 0.1)
    for _ in range(6):
        watch.measured()
    counters = watch.counters()
    assert (counters["steps"], counters["late_steps"]) == (6, 1)
    assert counters["interval_max_s"] == pytest.approx(0.04) and counters["behind_s"] == pytest.approx(0.03)
    with pytest.raises(loop_watch.ControlLoopStalled, match="0.120 s between two steps"):
        watch.measured()  # 0.12 s after the last: more than a period + control_overrun

"""Issue 25, point 1-2: whatever fails while the base moves (a burst of solver failures, a lost plan, NaN in the state,
an estimate the wheels cannot produce, a command of several times a limit, a watchdog), every wheel is brought to
rest from what it measurably does, within its deceleration bound, the steering held, and the run exits 1 naming
the fault; on the kinematic simulator and on MuJoCo (the stop is the tracker's: target-independent)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swmrctl.scenario import build_scenario, execute, make_target
from swmrctl.errors import RunFailed
from swmrctl.interfaces import Target
from swmrctl.run.loop import LoopFailed
from swmrctl.tracker import rest
from test_nmpc import FailingBackend

FAIL_AT = 225  # the control step at which the failure is injected: 3 s in, the MPO-700 moving on its circle


class Injected(Target):
    """A target that passes everything on, and at its FAIL_AT-th measurement injects `what`: "nan" (the pose
    measured NaN), "watchdog" (measure raises, as a ROS target's watchdog does, and every measurement after it)."""

    def __init__(self, inner: Target, what: str | None):
        self.inner, self.what, self.measured = inner, what, 0
        self.name, self.realtime = inner.name, inner.realtime
        self.drives: list[np.ndarray | None] = []  # every measurement's drive velocities

    def measure(self):
        self.measured += 1
        if self.what == "watchdog" and self.measured >= FAIL_AT:
            raise RunFailed("injected watchdog: no joint state")
        meas = self.inner.measure()
        self.drives.append(None if meas.drive is None else meas.drive.copy())
        if self.what == "nan" and self.measured == FAIL_AT:
            meas.pose = np.array([np.nan, meas.pose[1], meas.pose[2]])
        return meas

    def command(self, cmd):
        self.inner.command(cmd)

    def true_pose(self):
        return self.inner.true_pose()

    @property
    def slip(self):
        return self.inner.slip

    def bring_to_rest(self, beta):
        self.inner.bring_to_rest(beta)


def run(target_name: str, what: str, robot: str = "mpo700", trajectory: str = "circle-tangent"):
    scenario = build_scenario(robot, trajectory, "clarabel-rti")
    tr = scenario.tracker
    if what == "burst":
        nmpc = scenario.controller.nmpc
        nmpc.backend = FailingBackend(nmpc.backend, fail=set(range(FAIL_AT - 40, FAIL_AT + 40)))
    if what == "estimate":
        step, calls = tr.step, []

        def injected(meas):
            calls.append(meas.t)
            if len(calls) == FAIL_AT:
                tr.estimate.omega = -23286.0  # the issue's: no wheel of the base can turn it at that
            return step(meas)

        tr.step = injected
    if what == "command":
        commands, calls = scenario.controller.moving_commands, []

        def asking_too_much(*args):
            beta, rates, drive, speed = commands(*args)
            calls.append(1)
            if len(calls) == FAIL_AT - 40:  # Moving began some 40 steps in
                drive[1] = -10.4  # the figure eight's: 11.6 times the MPO-700's limit
            return beta, rates, drive, speed

        scenario.controller.moving_commands = asking_too_much
    target = Injected(make_target(target_name, scenario), what if what in ("nan", "watchdog") else None)
    try:
        log, summary = execute(scenario, target, "clarabel-rti", target_name, keep_rows=True)
        failed = False
    except LoopFailed as exc:
        log, summary, failed = exc.log, exc.summary, True
    finally:
        target.close()
    return scenario, target, log, summary, failed


def assert_rests_from_what_the_wheels_do(scenario, target, log, summary, t_fail: float):
    robot = scenario.robot
    (lo_v, hi_v), (lo_a, hi_a) = robot.bounds.drive_velocity, robot.bounds.drive_acceleration
    v_max, a_max = max(-lo_v, hi_v), min(-lo_a, hi_a)
    period = 1.0 / robot.control.rate_hz
    rows = log.rows
    after = [r for r in rows if r.t >= t_fail - 1e-9]
    assert after, "no step after the failure"
    t_rest = rows[-1].t
    assert t_rest - t_fail <= v_max / a_max + 1.0, (t_fail, t_rest)
    drives = np.array([r.cmd.drive_velocity for r in after])
    rates = np.array([r.cmd.steer_rate for r in after])
    # every wheel to zero within its deceleration bound, the steering held
    assert np.all(np.abs(np.diff(np.abs(drives), axis=0)) <= a_max * period + 1e-9)
    assert np.all(rates[1:] == 0) and np.all(drives[-1] == 0)
    assert np.ptp(np.array([r.cmd.beta for r in after[1:]]), axis=0).max() < 1e-12
    # ... from what the wheels measurably did at the failure (never faster)
    first = len(rows) - len(after)
    before = [d for d in target.drives[:first + 1] if d is not None]
    assert np.max(np.abs(drives[0])) <= np.max(np.abs(before[-1])) + 1e-9
    # nothing beyond a limit was sent, and the run says why it failed
    assert summary["bounds"]["violations"] == 0
    assert summary["result"]["ok"] is False and summary["fault"]
    assert summary["fsm_states"][-1] == "Ready"
    return t_rest


def failure_time(log, summary) -> float:
    faults = [e["t"] for e in summary["events"] if e["event"].startswith("fault")]
    return faults[0]


CASES = ["burst", "nan", "estimate", "command", "watchdog"]


@pytest.mark.parametrize("what", CASES)
def test_a_failure_in_the_simulator_rests_the_wheels_from_what_they_do(what):
    scenario, target, log, summary, failed = run("sim", what)
    assert failed == (what == "watchdog")
    t_fail = failure_time(log, summary)
    assert_rests_from_what_the_wheels_do(scenario, target, log, summary, t_fail)
    assert np.max(np.abs(target.inner.drive_velocity)) < 1e-9  # the simulator's wheels are at rest
    expected = {"burst": "no plan left", "nan": "the measured pose is not finite", "estimate": "cannot produce it",
                "command": "wheel 2 was commanded a driving velocity of -10.4 m/s", "watchdog": "injected watchdog"}[what]
    assert expected in summary["fault"]
    reasons = " ".join(summary["result"]["reasons"])
    assert ("plan ran out" if what == "burst" else expected) in reasons


@pytest.mark.parametrize("what", CASES)
def test_a_failure_in_mujoco_rests_the_wheels_from_what_they_do(what):
    pytest.importorskip("mujoco")
    scenario, target, log, summary, failed = run("mujoco", what)
    t_fail = failure_time(log, summary)
    assert_rests_from_what_the_wheels_do(scenario, target, log, summary, t_fail)
    measured = [d for d in target.drives if d is not None][-1]
    assert np.max(np.abs(measured)) < scenario.robot.control.stop_speed or what == "watchdog"


def test_a_command_of_several_times_a_limit_is_a_fault_not_clamped():
    """The command check (rest.command_fault) refuses what the clamp would cut to the limit."""
    scenario = build_scenario("mpo700", "circle-tangent", "clarabel-rti")
    bounds = scenario.robot.bounds
    from swmrctl.interfaces import WheelCommand

    n = scenario.robot.n
    ok = WheelCommand(np.zeros(n), np.zeros(n), np.full(n, 0.95))  # beyond the limit by a margin: clamped
    assert rest.command_fault(ok, np.zeros(3), np.zeros(3), bounds) is None
    bad = WheelCommand(np.zeros(n), np.zeros(n), np.array([0.0, -3.0 * 0.9 - 0.01, 0.0, 0.0]))
    why = rest.command_fault(bad, np.zeros(3), np.zeros(3), bounds)
    assert why.startswith("wheel 2 was commanded a driving velocity of -2.71 m/s, more than 3 times its limit")
    steer = WheelCommand(np.zeros(n), np.array([0.0, 0.0, 40.0, 0.0]), np.zeros(n))
    assert "wheel 3 was commanded a steering rate" in rest.command_fault(steer, np.zeros(3), np.zeros(3), bounds)
    assert "not finite" in rest.command_fault(ok, np.zeros(3), np.array([0.0, math.nan, 0.0]), bounds)


def test_the_rest_ramp_scales_every_wheel_alike_at_the_bound():
    ramp = rest.RestRamp(np.zeros(2), np.array([0.6, -0.3]), 0.5, 0.1)
    commands = []
    while ramp.zero_steps == 0:
        commands.append(ramp.command().drive_velocity)
    commands = np.array(commands)
    assert len(commands) == 12 and np.allclose(commands[:, 0], -2 * commands[:, 1])  # 0.6 m/s at 0.5 m/s^2: 1.2 s
    assert np.allclose(np.diff(np.r_[0.6, commands[:, 0]]), -0.05)
    assert not ramp.over(np.array([0.01, 0.0]), 0.003) and ramp.over(np.array([0.001, 0.0]), 0.003)


def test_the_20_hz_rounded_figure_eight_rests_within_3_s_of_its_failure(tmp_path):
    """Issue 25: the shipped lemniscate sampled at 20 Hz, positions rounded to 1 mm, `orientation: {mode: tangent}`
    on the MPO-700: the tangent of the rounded rows at the resting start is noise; the run's stop then spun the base
    for 95 s with 7,100 clamped commands. Whether or not the reference tracks, nothing beyond a limit is sent and
    a failure ends at rest within 3 s."""
    from conftest import invoke, write_file

    from swmrctl.config import load_trajectory
    from swmrctl.run.log_schema import read_log
    from swmrctl.trajectory import build_reference

    ref = build_reference(load_trajectory("lemniscate"))
    rows = ["t,x,y,theta"]
    for t in np.arange(0.0, ref.duration + 1e-9, 0.05):
        x, y, theta = ref.sample(float(t))[0]
        rows.append(f"{t:.2f},{x:.3f},{y:.3f},{theta:.3f}")
    write_file(tmp_path, "eight.csv", "\n".join(rows) + "\n")
    trajectory = write_file(tmp_path, "eight.yaml", "name: eight-20hz\npath: {type: samples, file: eight.csv}\n"
                                                    "orientation: {mode: tangent}\n")
    out = tmp_path / "run"
    result = invoke("track", "--robot", "mpo700", "--trajectory", str(trajectory), "--out", str(out), "--quiet")
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert result.exit_code == (0 if summary["result"]["ok"] else 1), result.output
    assert summary["bounds"]["violations"] == 0
    states, log = read_log(out / "log.csv", 4)
    assert states[-1] == "Ready" and all(log[f"drive_velocity_{i}"][-1] == 0 for i in range(1, 5))
    if summary["fault"] is not None:
        times = {e["event"].split(":")[0]: e["t"] for e in summary["events"]}
        assert log["t"][-1] - times["fault"] <= 3.0
        assert log["t"][-1] <= times["fault"] + 3.0 and summary["duration_s"] < 40

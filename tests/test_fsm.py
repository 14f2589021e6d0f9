"""Every FSM rule (swmrctl.tracker.fsm.RULES) driven on its own: a fresh tracker on the mpo700's controller and
the circle-tangent reference, put into the rule's source state, one fake measurement, then the rule has fired
(or, just outside its guard, has not). No scenario is run."""

import numpy as np
import pytest

from solvers.base import Solution
from swmrctl.config import load_robot, load_trajectory
from swmrctl.controller import Controller
from swmrctl.interfaces import Measurement, State
from swmrctl.kinematics import integrate_pose
from swmrctl.sweep.worker import failure_class
from swmrctl.tracker import Tracker
from swmrctl.tracker.fsm import RULES
from swmrctl.tracker.phases import NOICR_GRACE, NOICR_PATIENCE, NOICR_WINDOW, settle_time
from swmrctl.tracker.stop_planner import CLOSEST_AFTER_END, Approach
from swmrctl.trajectory import build_reference

NO_ICR = np.array([0.3, -0.5, 1.0, 0.2])  # these wheel axes have no common point
T = 10.0  # the fake measurements' time


@pytest.fixture(scope="module")
def parts():
    robot = load_robot("mpo700")
    return Controller(robot, "clarabel-rti"), build_reference(load_trajectory("circle-tangent"))


@pytest.fixture
def tracker(parts):
    """The tracker, its stop rules deciding on the step they are asked at (they hold for rule_hold steps and
    crawling for crawl_time besides in a run: test_late_steps)."""
    tr = Tracker(*parts)
    tr.ctl = tr.ctl.model_copy(update={"rule_hold": 1, "crawl_time": 0.0})
    return tr


def start_pose(tr):
    return tr.ref.start_pose()


def start_beta(tr):
    return tr.start_configuration(start_pose(tr), np.zeros(tr.n))


def step(tr, pose, beta, t=T):
    return tr.step(Measurement(t, np.asarray(pose, float), np.asarray(beta, float)))


def icr_on_joint_1(tr):
    """Steering angles whose axes all meet at wheel 1's steering joint (the base would turn about it)."""
    px, py = tr.kinematics.positions[0]
    twist = np.array([py, -px, 1.0])  # icr_point = (-v_y / omega, v_x / omega) = (px, py)
    joint = tr.kinematics.joint_velocities(twist)
    return np.arctan2(joint[:, 1], joint[:, 0])  # wheel 1's joint does not move: angle 0


def test_the_rules_are_one_table_with_a_name_and_an_event_each():
    names = [rule.name for rule in RULES]
    assert names == ["initial_icr", "initial_no_icr", "landed", "noicr_overdue", "start_configuration_needed",
                     "trajectory_available", "start_speed_reached", "overrun", "turns_back", "at_rest_on_goal",
                     "nearest_rest", "closest_after_end", "crawling", "no_plan", "final_approach",
                     "final_approach_overdue", "final_approach_start", "final_approach_stop", "at_rest"]
    events = [rule.event for rule in RULES if rule.event is not None]
    assert len(set(events)) == len(events)
    moving_ends = [rule for rule in RULES if rule.source is State.MOVING]
    assert all(rule.next is State.STOPPING and rule.chained for rule in moving_ends)


# ------------------------------------------------------------------------- the first step
def test_initial_icr(tracker):
    cmd, info = step(tracker, start_pose(tracker), start_beta(tracker))
    assert info.rules[0] == "initial_icr" and info.state == State.READY
    assert np.all(cmd.drive_velocity == 0) and np.all(cmd.steer_rate == 0)


def test_initial_no_icr(tracker):
    cmd, info = step(tracker, start_pose(tracker), NO_ICR)
    assert info.rules == ["initial_no_icr"] and info.state == State.NOICR == tracker.state
    assert np.any(cmd.steer_rate != 0)  # regulating the steering, the base at rest
    np.testing.assert_allclose(cmd.drive_velocity, tracker.kinematics.d * cmd.steer_rate)


# ------------------------------------------------------------------------- NoICR
def test_landed(tracker):
    pose, target = start_pose(tracker), start_beta(tracker)
    tracker.state = State.NOICR
    # on its target: NoICR commands the landing step, and it is Ready from the next step on
    _, info = step(tracker, pose, target)
    assert info.rules == [] and info.state == State.NOICR and tracker.landed
    _, info = step(tracker, pose, target)
    assert info.rules[0] == "landed" and info.events[0] == "ICR reached" and info.state == State.READY


def test_not_landed_while_off_target_or_without_icr(tracker):
    pose, target = start_pose(tracker), start_beta(tracker)
    tracker.state = State.NOICR
    _, info = step(tracker, pose, target + 0.1)  # off the target: regulating, no landing step
    assert info.rules == [] and not tracker.landed
    tracker.landed = True
    _, info = step(tracker, pose, NO_ICR)  # landed, but the wheels admit no ICR
    assert info.rules == [] and tracker.state == State.NOICR


def test_landed_on_the_mean_error_under_steering_noise(tracker):
    """Measurements 5 mrad either side of the target (noise 5x noicr_tolerance): no single one within it, their mean
    over NOICR_WINDOW and over its later half are, and NoICR lands on the later half's (it had never landed: a
    final approach steered on for a minute)."""
    pose, target = start_pose(tracker), start_beta(tracker)
    tracker.state = State.NOICR
    window = round(NOICR_WINDOW / tracker.period)
    for k in range(window - 1):
        _, info = step(tracker, pose, target + 0.005 * (-1) ** k, t=T + k * tracker.period)
        assert info.rules == [] and not tracker.landed
    cmd, info = step(tracker, pose, target + 0.005 * (-1) ** (window - 1), t=T + (window - 1) * tracker.period)
    assert tracker.landed and info.state == State.NOICR
    errors = -0.005 * (-1.0) ** np.arange(window)  # target - measured
    assert abs(errors.mean()) <= tracker.ctl.noicr_tolerance  # the window's mean, and its later half's:
    recent = errors[window // 2:].mean()  # where the landing step steers to
    np.testing.assert_allclose(cmd.steer_rate, np.full(tracker.n, recent / tracker.period), atol=1e-12)
    _, info = step(tracker, pose, target, t=T + window * tracker.period)
    assert info.rules[0] == "landed" and info.state == State.READY


def test_not_landed_on_a_mean_through_zero_while_the_wheels_overshoot(tracker):
    """A wheel that came from 5 mrad on one side and overshot to 5 mrad on the other (lag and latency): the whole
    window's mean is zero, its later half's is not, and NoICR regulates on."""
    pose, target = start_pose(tracker), start_beta(tracker)
    tracker.state = State.NOICR
    window = round(NOICR_WINDOW / tracker.period)
    for k in range(2 * (window // 2)):
        _, info = step(tracker, pose, target + (-0.005 if k < window // 2 else 0.005), t=T + k * tracker.period)
    assert info.rules == [] and not tracker.landed
    _, info = step(tracker, pose, target + 0.005, t=T + window * tracker.period)
    assert abs(np.mean(tracker.noicr.errors)) <= tracker.ctl.noicr_tolerance and not tracker.landed
    assert info.rules == [] and info.state == State.NOICR


def test_noicr_overdue(tracker):
    """Wheels that do not follow NoICR's commands (measured where they were): after NOICR_PATIENCE times the time
    the regulation needs, a fault, and the run ends at rest."""
    pose, beta = start_pose(tracker), start_beta(tracker) + 0.2
    tracker.state = State.NOICR
    step(tracker, pose, beta)
    limit = tracker.noicr.limit
    ctl = tracker.ctl
    needed = settle_time(0.2, ctl.noicr_tolerance, ctl.noicr_gain, min(-tracker.steer_lo, tracker.steer_hi))
    assert limit == pytest.approx(NOICR_PATIENCE * needed + NOICR_WINDOW + NOICR_GRACE)
    assert needed == pytest.approx(np.log(0.2 / ctl.noicr_tolerance) / ctl.noicr_gain)  # gain x 0.2 rad: below the bound
    _, info = step(tracker, pose, beta, t=T + limit)
    assert info.rules == [] and info.state == State.NOICR
    _, info = step(tracker, pose, beta, t=T + limit + tracker.period)
    assert info.rules == ["noicr_overdue"] and info.state == State.STOPPING and not tracker.finished
    assert tracker.fault.startswith("the wheels did not settle on the start configuration within")
    assert failure_class(f"a fault: {tracker.fault}") == "start configuration not reached"  # a sweep's row


# ------------------------------------------------------------------------- Ready
@pytest.mark.parametrize("wheels", ["no ICR", "ICR on a steering joint"])
def test_start_configuration_needed(tracker, wheels):
    beta = NO_ICR if wheels == "no ICR" else icr_on_joint_1(tracker)
    assert tracker.has_icr(beta) == (wheels != "no ICR")
    tracker.state, tracker.landed = State.READY, True
    cmd, info = step(tracker, start_pose(tracker), beta)
    assert info.rules == ["start_configuration_needed"] and info.events == ["start configuration needed"]
    assert info.state == State.READY and tracker.state == State.NOICR  # NoICR from the next step on
    assert tracker.noicr_target is None and not tracker.landed
    assert np.all(cmd.drive_velocity == 0) and np.all(cmd.steer_rate == 0)


@pytest.mark.parametrize("offset", [0.06, np.pi / 2])
def test_start_configuration_needed_for_parallel_wheels_that_point_elsewhere(tracker, offset):
    """Wheels that admit an ICR (parallel: at infinity) but not the reference's initial one are steered into it
    first: starting along their ICR left the NMPC to turn them under way (steering flips, clamps)."""
    beta = np.full(tracker.n, float(start_beta(tracker)[0]) + offset)
    assert tracker.usable_icr(beta)
    tracker.state = State.READY
    _, info = step(tracker, start_pose(tracker), beta)
    assert info.rules == ["start_configuration_needed"] and tracker.state == State.NOICR


def test_trajectory_available_with_wheels_turned_round(tracker):
    """The start configuration holds mod pi: a wheel turned round rolls the other way at the same ICR."""
    beta = start_beta(tracker) + np.pi * (np.arange(tracker.n) % 2)
    tracker.state = State.READY
    _, info = step(tracker, start_pose(tracker), beta)
    assert info.rules == ["trajectory_available"]


def test_trajectory_available(tracker):
    beta = start_beta(tracker)
    tracker.state = State.READY
    _, info = step(tracker, start_pose(tracker), beta)
    assert info.rules == ["trajectory_available"] and info.state == State.READY
    assert tracker.state == State.STARTING
    assert tracker.t_start == T + tracker.period  # the reference starts with the first Starting step
    np.testing.assert_array_equal(tracker.held_beta, beta)
    assert tracker.kappa == pytest.approx(tracker.kinematics.curvature(beta))
    assert abs(tracker.a_sign) == 1.0


def test_ready_after_the_run_stays_ready(tracker):
    tracker.state, tracker.finished = State.READY, True
    for beta in (start_beta(tracker), NO_ICR):
        _, info = step(tracker, start_pose(tracker), beta)
        assert info.rules == [] and tracker.state == State.READY


# ------------------------------------------------------------------------- Starting
def starting(tr, v):
    tr.state = State.STARTING
    tr.prepare_start(Measurement(T - tr.period, start_pose(tr), start_beta(tr)))
    tr.estimate.v, tr.estimate.omega = v, v * tr.kappa
    return tr.held_beta


def slowest_joint(tr):
    return float(np.min(tr.kinematics.joint_speeds(tr.estimate.twist(tr.held_beta[0]))))


def test_start_speed_reached(tracker):
    beta = starting(tracker, 0.3)
    assert slowest_joint(tracker) >= tracker.ctl.start_speed
    _, info = step(tracker, start_pose(tracker), beta)
    # (this reference starts slower than Starting hands over: its clock moves on, fsm._join_reference)
    assert info.rules == ["start_speed_reached"] and info.events[0] == "NMPC activated"
    assert info.state == State.MOVING == tracker.state  # the NMPC commands this very step
    assert info.solver_ok
    np.testing.assert_array_equal(np.abs(tracker.c.nmpc.signs), 1.0)


def test_starting_accelerates_below_start_speed(tracker):
    beta = starting(tracker, 0.0)
    _, info = step(tracker, start_pose(tracker), beta)
    assert info.rules == [] and info.state == State.STARTING
    a = tracker.a_sign * tracker.ctl.a_init
    np.testing.assert_allclose(info.u, [a, a * tracker.kappa, 0.0])
    assert tracker.estimate.v == pytest.approx(tracker.period * a)


# ------------------------------------------------------------------------- Moving
def final_pose(tr):
    return tr.ref.final_pose()


def behind_final(tr, distance):
    """A pose `distance` behind the final pose along its heading (the base translating along it, beta = 0)."""
    x, y, th = final_pose(tr)
    return np.array([x - distance * np.cos(th), y - distance * np.sin(th), th])


def moving(tr, tau, pose, v, rest_error=None):
    """One Moving step at reference time tau, the base at `pose` translating along its heading at v."""
    tr.state = State.MOVING
    tr.t_start = T - tau
    tr.estimate.v, tr.estimate.omega = v, 0.0
    tr.rest_error = rest_error
    tr.c.nmpc.activate(np.ones(tr.n))
    tr.beta_set = np.zeros(tr.n)  # what start_speed_reached's action sets: the steering held through Starting
    return step(tr, pose, np.zeros(tr.n))


def assert_moving_ended_by(tr, info, rule, gain=None):
    assert info.rules == [rule] and info.state == State.STOPPING == tr.state
    assert tr.moving_ended_by == rule
    assert tr.stop_gain == (tr.ctl.k_stop if gain is None else gain)
    assert tr.stopping_steps == 1  # Stopping has commanded this step


def test_moving_goes_on_without_a_rule(tracker):
    tau = 3.0
    _, info = moving(tracker, tau, tracker.ref.sample(tau)[0], 0.1)
    assert info.rules == [] and info.state == State.MOVING and info.solver_ok
    assert tracker.moving_ended_by is None and tracker.rest_error is None  # before the stop_lead window


def test_overrun(tracker):
    tau = tracker.ref.duration + tracker.ctl.overrun
    _, info = moving(tracker, tau, behind_final(tracker, 0.3), 0.0)
    assert_moving_ended_by(tracker, info, "overrun")
    assert info.events == ["reference overrun"]
    # at rest, but Stopping lasts at least one step: it ends at the next one
    _, info = step(tracker, behind_final(tracker, 0.3), np.zeros(tracker.n))
    assert info.rules == ["at_rest"] and tracker.finished


def test_turns_back(tracker):
    # 4 mm past the final pose near the reference's end: Algorithm 1 turns the base back
    _, info = moving(tracker, tracker.ref.duration - 0.3, behind_final(tracker, -0.004), 0.05)
    assert tracker.stop_gain > tracker.ctl.k_stop
    assert_moving_ended_by(tracker, info, "turns_back", tracker.stop_gain)
    assert info.events == ["the state trajectory turns back: stopping on the final pose",
                           f"stop gain K = {tracker.stop_gain:.2f} 1/s"]


def test_at_rest_on_goal(tracker):
    _, info = moving(tracker, tracker.ref.duration + 0.1, final_pose(tracker), 0.001)
    assert_moving_ended_by(tracker, info, "at_rest_on_goal")
    assert info.events == ["final pose reached (at rest on it)"]


def test_nearest_rest(tracker):
    # rests 3 mm short of the final pose (the tail below stop_speed), more than stop_margin worse than the least (0)
    _, info = moving(tracker, tracker.ref.duration - 1.0, behind_final(tracker, 0.05), 0.05,
                     rest_error=Approach(0.0, on_goal=True, ended=False))
    assert_moving_ended_by(tracker, info, "nearest_rest")
    assert info.events == ["final pose reached (nearest predicted rest)"]


def test_closest_after_end(tracker):
    # 10 cm past the final pose and moving on (not behind the reference: no catch-up): the landing stops it as
    # fast as the drives allow, 10.5 cm off, farther than the least prediction so far, 4 cm
    past, twist = behind_final(tracker, -0.1), np.array([0.05, 0.0, 0.0])
    gain, rest = tracker.planner.landing(past, twist, tracker.planner.bounded_k_stop(twist))
    assert gain == pytest.approx(tracker.planner.safe_gain(twist, tracker.ctl.rate_hz))  # K_max
    since_end = Approach(0.04, on_goal=False, ended=True)
    _, info = moving(tracker, tracker.ref.duration + 0.5, past, 0.05, rest_error=since_end)
    assert_moving_ended_by(tracker, info, "closest_after_end", gain)
    assert info.events == ["final pose reached (closest after the reference's end)", f"stop gain K = {gain:.2f} 1/s"]
    assert tracker.rest_error == since_end  # the tracker keeps the planner's approach
    _, info = moving(tracker, tracker.ref.duration + 0.5, past, 0.05, rest_error=Approach(0.2, on_goal=False, ended=True))
    # (not closer than 0.2 before: the planner does not stop; the NMPC, asked to turn back, may have no plan)
    assert CLOSEST_AFTER_END not in info.rules
    assert tracker.rest_error.least == pytest.approx(0.1 + (0.05 - tracker.ctl.stop_speed) / gain)


def test_a_base_behind_at_the_end_goes_on(tracker):
    # 10 cm behind the final pose along the reference after its end: the base catches up (CatchUp), no rule fires
    _, info = moving(tracker, tracker.ref.duration + 0.5, behind_final(tracker, 0.1), 0.05,
                     rest_error=Approach(0.04, on_goal=False, ended=True))
    assert info.rules == [] and info.state == State.MOVING
    assert tracker.caught_up is not None and tracker.caught_up.time < tracker.ref.duration - 0.1


def test_crawling(tracker, parts):
    # 5 cm short of the final pose, every joint at 4 mm/s: below half the sign constraints' epsilon (0.01 m/s)
    assert tracker.planner.crawl_speed == pytest.approx(0.5 * tracker.robot.nmpc.sign_epsilon)
    assert Tracker(*parts, without=frozenset({"starting"})).planner.crawl_speed == 0.0  # Moving begins at rest
    _, info = moving(tracker, tracker.ref.duration - 1.0, behind_final(tracker, 0.05), 0.004)
    assert_moving_ended_by(tracker, info, "crawling")
    assert info.events == ["a joint crawls off the goal: stopping where the base is"]
    _, info = moving(tracker, tracker.ref.duration - 1.0, behind_final(tracker, 0.05), 0.006)
    assert info.rules == [] and info.state == State.MOVING


class FailingBackend:
    def __init__(self, backend):
        self.backend, self.ocp = backend, backend.ocp

    def solve(self, w_guess, p):
        return Solution(w_guess, np.zeros(self.ocp.ng), False, "injected failure", 0.0, 0.0)


def test_no_plan(tracker, monkeypatch):
    nmpc = tracker.c.nmpc
    monkeypatch.setattr(nmpc, "backend", FailingBackend(nmpc.backend))
    tau = 3.0
    _, info = moving(tracker, tau, tracker.ref.sample(tau)[0], 0.1)  # activated: no plan yet
    # a fault: the wheels ramped down from what they do (the rest ramp, rest.py), not from the estimate
    assert info.rules == ["no_plan"] and info.state == State.STOPPING == tracker.state
    assert tracker.moving_ended_by == "no_plan" and tracker.fault == "the NMPC had no plan left"
    assert tracker.ramp is not None and tracker.ramp.steps == 1
    assert info.events[:2] == ["solver failed (injected failure)", "no plan left"]
    assert info.events[2].startswith("fault: the NMPC had no plan left")
    assert tracker.nmpc_failures == 1


def test_a_failure_with_a_plan_left_stays_in_moving(tracker, monkeypatch):
    nmpc = tracker.c.nmpc
    tau = 3.0
    pose = tracker.ref.sample(tau)[0]
    moving(tracker, tau, pose, 0.1)  # a plan
    monkeypatch.setattr(nmpc, "backend", FailingBackend(nmpc.backend))
    _, info = step(tracker, pose, np.zeros(tracker.n), t=T + tracker.period)
    assert info.rules == [] and info.state == State.MOVING and info.fallback
    assert tracker.fallback_steps == 1 and tracker.moving_ended_by is None


# ------------------------------------------------------------------------- Stopping
def stopping(tr, v, steps_taken=1):
    tr.state = State.STOPPING
    tr.held_beta = np.zeros(tr.n)
    tr.estimate.v, tr.estimate.omega = v, 0.0
    tr.stopping_steps = steps_taken


def test_at_rest(tracker):
    stopping(tracker, 0.0)
    cmd, info = step(tracker, final_pose(tracker), np.zeros(tracker.n))
    assert info.rules == ["at_rest"] and info.events == ["at rest"]
    assert info.state == State.READY == tracker.state and tracker.finished
    assert np.all(cmd.drive_velocity == 0)


def test_not_at_rest_above_stop_speed_or_on_the_first_stopping_step(tracker):
    stop_speed = tracker.ctl.stop_speed
    stopping(tracker, 1.01 * stop_speed)  # every joint moves at v along beta = 0
    _, info = step(tracker, final_pose(tracker), np.zeros(tracker.n))
    assert info.rules == [] and info.state == State.STOPPING
    np.testing.assert_allclose(info.u, [-tracker.stop_gain * 1.01 * stop_speed, 0.0, 0.0])
    stopping(tracker, 0.0, steps_taken=0)
    _, info = step(tracker, final_pose(tracker), np.zeros(tracker.n))
    assert info.rules == [] and not tracker.finished


# ------------------------------------------------------------------------- the final approach
def off_final(tr, ahead, left, turn):
    """The final pose moved by (ahead, left) in its own frame and turned by `turn`."""
    x, y, th = final_pose(tr)
    c, s = np.cos(th), np.sin(th)
    return np.array([x + c * ahead - s * left, y + s * ahead + c * left, th + turn])


def test_final_approach(tracker):
    stopping(tracker, 0.0)
    rest = off_final(tracker, -0.006, 0.002, 0.012)
    _, info = step(tracker, rest, np.zeros(tracker.n))
    assert info.rules == ["final_approach"] and info.state == State.NOICR == tracker.state
    assert info.events == ["at rest off the final pose: final approach", "final approach 1: 6.3 mm / 12.0 mrad off"]
    move = tracker.final_approach
    np.testing.assert_allclose(integrate_pose(rest, move.twist, 1.0), final_pose(tracker), atol=1e-12)
    np.testing.assert_array_equal(tracker.noicr_target, move.beta)  # NoICR steers the wheels to its ICR
    assert not tracker.finished and tracker.approaches == 1 and len(tracker.rests) == 1
    assert tracker.estimate.v == tracker.estimate.omega == 0.0


@pytest.mark.parametrize("rest", [(0.004, 0.0, 0.004), (0.06, 0.0, 0.0), (0.0, 0.0, 0.06)])
def test_no_final_approach_within_its_tolerance_or_beyond_the_goal(tracker, rest):
    stopping(tracker, 0.0)
    _, info = step(tracker, off_final(tracker, *rest), np.zeros(tracker.n))
    assert info.rules == ["at_rest"] and tracker.finished and tracker.approaches == 0


def test_no_final_approach_once_the_attempts_are_spent(tracker):
    stopping(tracker, 0.0)
    tracker.approaches = tracker.ctl.approach_attempts
    _, info = step(tracker, off_final(tracker, -0.006, 0.0, 0.0), np.zeros(tracker.n))
    assert info.rules == ["at_rest"] and tracker.finished


def test_final_approach_overdue(tracker):
    """A final approach whose wheels do not settle on its ICR is given up: the run ends at rest where it is."""
    stopping(tracker, 0.0)
    rest = off_final(tracker, -0.006, 0.002, 0.012)
    step(tracker, rest, np.zeros(tracker.n))
    beta = tracker.final_approach.beta + 0.01  # the wheels stay 10 mrad off
    _, info = step(tracker, rest, beta)
    limit = tracker.noicr.limit
    _, info = step(tracker, rest, beta, t=T + limit + tracker.period)
    assert info.rules == ["final_approach_overdue"] and info.state == State.READY and tracker.finished
    assert tracker.fault is None and tracker.final_approach is None and len(tracker.rests) == 2
    assert info.events[1].startswith("final approach 1: not within 0.001 rad of its ICR after")


def approach_configured(tr, ahead, left, turn):
    """The final approach's NoICR has landed: Ready, with the wheels on the move's ICR."""
    stopping(tr, 0.0)
    rest = off_final(tr, ahead, left, turn)
    step(tr, rest, np.zeros(tr.n))
    tr.state = State.READY
    return rest, tr.final_approach


def test_final_approach_start(tracker):
    rest, move = approach_configured(tracker, -0.006, 0.002, 0.012)
    _, info = step(tracker, rest, move.beta)
    assert info.rules == ["final_approach_start"] and info.state == State.READY and tracker.state == State.STARTING
    np.testing.assert_array_equal(tracker.held_beta, move.beta)
    # the fastest joint accelerates at a_init, along the move's twist
    _, info = step(tracker, rest, move.beta)
    assert info.rules == [] and info.state == State.STARTING
    twist = tracker.estimate.twist(move.beta[0])
    assert tracker.kinematics.fastest_joint_speed(twist) == pytest.approx(tracker.period * tracker.ctl.a_init)
    np.testing.assert_allclose(twist / np.linalg.norm(twist), move.twist / np.linalg.norm(move.twist), atol=1e-12)


def test_final_approach_stop(tracker):
    rest, move = approach_configured(tracker, -0.006, 0.002, 0.012)
    step(tracker, rest, move.beta)
    ended_by = tracker.moving_ended_by
    # the fastest joint travels `length` in the move; a stop with K = k_stop from speed v carries it
    # (v - stop_speed) / k_stop: at half of k_stop * length it lands short, and Starting goes on ...
    length = tracker.kinematics.fastest_joint_speed(move.twist)
    unit = move.twist / length

    def along(speed):
        tracker.estimate.v = tracker.kinematics.v1s(speed * unit, move.beta[0])
        tracker.estimate.omega = speed * unit[2]

    along(0.5 * tracker.ctl.k_stop * length)
    _, info = step(tracker, rest, move.beta)
    assert info.rules == [] and info.state == State.STARTING
    # ... at twice it would carry the base past the final pose: Stopping with the landing's K
    along(2.0 * tracker.ctl.k_stop * length + tracker.ctl.stop_speed)
    _, info = step(tracker, rest, move.beta)
    assert info.rules == ["final_approach_stop"] and info.state == State.STOPPING == tracker.state
    assert tracker.stop_gain > tracker.ctl.k_stop and tracker.moving_ended_by == ended_by  # Moving's rule kept
    np.testing.assert_allclose(tracker.stop_rest, final_pose(tracker), atol=1e-6)  # the stop's plan: on it


def test_a_final_approach_that_makes_no_progress_is_not_sped_up_without_bound(tracker):
    rest, move = approach_configured(tracker, -0.006, 0.002, 0.012)
    step(tracker, rest, move.beta)
    length = tracker.kinematics.fastest_joint_speed(move.twist)
    unit = move.twist / length
    needed = tracker.ctl.k_stop * length + tracker.ctl.stop_speed  # the fastest joint's speed the move needs
    behind = integrate_pose(rest, move.twist, -5.0)  # the base measured five moves back (its wheels do not follow)
    for speed, rules in ((1.9 * needed, []), (2.1 * needed, ["final_approach_stop"])):
        tracker.estimate.v = tracker.kinematics.v1s(speed * unit, move.beta[0])
        tracker.estimate.omega = speed * unit[2]
        _, info = step(tracker, behind, move.beta)
        assert info.rules == rules
    assert tracker.stop_gain == pytest.approx(tracker.ctl.k_stop)  # the longest stop: it lands short

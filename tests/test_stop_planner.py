"""The stop planner as a pure function: each rule fires, does not fire just outside its condition, and the
planner changes nothing it is given. Straight motion along the heading keeps the predicted rest pose exact:
a base `behind` the final pose moving at v comes to rest v/K further on."""

import copy
from dataclasses import replace

import numpy as np
import pytest

from swmrctl.config import load_robot
from swmrctl.kinematics import WheelKinematics
from swmrctl.tracker.stop_planner import (
    AT_REST_ON_GOAL, CLOSEST_AFTER_END, NEAREST_REST, OVERRUN, STOP_RULES, TURNS_BACK, StopPlanner, bounded_minimum,
    landing_gain,
)

ROBOT = load_robot("mpo700")
CTL = ROBOT.control  # k_stop 1/s, stop_distance 0.01 m, stop_angle 0.02 rad, stop_speed 0.003 m/s, ...
FINAL = np.array([2.0, 1.0, 0.5])
DURATION = 20.0
HEADING = np.array([np.cos(FINAL[2]), np.sin(FINAL[2])])
PLANNER = StopPlanner(WheelKinematics(ROBOT.positions, ROBOT.caster_offset), CTL, FINAL, DURATION, deceleration=0.49)
END = DURATION  # the reference's end
WINDOW = DURATION - CTL.stop_lead  # the first time the planner looks at the rest pose
OVERRUN_AT = DURATION + CTL.overrun


def behind(distance: float, heading_error: float = 0.0) -> np.ndarray:
    """A pose `distance` behind the final pose along its heading (ahead if negative)."""
    return np.array([*(FINAL[:2] - distance * HEADING), FINAL[2] + heading_error])


def forward(v: float) -> np.ndarray:
    """The body twist of a straight motion along the heading at v."""
    return np.array([v, 0.0, 0.0])


def decide(tau, pose, twist, turns_back=False, rest_error=None, planner=PLANNER):
    return planner.decide(tau, pose, twist, turns_back, rest_error)


def rule(*args, **kw):
    decision, _ = decide(*args, **kw)
    return None if decision is None else decision.rule


def test_overrun_fires_at_duration_plus_overrun_and_keeps_the_rest_error():
    decision, kept = decide(OVERRUN_AT, behind(1.0), forward(0.1), rest_error=0.3)
    assert (decision.rule, decision.gain, kept) == (OVERRUN, CTL.k_stop, 0.3)
    # just before: the base is far from the goal, nothing else fires
    assert rule(OVERRUN_AT - 1e-9, behind(1.0), forward(0.1)) is None


def test_nothing_is_asked_before_the_stop_lead_window():
    on_goal = (behind(0.05), forward(0.05))  # comes to rest exactly on the final pose
    assert decide(WINDOW - 1e-9, *on_goal, rest_error=0.0) == (None, 0.0)  # the rest error is not predicted
    assert decide(WINDOW - 1e-9, *on_goal, turns_back=True, rest_error=0.0) == (None, 0.0)
    assert rule(WINDOW, *on_goal, rest_error=0.0) == NEAREST_REST


def test_turns_back_lands_the_base_on_the_final_pose_with_a_raised_gain():
    pose, twist = behind(0.01), forward(0.05)  # with k_stop it would rest 4 cm beyond the final pose
    decision, kept = decide(END - 0.5, pose, twist, turns_back=True, rest_error=0.2)
    assert decision.rule == TURNS_BACK and kept == 0.2
    assert decision.gain == pytest.approx(0.05 / 0.01, rel=1e-6)  # rests 1 cm on: on the final pose
    # without the turn-back the rest pose is 4 cm off: no rule fires, the error is predicted
    decision, kept = decide(END - 0.5, pose, twist, turns_back=False)
    assert decision is None and kept == pytest.approx(0.04)


def test_turns_back_needs_a_gain_within_the_deceleration_limit():
    pose, twist = behind(0.01), forward(0.05)
    # K = 5 lands it; the joints' speed 0.05 m/s allows K <= deceleration / 0.05
    assert rule(END - 0.5, pose, twist, turns_back=True, planner=replace(PLANNER, deceleration=0.25)) == TURNS_BACK
    # K <= 2.5: the rest pose stays 1 cm + 1 mm beyond: just outside stop_distance
    limited = replace(PLANNER, deceleration=0.05 * 0.05 / (0.01 + CTL.stop_distance + 0.001))
    assert rule(END - 0.5, pose, twist, turns_back=True, planner=limited) is None
    assert limited.turn_back_gain(pose, twist) is None


def test_turns_back_is_not_searched_far_from_the_final_pose():
    # the longest stop (k_stop) carries the base 0.05 m: from 0.05 + stop_distance + 1 mm it cannot arrive
    far = behind(0.05 + CTL.stop_distance + 0.001)
    assert PLANNER.turn_back_gain(far, forward(0.05)) is None
    assert PLANNER.turn_back_gain(behind(0.05), forward(0.05)) == pytest.approx(CTL.k_stop)


def test_at_rest_on_goal_fires_once_the_reference_has_ended():
    slow = forward(0.9 * CTL.stop_speed)
    decision, kept = decide(END, FINAL.copy(), slow)
    assert decision.rule == AT_REST_ON_GOAL and decision.gain == CTL.k_stop
    assert kept == pytest.approx(0.9 * CTL.stop_speed / CTL.k_stop)
    assert rule(END - 1e-9, FINAL.copy(), slow) is None  # the reference has not ended
    assert rule(END, FINAL.copy(), forward(1.01 * CTL.stop_speed)) is None  # a joint is not slow enough


def test_nearest_rest_fires_when_the_rest_pose_stops_getting_closer():
    pose, twist = behind(0.055), forward(0.05)  # rests 5 mm short of the final pose
    decision, error = decide(END - 1.0, pose, twist, rest_error=None)  # the first prediction
    assert decision is None and error == pytest.approx(0.005)
    decision, kept = decide(END - 1.0, pose, twist, rest_error=error)  # no closer than before
    assert decision.rule == NEAREST_REST and kept == error
    assert rule(END - 1.0, pose, twist, rest_error=error + 1e-9) is None  # still getting closer


def test_nearest_rest_needs_the_rest_pose_on_the_goal():
    twist = forward(0.05)
    outside = behind(0.05 + CTL.stop_distance + 1e-6)
    assert rule(END - 1.0, outside, twist, rest_error=0.0) is None
    turned = behind(0.05, heading_error=CTL.stop_angle + 1e-6)
    assert rule(END - 1.0, turned, twist, rest_error=0.0) is None
    assert rule(END - 1.0, behind(0.05, heading_error=CTL.stop_angle - 1e-6), twist, rest_error=0.0) == NEAREST_REST


def test_closest_after_end_fires_when_the_rest_error_grows_after_the_end():
    pose, twist = behind(0.1), forward(0.05)  # rests 5 cm short: never on the goal
    decision, kept = decide(END + 0.5, pose, twist, rest_error=0.05 - 1e-6)
    assert decision.rule == CLOSEST_AFTER_END and decision.gain == CTL.k_stop and kept == pytest.approx(0.05)
    assert rule(END + 0.5, pose, twist, rest_error=kept) is None  # not growing
    assert rule(END + 0.5, pose, twist, rest_error=0.05 + 1e-6) is None  # still getting closer
    assert rule(END - 1e-6, pose, twist, rest_error=0.05 - 1e-6) is None  # the reference has not ended
    assert rule(END + 0.5, pose, twist, rest_error=None) is None


def test_a_stop_at_speed_decelerates_no_faster_than_the_bound():
    """Issue 16: the MPO-700 on a quarter turn stopped by nearest_rest at 0.53 m/s with k_stop = 1/s, asking
    a = -0.53 m/s² of its 0.5 m/s² bound for 5 steps (clamped). Every rule's K is bounded by the deceleration."""
    fast = forward(0.6)  # straight on: every joint (and wheel 1, v_1S) at 0.6 m/s
    bound = PLANNER.deceleration / 0.6
    assert bound < CTL.k_stop
    decision, _ = decide(OVERRUN_AT, behind(1.0), fast)
    assert decision.rule == OVERRUN and decision.gain == pytest.approx(bound)
    # the rest pose is predicted with that K: 0.6 / K ahead, on the final pose here
    pose = behind(0.6 / bound)
    decision, error = decide(END - 1.0, pose, fast, rest_error=0.0)
    assert decision.rule == NEAREST_REST and decision.gain == pytest.approx(bound) and error < 1e-9
    assert rule(END - 1.0, behind(0.6 / CTL.k_stop), fast, rest_error=0.0) is None  # K's rest from k_stop's: 0.13 m beyond
    assert decision.gain * 0.6 <= PLANNER.deceleration + 1e-12
    assert PLANNER.turn_back_gain(pose, fast) == pytest.approx(bound)


def test_every_rule_has_a_name_of_its_own():
    assert len(set(STOP_RULES)) == len(STOP_RULES) == 5


def test_the_planner_changes_nothing_it_is_given():
    before = copy.deepcopy(PLANNER)
    for args in [(OVERRUN_AT, behind(1.0), forward(0.1), False, 0.3),
                 (END - 0.5, behind(0.01), forward(0.05), True, 0.2),
                 (END, FINAL.copy(), forward(0.001), False, None),
                 (END + 0.5, behind(0.1), forward(0.05), False, 0.04)]:
        given = copy.deepcopy(args)
        first = PLANNER.decide(*args)
        for a, b in zip(args, given):
            np.testing.assert_array_equal(a, b)
        assert PLANNER.decide(*args) == first  # nothing kept between calls
    np.testing.assert_array_equal(PLANNER.final_pose, before.final_pose)
    assert (PLANNER.duration, PLANNER.deceleration, PLANNER.control) == (before.duration, before.deceleration,
                                                                         before.control)


def test_landing_gain_puts_the_open_loop_stop_on_the_target():
    pose = np.array([1.0, 2.0, 0.5])
    c, s = np.cos(0.5), np.sin(0.5)
    ahead = lambda d: pose[:2] + d * np.array([c, s])  # noqa: E731  on the base's straight path
    # Straight motion at 0.1 m/s: the base rests 0.1/K ahead.
    gain, rest = landing_gain(pose, np.array([0.1, 0.0, 0.0]), ahead(0.04), 1.0, 10.0)
    assert gain == pytest.approx(2.5, rel=1e-6)
    np.testing.assert_allclose(rest[:2], ahead(0.04), atol=1e-8)
    # Targets out of reach take the nearest end of the range.
    assert landing_gain(pose, np.array([0.1, 0.0, 0.0]), ahead(0.5), 1.0, 10.0)[0] == pytest.approx(1.0)
    assert landing_gain(pose, np.array([0.1, 0.0, 0.0]), ahead(-0.05), 1.0, 10.0)[0] == pytest.approx(10.0)
    # On an arc (radius 0.2 m): a point 0.3 rad along it is reached after 0.06 m, K = 0.1 / 0.06.
    twist = np.array([0.1, 0.0, 0.5])
    target = pose[:2] + 0.2 * np.array([np.sin(0.5 + 0.3) - s, c - np.cos(0.5 + 0.3)])
    gain, rest = landing_gain(pose, twist, target, 1.0, 10.0)
    assert gain == pytest.approx(0.1 / 0.06, rel=1e-5)
    np.testing.assert_allclose(rest, [*target, 0.5 + 0.3], atol=1e-7)


def test_stopping_keeps_its_gain_while_the_stop_rests_where_planned():
    pose, twist = behind(0.3), forward(0.3)
    planned = PLANNER.stopping_gain(pose, twist, 1.0, FINAL)
    assert planned[0] == 1.0 and planned[1] is FINAL  # rests on FINAL as planned: nothing changes
    drift = CTL.stop_replan * 0.9  # just inside: the rest pose 0.9 * stop_replan beyond the plan
    assert PLANNER.stopping_gain(behind(0.3 - drift), twist, 1.0, FINAL)[0] == 1.0


def test_stopping_plans_its_gain_again_once_the_rest_drifts_from_the_plan():
    # The base is further on than the plan said (its wheels lag their commands): stop harder, on the goal.
    drift = CTL.stop_replan * 1.1  # just outside
    gain, rest = PLANNER.stopping_gain(behind(0.3 - drift), forward(0.3), 1.0, FINAL)
    assert gain == pytest.approx(0.3 / (0.3 - drift), rel=1e-6)
    np.testing.assert_allclose(rest[:2], FINAL[:2], atol=1e-9)
    # Short of the plan: a gain as low as k_stop / 2 lets the base roll on to the goal, no lower.
    gain, _ = PLANNER.stopping_gain(behind(0.5), forward(0.3), 1.0, FINAL)
    assert gain == pytest.approx(0.6, rel=1e-6)
    gain, rest = PLANNER.stopping_gain(behind(1.0), forward(0.3), 1.0, FINAL)
    assert gain == pytest.approx(0.5 * CTL.k_stop) and np.hypot(*(rest[:2] - FINAL[:2])) == pytest.approx(0.4)


def test_a_replanned_stop_keeps_within_the_deceleration_bound():
    gain, _ = PLANNER.stopping_gain(behind(0.02), forward(0.3), 1.0, FINAL)  # 2 cm to go at 0.3 m/s
    fastest = np.max(PLANNER.kinematics.joint_speeds(forward(0.3)))
    assert gain == pytest.approx(0.49 / fastest)  # as hard as the bound allows, not 15 1/s


def test_bounded_minimum_is_scipys_bounded_method_to_the_bit():
    """landing_gain's own Brent search (no scipy.optimize import during a run) gives scipy's very numbers."""
    import math

    from scipy.optimize import minimize_scalar

    rng = np.random.default_rng(5)
    for _ in range(300):
        c = rng.normal(size=4)
        lo, hi = sorted(rng.uniform(0.01, 3.0, 2))

        def f(h):
            return math.hypot(math.sin(c[0] * h) + c[1] * h - c[2], math.cos(c[3] * h) - 0.5)

        found = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
        assert bounded_minimum(f, float(lo), float(hi), xatol=1e-9) == (found.x, found.fun)

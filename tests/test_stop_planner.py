"""The stop planner as a pure function: each rule fires, does not fire just outside its condition, and the
planner changes nothing it is given. Straight motion along the heading keeps the predicted rest pose exact:
a base `behind` the final pose moving at v comes to rest (v - stop_speed)/K further on (`travel`): Stopping
ends once every joint is slower than stop_speed."""

import copy
from dataclasses import replace

import numpy as np
import pytest

from swmrctl.config import load_robot
from swmrctl.kinematics import WheelKinematics
from swmrctl.tracker.stop_planner import (
    AT_REST_ON_GOAL, CLOSEST_AFTER_END, CRAWLING, NEAREST_REST, OVERRUN, STOP_RULES, TURNS_BACK, Approach, StopPlanner,
    bounded_minimum, landing_gain,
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


def travel(v: float, gain: float = CTL.k_stop) -> float:
    """How far Stopping with gain K carries a base moving straight at v: to stop_speed, v/K less its tail."""
    return (v - CTL.stop_speed) / gain


def decide(tau, pose, twist, turns_back=False, rest_error=None, planner=PLANNER):
    return planner.decide(tau, pose, twist, turns_back, rest_error)


def on_goal_since(least: float) -> Approach:
    """The rest pose has been on the goal, before the reference's end, at best `least` from it."""
    return Approach(least, on_goal=True, ended=False)


def off_goal_after_end(least: float) -> Approach:
    """The reference has ended, the rest pose off the goal, at best `least` from it since."""
    return Approach(least, on_goal=False, ended=True)


def rule(*args, **kw):
    decision, _ = decide(*args, **kw)
    return None if decision is None else decision.rule


def test_overrun_fires_at_duration_plus_overrun_and_keeps_the_rest_error():
    decision, kept = decide(OVERRUN_AT, behind(1.0), forward(0.1), rest_error=off_goal_after_end(0.3))
    assert (decision.rule, decision.gain, kept) == (OVERRUN, CTL.k_stop, off_goal_after_end(0.3))
    # just before: the base is far from the goal, nothing else fires
    assert rule(OVERRUN_AT - 1e-9, behind(1.0), forward(0.1)) is None


def test_nothing_is_asked_before_the_stop_lead_window():
    on_goal = (behind(travel(0.05) + 0.001), forward(0.05))  # comes to rest 1 mm short of the final pose
    assert decide(WINDOW - 1e-9, *on_goal) == (None, None)  # the rest error is not predicted
    assert decide(WINDOW - 1e-9, *on_goal, turns_back=True) == (None, None)
    assert rule(WINDOW, *on_goal, rest_error=on_goal_since(0.0)) == NEAREST_REST


def test_turns_back_lands_the_base_on_the_final_pose_with_a_raised_gain():
    pose, twist = behind(0.01), forward(0.05)  # with k_stop it would rest 3.7 cm beyond the final pose
    decision, kept = decide(END - 0.5, pose, twist, turns_back=True, rest_error=on_goal_since(0.2))
    assert decision.rule == TURNS_BACK and kept == on_goal_since(0.2)
    assert decision.gain == pytest.approx(travel(0.05) / 0.01, rel=1e-6)  # rests 1 cm on: on the final pose
    # without the turn-back the same landing is predicted, exact: Moving goes on until it gets worse
    decision, kept = decide(END - 0.5, pose, twist, turns_back=False)
    assert decision is None and kept.on_goal and kept.least == pytest.approx(0.0, abs=1e-9)
    assert decide(END - 0.5, pose, twist, turns_back=False, rest_error=kept)[0] is None


def test_turns_back_needs_a_gain_within_the_deceleration_limit():
    pose, twist = behind(0.01), forward(0.05)
    # K = 4.7 lands it; the joints' speed 0.05 m/s allows K <= deceleration / 0.05
    assert rule(END - 0.5, pose, twist, turns_back=True, planner=replace(PLANNER, deceleration=0.25)) == TURNS_BACK
    # at most the K that leaves the rest pose 1 cm + 1 mm beyond: just outside stop_distance
    k_max = travel(0.05) / (0.01 + CTL.stop_distance + 0.001)
    limited = replace(PLANNER, deceleration=0.05 * k_max)
    assert rule(END - 0.5, pose, twist, turns_back=True, planner=limited) is None
    assert limited.turn_back_gain(pose, twist) is None


def test_turns_back_is_not_searched_far_from_the_final_pose():
    # the longest stop (k_stop) carries the base less than 0.05 m: from 0.05 + stop_distance + 1 mm it cannot arrive
    far = behind(0.05 + CTL.stop_distance + 0.001)
    assert PLANNER.turn_back_gain(far, forward(0.05)) is None
    assert PLANNER.turn_back_gain(behind(travel(0.05)), forward(0.05)) == pytest.approx(CTL.k_stop)


def test_at_rest_on_goal_fires_once_the_reference_has_ended():
    slow = forward(0.9 * CTL.stop_speed)
    decision, kept = decide(END, FINAL.copy(), slow)
    assert decision.rule == AT_REST_ON_GOAL and decision.gain == CTL.k_stop
    assert kept == Approach(0.0, on_goal=True, ended=True)  # slower than stop_speed: the base rests where it is
    assert rule(END - 1e-9, FINAL.copy(), slow) is None  # the reference has not ended
    assert rule(END, FINAL.copy(), forward(1.01 * CTL.stop_speed)) is None  # a joint is not slow enough


def test_nearest_rest_fires_when_the_landing_has_got_worse_by_the_margin():
    pose, twist = behind(travel(0.05) + 0.005), forward(0.05)  # rests 5 mm short of the final pose
    decision, first = decide(END - 1.0, pose, twist, rest_error=None)  # the first prediction
    assert decision is None and first.on_goal and not first.ended and first.least == pytest.approx(0.005)
    error = first.least
    least = on_goal_since(error - CTL.stop_margin - 1e-9)  # it has been this good: now stop_margin worse
    decision, kept = decide(END - 1.0, pose, twist, rest_error=least)
    assert decision.rule == NEAREST_REST and decision.gain == CTL.k_stop and kept == least
    not_yet = on_goal_since(error - CTL.stop_margin + 1e-9)
    assert decide(END - 1.0, pose, twist, rest_error=not_yet) == (None, not_yet)
    decision, kept = decide(END - 1.0, pose, twist, rest_error=on_goal_since(error + 1e-9))  # still getting closer
    assert decision is None and kept == on_goal_since(error)
    # the rest pose has just come on the goal: a new approach starts, whatever the landing was off it
    decision, kept = decide(END - 1.0, pose, twist, rest_error=Approach(0.0, on_goal=False, ended=False))
    assert decision is None and kept == on_goal_since(error)


def test_nearest_rest_needs_the_rest_pose_on_the_goal():
    twist = forward(0.05)
    outside = behind(travel(0.05) + CTL.stop_distance + 1e-6)
    assert rule(END - 1.0, outside, twist, rest_error=on_goal_since(0.0)) is None
    turned = behind(travel(0.05), heading_error=CTL.stop_angle + 1e-6)
    assert rule(END - 1.0, turned, twist, rest_error=on_goal_since(0.0)) is None
    turned = behind(travel(0.05), heading_error=CTL.stop_angle - 1e-6)
    assert rule(END - 1.0, turned, twist, rest_error=on_goal_since(0.0)) == NEAREST_REST


def test_crawling_fires_off_the_goal_once_a_joint_is_slower_than_crawl_speed():
    """Off the goal, a joint slower than crawl_speed ends Moving at once (the NMPC's model degenerates as the
    joints slow: a random six-wheeled base, 11 flips on the quick slalom); on the goal the landing rules decide."""
    crawler = replace(PLANNER, crawl_speed=0.005)
    pose, slow = behind(0.05), forward(0.004)  # rests 5 cm short, every joint at 4 mm/s
    decision, kept = decide(END - 1.0, pose, slow, planner=crawler)
    assert decision.rule == CRAWLING and kept == Approach(pytest.approx(0.05 - 0.001), False, False)
    assert decision.gain == pytest.approx(CTL.k_stop)  # the landing's K: the goal ahead, the longest stop is nearest
    assert rule(END - 1.0, pose, forward(0.006), planner=crawler) is None  # not yet that slow
    assert rule(END - 1.0, pose, slow) is None  # crawl_speed 0: never
    assert rule(WINDOW - 1e-6, pose, slow, planner=crawler) is None  # before the stop_lead window
    # about a point just beside wheel 1's joint: that joint crawls, the others do not
    px, py = ROBOT.positions[0]
    about_joint_1 = np.array([py + 0.001, -px, 1.0]) * 0.1
    assert rule(END - 1.0, pose, about_joint_1, planner=crawler) == CRAWLING
    on_goal = behind(travel(0.004))  # rests on the final pose: nearest_rest / at_rest_on_goal decide, not crawling
    assert rule(END - 1.0, on_goal, slow, planner=crawler) is None


def test_closest_after_end_fires_when_the_rest_error_grows_after_the_end():
    pose, twist = behind(travel(0.05) + 0.05), forward(0.05)  # rests 5 cm short: never on the goal
    least = off_goal_after_end(0.05 - CTL.stop_margin - 1e-6)
    decision, kept = decide(END + 0.5, pose, twist, rest_error=least)
    assert decision.rule == CLOSEST_AFTER_END and decision.gain == CTL.k_stop and kept == least
    assert rule(END + 0.5, pose, twist, rest_error=off_goal_after_end(least.least + 2e-6)) is None  # not grown enough
    assert rule(END + 0.5, pose, twist, rest_error=off_goal_after_end(0.05 + 1e-6)) is None  # still getting closer
    assert rule(END - 1e-6, pose, twist, rest_error=Approach(least.least, False, False)) is None  # not ended yet
    assert rule(END + 0.5, pose, twist, rest_error=None) is None
    # the least before the reference's end does not count: the approach after it starts at the end (circle-fast
    # ended 24 cm off when it did: its rest pose had been nearer the goal 4 s before the end, far behind it)
    decision, kept = decide(END + 0.5, pose, twist, rest_error=Approach(0.001, on_goal=False, ended=False))
    assert decision is None and kept == off_goal_after_end(pytest.approx(0.05))


def test_a_stop_at_speed_decelerates_no_faster_than_the_bound():
    """Issue 16: the MPO-700 on a quarter turn stopped by nearest_rest at 0.53 m/s with k_stop = 1/s, asking
    a = -0.53 m/s² of its 0.5 m/s² bound for 5 steps (clamped). Every rule's K is bounded by the deceleration."""
    fast = forward(0.6)  # straight on: every joint (and wheel 1, v_1S) at 0.6 m/s
    bound = PLANNER.deceleration / 0.6
    assert bound < CTL.k_stop
    decision, _ = decide(OVERRUN_AT, behind(1.0), fast)
    assert decision.rule == OVERRUN and decision.gain == pytest.approx(bound)
    # the rest pose is predicted with that K: travel(0.6, K) ahead, 1 mm short of the final pose here
    pose = behind(travel(0.6, bound) + 0.001)
    decision, kept = decide(END - 1.0, pose, fast, rest_error=on_goal_since(0.0))
    assert decision.rule == NEAREST_REST and decision.gain == pytest.approx(bound)
    assert kept == on_goal_since(0.0)
    # K's rest from where k_stop's would land: 0.13 m beyond
    assert rule(END - 1.0, behind(travel(0.6)), fast, rest_error=on_goal_since(0.0)) is None
    assert decision.gain * 0.6 <= PLANNER.deceleration + 1e-12
    assert PLANNER.turn_back_gain(pose, fast) == pytest.approx(bound)


def test_every_rule_has_a_name_of_its_own():
    assert len(set(STOP_RULES)) == len(STOP_RULES) == 6


def test_the_planner_changes_nothing_it_is_given():
    before = copy.deepcopy(PLANNER)
    for args in [(OVERRUN_AT, behind(1.0), forward(0.1), False, off_goal_after_end(0.3)),
                 (END - 0.5, behind(0.01), forward(0.05), True, on_goal_since(0.2)),
                 (END, FINAL.copy(), forward(0.001), False, None),
                 (END + 0.5, behind(0.1), forward(0.05), False, off_goal_after_end(0.04))]:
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
    pose, twist = behind(travel(0.3)), forward(0.3)
    planned = PLANNER.stopping_gain(pose, twist, 1.0, FINAL)
    assert planned[0] == 1.0 and planned[1] is FINAL  # rests on FINAL as planned: nothing changes
    drift = CTL.stop_replan * 0.9  # just inside: the rest pose 0.9 * stop_replan beyond the plan
    assert PLANNER.stopping_gain(behind(travel(0.3) - drift), twist, 1.0, FINAL)[0] == 1.0


def test_stopping_plans_its_gain_again_once_the_rest_drifts_from_the_plan():
    # The base is further on than the plan said (its wheels lag their commands): stop harder, on the goal.
    drift = CTL.stop_replan * 1.1  # just outside
    gain, rest = PLANNER.stopping_gain(behind(travel(0.3) - drift), forward(0.3), 1.0, FINAL)
    assert gain == pytest.approx(travel(0.3) / (travel(0.3) - drift), rel=1e-6)
    np.testing.assert_allclose(rest[:2], FINAL[:2], atol=1e-9)
    # Short of the plan: a gain as low as k_stop / 2 lets the base roll on to the goal, no lower.
    gain, _ = PLANNER.stopping_gain(behind(0.5), forward(0.3), 1.0, FINAL)
    assert gain == pytest.approx(travel(0.3) / 0.5, rel=1e-6)
    gain, rest = PLANNER.stopping_gain(behind(1.0), forward(0.3), 1.0, FINAL)
    assert gain == pytest.approx(0.5 * CTL.k_stop)
    assert np.hypot(*(rest[:2] - FINAL[:2])) == pytest.approx(1.0 - travel(0.3, 0.5 * CTL.k_stop))


def test_a_replanned_stop_keeps_within_the_deceleration_bound():
    gain, _ = PLANNER.stopping_gain(behind(0.02), forward(0.3), 1.0, FINAL)  # 2 cm to go at 0.3 m/s
    fastest = np.max(PLANNER.kinematics.joint_speeds(forward(0.3)))
    assert gain == pytest.approx(0.49 / fastest)  # as hard as the bound allows, not 15 1/s


def test_no_gain_beyond_the_control_rate():
    """Stopping's speed falls by (1 - K T) a period: beyond K = 1/T it turns round and grows. Near rest the
    deceleration bound allows any K (duo2's line replanned K = 157 1/s at 3.1 mm/s: 52 violations, 11 cm off)."""
    slow = forward(1.03 * CTL.stop_speed)
    gain, _ = PLANNER.stopping_gain(behind(0.01), slow, 1.0, FINAL)  # the rest pose 1 cm from the plan
    assert 0.5 * CTL.k_stop <= gain <= CTL.rate_hz
    assert PLANNER.landing(behind(-0.01), slow, CTL.k_stop)[0] <= CTL.rate_hz  # beyond the goal: stop at once
    assert PLANNER.landing(behind(-0.01), slow, CTL.k_stop)[0] == pytest.approx(CTL.rate_hz)


@pytest.mark.parametrize("v, gain", [(0.3, 1.0), (0.3, 3.0), (0.05, 1.0), (0.8, 0.6)])
def test_the_rest_pose_is_where_the_stopping_steps_end(v, gain):
    """Stopping's steps, as the tracker takes them: the speed decays by (1 - K T) a period, and Stopping ends at
    the first step after its first at which every joint is slower than stop_speed. The base has then travelled
    what rest_pose predicts, to within a step of the tail (it used to be predicted v/K: 2-3 mm too far)."""
    period = 1.0 / ROBOT.control.rate_hz
    pose, twist = behind(1.0), np.array([v, 0.0, 0.0])
    travelled, speed, steps = 0.0, v, 0
    while steps == 0 or speed >= CTL.stop_speed:
        travelled += speed * period
        speed *= 1.0 - gain * period
        steps += 1
    rest = PLANNER.rest_pose(pose, twist, gain)
    assert np.hypot(*(rest[:2] - pose[:2])) == pytest.approx(travelled, abs=CTL.stop_speed * period)
    assert abs(np.hypot(*(rest[:2] - pose[:2])) - v / gain) > 0.5 * CTL.stop_speed / gain  # not v/K


def test_the_landing_weighs_the_heading_with_the_position():
    """On an arc whose heading reaches the final heading later than its track passes the final position, the
    landing is the gain with the least distance in (x, y, l theta), l = stop_distance / stop_angle (brute force
    over a fine grid): neither the nearest position (the old choice) nor the exact heading."""
    pose, twist = np.array([0.0, 0.0, 0.0]), np.array([0.1, 0.0, 0.2])  # radius 0.5 m
    on_arc = PLANNER.rest_pose(pose, twist, 1.5)
    assert PLANNER._k_max(twist) > 2.0
    final = on_arc + np.array([0.0, 0.0, 0.015])  # its heading 15 mrad further on
    planner = replace(PLANNER, final_pose=final)
    gain, rest = planner.landing(pose, twist, 0.5)
    grid = np.geomspace(0.5, planner.deceleration / planner.fastest_drive(twist), 20001)
    errors = [planner.landing_error(planner.rest_pose(pose, twist, k)) for k in grid]
    assert min(errors) - 1e-8 <= planner.landing_error(rest) <= min(errors)
    assert planner.landing_error(rest) < planner.landing_error(on_arc) - 1e-4
    assert 0 < np.hypot(*(rest[:2] - final[:2])) < CTL.stop_distance
    assert 0 < rest[2] - on_arc[2] < 0.015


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

"""A reference faster than the wheels ends on its goal (stop_planner.CatchUp; docs/method.md, section 3.2): a base
behind its reference near the end follows it from the reference time nearest it, never going back, at a rate at
which the rest of the reference stops within the braking bound; the stop rules then land it on the final pose."""

import math

import numpy as np
import pytest

from swmrctl.tracker.stop_planner import CatchUp

from conftest import run_in_sim, shipped_data, write_yaml

V, DURATION, LEAD, BEHIND, BRAKING = 0.5, 10.0, 4.0, 0.1, 0.25


def straight(times):
    """A straight line along x at V for DURATION s, then at rest at its end (as TabulatedReference.sample)."""
    t = np.clip(np.asarray(times, dtype=float), 0.0, DURATION)
    moving = (np.asarray(times) < DURATION).astype(float)
    poses = np.stack([V * t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    rates = np.stack([V * moving, np.zeros_like(t), np.zeros_like(t)], axis=1)
    return poses, rates, np.zeros_like(poses)


CLOCK = CatchUp(straight, DURATION, LEAD, BEHIND, heading_weight=1.0, braking=BRAKING)


def rate_at(t: float) -> float:
    """The rate at which the rest of the line, V (DURATION - t) long, stops at BRAKING from V."""
    return min(1.0, math.sqrt(2.0 * BRAKING * V * (DURATION - t)) / V)


def test_the_clock_is_kept_before_the_lead_and_while_the_base_follows():
    far_behind = np.array([0.0, 0.0, 0.0])
    assert CLOCK.clock(DURATION - LEAD - 0.01, far_behind, None) == (DURATION - LEAD - 0.01, 1.0, None)
    tau = DURATION - 1.0
    on_it = np.array([V * (tau - 0.5 * BEHIND), 0.0, 0.0])  # half a node behind: following
    assert CLOCK.clock(tau, on_it, None) == (tau, 1.0, None)


def test_a_base_behind_follows_the_nearest_reference_time_at_a_braking_rate():
    tau = DURATION - 0.2
    pose = np.array([V * (tau - 0.5), 0.003, 0.0])  # half a second of the reference behind, 3 mm aside
    followed, rate, kept = CLOCK.clock(tau, pose, None)
    assert followed == pytest.approx(tau - 0.5, abs=1e-4) and kept.time == followed and not kept.given_up
    assert rate == pytest.approx(rate_at(followed), rel=1e-3) and rate < 1.0
    # never back: a base that fell further behind keeps the time it had, and the reference's end is the end
    assert CLOCK.clock(tau + 0.1, pose - [0.2, 0.0, 0.0], kept)[0] == pytest.approx(kept.time)
    end = CLOCK.clock(DURATION + 0.5, np.array([V * DURATION, 0.0, 0.0]), kept)
    assert end[:2] == (DURATION, 1.0) and end[2].time == DURATION


def test_a_followed_time_that_stalls_gives_the_catch_up_up():
    """A base that does not move on along the reference it follows: after STALL_WINDOW s of the clock with the
    followed time moved on by less than STALL_RATE of it, the clock's time, to the end of Moving."""
    from swmrctl.tracker.stop_planner import STALL_RATE, STALL_WINDOW

    tau = DURATION - 2.0
    pose = np.array([V * (tau - 1.0), 0.02, 0.0])  # a second of the reference behind, 2 cm aside
    followed, _, kept = CLOCK.clock(tau, pose, None)
    for k in range(1, round(STALL_WINDOW / 0.05)):  # the base stays where it is: the followed time stalls
        followed, _, kept = CLOCK.clock(tau + 0.05 * k, pose, kept)
        assert followed == pytest.approx(tau - 1.0, abs=1e-3) and not kept.given_up
    later = tau + STALL_WINDOW
    assert CLOCK.clock(later, pose, kept)[:2] == (later, 1.0)
    given_up = CLOCK.clock(later, pose, kept)[2]
    assert given_up.given_up and CLOCK.clock(later + 0.5, pose, given_up) == (later + 0.5, 1.0, given_up)
    # a base that moves on along it at more than STALL_RATE of the clock keeps it
    followed, _, kept = CLOCK.clock(tau, pose, None)
    for k in range(1, round(3 * STALL_WINDOW / 0.05)):
        t = tau + 0.05 * k
        followed, _, kept = CLOCK.clock(t, pose + [V * 2 * STALL_RATE * 0.05 * k, 0.0, 0.0], kept)
        assert not kept.given_up and followed < t


def test_no_catch_up_before_where_moving_began():
    """A base beside the reference's stretch before the time at which the NMPC began to follow it (a start off the
    reference's start) has not fallen behind: the clock's time."""
    tau, floor = DURATION - 3.0, DURATION - 3.5
    beside_the_start = np.array([V * (DURATION - 4.0), 0.1, 0.0])  # nearest a time before the floor
    assert CLOCK.clock(tau, beside_the_start, None, floor) == (tau, 1.0, None)
    assert CLOCK.clock(tau, beside_the_start, None)[0] == pytest.approx(DURATION - 4.0, abs=1e-3)  # no floor: it does
    behind_after_it = np.array([V * (floor + 0.2), 0.0, 0.0])
    assert CLOCK.clock(tau, behind_after_it, None, floor)[0] == pytest.approx(floor + 0.2, abs=1e-3)


def test_the_rate_is_one_where_the_rest_of_the_reference_can_stop():
    tau = DURATION - LEAD + 0.5
    pose = np.array([V * (tau - 1.0), 0.0, 0.0])  # 4.5 s of the line left: it stops from V within BRAKING
    followed, rate, _ = CLOCK.clock(tau, pose, None)
    assert followed == pytest.approx(tau - 1.0, abs=1e-4) and rate == 1.0 == rate_at(followed)


def assert_on_its_goal(summary, robot: str):
    assert summary["result"]["ok"], summary["result"]["reasons"]
    assert summary["final"]["e_p"] <= 0.01 and summary["final"]["e_theta"] <= 0.01, (robot, summary["final"])
    assert summary["singularity"]["steering_flips"] == 0 and summary["bounds"]["violations"] == 0
    assert summary["moving_ended_by"] not in ("closest_after_end", "crawling", "overrun")


def behind_at_the_end(scenario, log) -> float:
    """How far the base was from the final pose when the reference's clock reached its end [m]."""
    final, duration = scenario.tracker.ref.final_pose(), scenario.tracker.ref.duration
    t_start = scenario.tracker.t_start
    row = next(r for r in log.rows if r.t - t_start >= duration)
    return math.hypot(row.info.chi[0] - final[0], row.info.chi[1] - final[1])


@pytest.mark.parametrize("robot", ["mpo700", "tri3", "duo2", "swerve3"])
def test_circle_fast_ends_on_its_goal_on_every_shipped_robot(robot):
    """circle-fast asks more than every shipped robot's drives: its base is 8-40 cm behind when the reference ends.
    It rested 74-86 mm / 42-120 mrad off on tri3, duo2 and swerve3 (Moving ended by crawling)."""
    scenario, log, summary = run_in_sim(robot, "circle-fast")
    assert not summary["reference"]["feasible"]
    assert behind_at_the_end(scenario, log) > 0.05
    assert_on_its_goal(summary, robot)


def test_a_figure_eight_too_fast_for_the_mpo700_ends_on_its_goal(tmp_path):
    """The shipped figure eight in 10 s (its fastest feasible timing is about 16 s): it rested 74 mm / 0.17 rad off,
    Moving ended by closest_after_end 0.37 s after the reference's end."""
    data = shipped_data("trajectory", "lemniscate")
    data["name"], data["timing"] = "eight-10s", {**data["timing"], "duration": 10.0, "ramp": 1.0}
    scenario, log, summary = run_in_sim("mpo700", str(write_yaml(tmp_path, "eight.yaml", data)))
    assert not summary["reference"]["feasible"]
    assert behind_at_the_end(scenario, log) > 0.05
    assert_on_its_goal(summary, "mpo700")

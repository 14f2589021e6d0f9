"""Issue 25, point 3: no terminal decision on one sample, and a late step is not a slow joint. On a busy machine the
ros2_control quarter turn ended 0.172 m / 0.348 rad off its goal: the crawling rule fired before the move had
reached it (step p99 22.5 ms against a 13.3 ms period). Here the late steps are injected in the simulator
(deterministic: a command held 10 ms longer every other step)."""

from __future__ import annotations

import numpy as np
import pytest

from hw.sim import SimOptions
from swmrctl.scenario import build_scenario, execute, make_target
from swmrctl.tracker.reduced_state import ReducedState

QUARTER_TURN = """\
name: quarter-turn
path: {type: circle, center: [0.0, 0.8], radius: 0.8, start_angle_deg: -90, turns: 0.25}
orientation: {mode: tangent}
timing: {duration: 5.0, profile: smooth, ramp: 2.0}
"""


def quarter_turn(tmp_path, **sim):
    path = tmp_path / "quarter-turn.yaml"
    path.write_text(QUARTER_TURN)
    scenario = build_scenario("swerve3", str(path), "clarabel-rti")
    target = make_target("sim", scenario, sim=SimOptions(**sim))
    return scenario, *execute(scenario, target, "clarabel-rti", "sim")


@pytest.mark.parametrize("lag, latency", [(0.0, 0), (0.02, 1)], ids=["ideal", "lag-and-latency"])
def test_late_steps_do_not_end_the_quarter_turn_before_its_goal(tmp_path, lag, latency):
    """Before: crawling at t = 4.8 s, 36-49 mm and 0.12-0.16 rad off (the estimate integrated every step's input
    over one period while the wheels held it 1.375 periods on average, so the base overran the reference)."""
    scenario, log, summary = quarter_turn(tmp_path, late_every=2, late_by=0.01, steer_lag=lag, drive_lag=lag,
                                          latency_steps=latency)
    assert summary["result"]["ok"] is True, summary["result"]
    assert summary["moving_ended_by"] != "crawling"
    assert summary["final"]["e_p"] < 0.002 and summary["final"]["e_theta"] < 0.005
    late = summary["late_steps"]
    assert late["count"] == pytest.approx(summary["steps"] / 2, abs=1) and late["persistent"] is True


def test_a_run_on_time_counts_no_late_step(tmp_path):
    _, _, summary = quarter_turn(tmp_path)
    assert summary["late_steps"] == {"count": 0, "fraction": 0.0, "after_periods": 1.5, "persistent": False}


def test_the_estimate_integrates_the_input_over_the_time_that_passed():
    from swmrctl.kinematics import WheelKinematics

    est = ReducedState(WheelKinematics([[0.3, 0.2], [-0.3, 0.2], [0.0, -0.3]], 0.05), 0.01)
    est.integrate(np.array([1.0, 2.0, 0.0]))
    est.catch_up(0.015)  # the next step came half a period late: the input was applied 15 ms
    assert (est.v, est.omega) == pytest.approx((0.015, 0.030))
    est.integrate(np.array([1.0, 0.0, 0.0]))
    est.catch_up(5.0)  # a stall: its command was held, at most one period more is integrated
    assert est.v == pytest.approx(0.015 + 0.02)
    est.catch_up(0.02)  # nothing integrated since: nothing to catch up
    assert est.v == pytest.approx(0.035)


def test_crawling_fires_only_once_it_has_held_for_crawl_time(tmp_path):
    """A joint slower than crawl_speed at one step (a transient) does not end Moving; held crawl_time, it does."""
    from swmrctl.tracker.stop_planner import CRAWLING, StopDecision

    path = tmp_path / "quarter-turn.yaml"
    path.write_text(QUARTER_TURN)
    tr = build_scenario("swerve3", str(path), "clarabel-rti").tracker
    crawl = StopDecision(CRAWLING, 1.0)
    period = tr.period
    assert tr.ctl.crawl_time == 0.03 and tr.ctl.rule_hold == 2
    held = tr.hold.held
    assert held(crawl, 1.0, tr.ctl) is None and held(None, 1.0 + period, tr.ctl) is None  # one sample, then not
    times = 2.0 + period * np.arange(20)
    fired = [held(crawl, t, tr.ctl) is not None for t in times]
    assert fired.index(True) == np.ceil(0.03 / period - 1e-9)  # the first step at least crawl_time after the first
    from swmrctl.tracker.stop_planner import NEAREST_REST

    near = StopDecision(NEAREST_REST, 1.0)
    assert held(near, 3.0, tr.ctl) is None and held(near, 3.0 + period, tr.ctl) is near  # two consecutive steps

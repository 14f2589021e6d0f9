"""Solver failures: the tracker falls back to the shifted previous plan, then to Stopping, and counts it."""

import numpy as np

from solvers.base import Solution
from swmrctl.app import TrackOptions, build_scenario, execute, make_target


class FailingBackend:
    """Wraps a backend and fails the calls whose index is in `fail` (or every call from `fail_from`)."""

    def __init__(self, backend, fail=(), fail_from=None):
        self.backend, self.fail, self.fail_from, self.calls = backend, set(fail), fail_from, 0

    def solve(self, w_guess, p):
        k = self.calls
        self.calls += 1
        if k in self.fail or (self.fail_from is not None and k >= self.fail_from):
            return Solution(w_guess, np.zeros(self.backend.ocp.ng), False, "injected failure", 0.0, 0.0)
        return self.backend.solve(w_guess, p)


def run_with(backend_wrapper, trajectory="circle-tangent"):
    scenario = build_scenario("mpo700", trajectory, "clarabel-rti")
    nmpc = scenario.controller.nmpc
    nmpc.backend = backend_wrapper(nmpc.backend)
    target = make_target("sim", scenario, TrackOptions("mpo700", trajectory, "clarabel-rti", "sim", None, False))
    return execute(scenario, target, "clarabel-rti", "sim")


def test_isolated_failures_use_the_previous_plan():
    log, summary = run_with(lambda b: FailingBackend(b, fail={200, 201, 202, 500}))
    assert summary["solver_failures"] == 4
    assert summary["fallback_steps"] == 4
    assert summary["fsm_states"] == ["Ready", "Starting", "Moving", "Stopping", "Ready"]
    assert summary["bounds"]["violations"] == 0
    assert summary["tracking"]["e_p_max"] < 0.02
    assert sum(1 for r in log.rows if r.info.fallback) == 4


def test_lasting_failure_stops_the_robot_when_the_plan_runs_out():
    log, summary = run_with(lambda b: FailingBackend(b, fail_from=300))
    assert summary["fsm_states"] == ["Ready", "Starting", "Moving", "Stopping", "Ready"]
    events = [e["event"] for e in summary["events"]]
    assert "no plan left" in events
    # the plan covers N * dt = 0.5 s, i.e. 37 control periods at 75 Hz
    assert 30 <= summary["fallback_steps"] <= 38
    assert summary["bounds"]["violations"] == 0
    last = log.rows[-1]
    assert np.all(last.cmd.drive_velocity == 0.0)

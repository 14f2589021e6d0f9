"""A run on a controller that earlier runs used is the run on a fresh one (a sweep's worker and serve reuse one
controller per robot and backend): the backend forgets its solver object and warm start at each Moving phase
(Backend.reset, called by Nmpc.activate).

Found by the campaign: random11-7 on random7-4 faulted at 28 rad/s of steering from `swmrctl track`, at 2.36 m/s
of drive on the sweep's worker, after other runs of that robot: Clarabel's solver object, built for the first
problem it solved, carried its equilibration into every later run's QPs.
"""

import pytest

from hw.sim import SimOptions
from swmrctl.config import load_robot
from swmrctl.controller import Controller
from swmrctl.scenario import build_scenario, execute, make_target


def run(robot: str, trajectory: str, solver: str, parts=None) -> dict:
    scenario = build_scenario(robot, trajectory, solver, parts=parts)
    return execute(scenario, make_target("sim", scenario, sim=SimOptions(seed=1)), solver, "sim")[1]


def figures(summary: dict) -> tuple:
    return (summary["tracking"], summary["final"], summary["bounds"], summary["fsm_states"], summary["steps"])


@pytest.mark.parametrize("solver", ["clarabel-rti", "daqp-rti"])
def test_a_run_after_other_runs_on_the_same_controller_is_the_fresh_run(solver):
    fresh = run("tri3", "slalom", solver)
    parts = Controller(load_robot("tri3"), solver)
    run("tri3", "circle-inward", solver, parts)
    run("tri3", "lemniscate", solver, parts)
    assert figures(run("tri3", "slalom", solver, parts)) == figures(fresh)  # to the last digit

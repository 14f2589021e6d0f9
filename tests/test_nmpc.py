"""Solver failures: the tracker falls back to the shifted previous plan, then to Stopping, and counts it."""

import numpy as np

from solvers.base import Solution
from swmrctl.scenario import build_scenario

from conftest import FULL_RUN, run_in_sim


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
    _, log, summary = run_in_sim("mpo700", trajectory, wrap_backend=backend_wrapper)
    return log, summary


def test_isolated_failures_use_the_previous_plan():
    log, summary = run_with(lambda b: FailingBackend(b, fail={200, 201, 202, 500}))
    assert summary["solver_failures"] == 4
    assert summary["fallback_steps"] == 4
    assert summary["fsm_states"] == FULL_RUN
    assert summary["bounds"]["violations"] == 0
    assert summary["tracking"]["e_p_max"] < 0.02
    assert sum(1 for r in log.rows if r.info.fallback) == 4


def test_lasting_failure_stops_the_robot_when_the_plan_runs_out():
    log, summary = run_with(lambda b: FailingBackend(b, fail_from=300))
    assert summary["fsm_states"] == FULL_RUN
    events = [e["event"] for e in summary["events"]]
    assert "no plan left" in events
    assert summary["moving_ended_by"] == "no_plan"
    # the plan covers N * dt = 0.5 s, i.e. 37 control periods at 75 Hz
    assert 30 <= summary["fallback_steps"] <= 38
    assert summary["bounds"]["violations"] == 0
    last = log.rows[-1]
    assert np.all(last.cmd.drive_velocity == 0.0)


def test_step_preparation_is_algorithm_1_on_the_sampled_reference_and_the_shifted_plan():
    """The one compiled call per step: reference at the nodes, Algorithm 1, packing, shifted warm start."""
    from swmrctl.reference_table import TabulatedReference

    scenario = build_scenario("mpo700", "slalom", "clarabel-rti")
    controller = scenario.controller
    ocp, nmpc = controller.ocp, controller.nmpc
    N, dt = ocp.N, ocp.settings.dt
    table = TabulatedReference(scenario.reference)
    t = 2.0 + dt * np.arange(N + 1)
    rng = np.random.default_rng(3)
    chi = np.concatenate([table.sample(2.0)[0] + rng.normal(scale=0.01, size=3), [0.2, 0.4, 0.05]])
    signs = np.array([1.0, -1.0, 1.0, -1.0])
    plan = rng.normal(size=ocp.nw)
    fraction = 0.3
    speeds = rng.uniform(0.0, 0.1, size=(N + 1, ocp.n))
    p, w_ref, w_shift, z0 = (a.copy() for a in nmpc.preparation(chi, *table.node_data(t), signs, speeds.ravel(), plan,
                                                                 fraction))

    z, z_dot, z_ddot = table.sample(t)
    X, U, Y = (np.asarray(a).ravel("F") for a in controller.state_trajectory(chi, z.T, z_dot.T, z_ddot.T, signs))
    np.testing.assert_allclose(p, np.concatenate([chi, Y, U, signs, speeds.ravel()]), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(p[ocp.ref_speed_index], speeds)  # the sign margins' speeds, node by node
    # the tracker reads every node's reference v_1S from p (does the state trajectory turn back?)
    np.testing.assert_array_equal(p[ocp.v1_ref_index], Y.reshape(N + 1, ocp.ny)[:, ocp.n + 3])
    np.testing.assert_allclose(w_ref, np.concatenate([X, U]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(z0, z[0], rtol=0, atol=1e-12)

    states, inputs = ocp.unpack(plan)
    x, u = states.copy(), inputs.copy()
    x[:-1] += fraction * (states[1:] - states[:-1])
    x[-1] += fraction * (states[-1] - states[-2])
    x[0] = chi
    u[:-1] += fraction * (inputs[1:] - inputs[:-1])
    np.testing.assert_allclose(w_shift, ocp.pack(x, u), rtol=0, atol=1e-12)


def test_reference_joint_speeds_and_where_moving_joins_a_slowly_starting_reference():
    """ReferenceJointSpeeds: each wheel's joint speed in the reference (the sign margins'), 0 once it has ended;
    time_reaching: the first time the fastest joint reaches a speed or every joint epsilon."""
    from swmrctl.kinematics import WheelKinematics
    from swmrctl.nmpc import ReferenceJointSpeeds
    from swmrctl.reference_table import TabulatedReference
    from swmrctl.scenario import build_scenario

    scenario = build_scenario("mpo700", "slalom", "clarabel-rti")
    table = TabulatedReference(scenario.reference)
    kinematics = WheelKinematics(scenario.robot.positions, scenario.robot.caster_offset)
    table_speeds = ReferenceJointSpeeds(table, kinematics)
    t = np.linspace(0.0, table.duration, 2001)
    z, z_dot, _ = table.sample(t)
    speeds = np.array([kinematics.joint_speeds(np.array([np.cos(th) * zd[0] + np.sin(th) * zd[1],
                                                         -np.sin(th) * zd[0] + np.cos(th) * zd[1], zd[2]]))
                       for th, zd in zip(z[:, 2], z_dot)])
    np.testing.assert_allclose(table_speeds.at(t)[:-1], speeds[:-1], atol=1e-4)  # linear between 10 ms grid points
    assert np.all(table_speeds.at(np.array([table.duration + 1.0])) == 0.0)
    eps = scenario.robot.nmpc.sign_epsilon
    since = 0.1
    reached = table_speeds.time_reaching(1.0, eps, since)  # the fastest joint never reaches 1 m/s: every joint eps
    grid = t[t >= since]
    first = grid[np.argmax(np.all(speeds[t >= since] >= eps, axis=1))]
    assert abs(reached - first) <= 0.02 and reached > since
    assert table_speeds.time_reaching(0.0, eps, since) == since  # already as fast as the base: no jump

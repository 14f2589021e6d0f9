"""The condensed backend solves the very QP of the sparse one, also where the slacks are active."""

import numpy as np
import pytest

from solvers.clarabel_rti import ClarabelRti
from solvers.daqp_rti import DaqpRti
from swmrctl.config import load_robot
from swmrctl.controller import Controller


@pytest.fixture(scope="module")
def controller():
    return Controller(load_robot("mpo700"))


def problem(controller, speed):
    """Moving straight on at `speed` with a slow turn; references from Algorithm 1."""
    ocp = controller.ocp
    chi = np.array([0.0, 0.0, 0.0, 0.1, speed, 0.3])
    t = np.arange(ocp.N + 1) * ocp.settings.dt
    z = np.stack([speed * t, 0.02 * t, 0.3 * t])
    z_dot = np.stack([np.full_like(t, speed), np.full_like(t, 0.03), np.full_like(t, 0.3)])
    signs = np.ones(4)
    X, U, Y = (np.asarray(a).ravel("F") for a in controller.state_trajectory(chi, z, z_dot, np.zeros(z.shape), signs))
    return np.concatenate([X, U]), np.concatenate([chi, Y, U, signs])


@pytest.mark.parametrize("speed,slack_active", [(0.4, False), (0.95, True)])
def test_condensed_step_equals_sparse_step(controller, speed, slack_active):
    w, p = problem(controller, speed)
    w[controller.ocp.nw - 15:] += 0.05  # a guess off the reference, so the step is not trivial
    sparse = ClarabelRti(controller.ocp).solve(w, p)
    dense = DaqpRti(controller.ocp).solve(w, p)
    assert sparse.ok and dense.ok
    # 0.95 m/s is above the 0.882 m/s the NMPC allows: the first stage cannot be feasible
    assert (sparse.slack.max() > 1e-4) == slack_active
    np.testing.assert_allclose(dense.w, sparse.w, rtol=0, atol=1e-7)
    np.testing.assert_allclose(dense.slack, sparse.slack, rtol=0, atol=1e-7)


def test_warm_started_solves_stay_equal(controller):
    w, p = problem(controller, 0.5)
    dense, sparse = DaqpRti(controller.ocp), ClarabelRti(controller.ocp)
    for _ in range(5):  # iterate to convergence; DAQP reuses its active set between calls
        a, b = sparse.solve(w, p), dense.solve(w, p)
        np.testing.assert_allclose(b.w, a.w, rtol=0, atol=1e-7)
        w = a.w

"""The condensed backend solves the very QP of the sparse one, also where the slacks are active, at every horizon."""

import numpy as np
import pytest

from solvers.clarabel_rti import ClarabelRti
from solvers.daqp_rti import BLOCKS, DaqpRti, condense_numpy, factor_numpy
from swmrctl.model import NX

from conftest import controller_at_horizon, moving_problem

HORIZONS = [5, 20, 40]


@pytest.fixture(scope="module", params=HORIZONS, ids=lambda N: f"N={N}")
def controller(request, tmp_path_factory):
    return controller_at_horizon(tmp_path_factory.mktemp("robot"), request.param)


@pytest.mark.parametrize("speed,slack_active", [(0.4, False), (0.95, True)])
def test_condensed_step_equals_sparse_step(controller, speed, slack_active):
    w, p = moving_problem(controller, speed)
    sparse = ClarabelRti(controller.ocp).solve(w, p)
    dense = DaqpRti(controller.ocp).solve(w, p)
    assert sparse.ok and dense.ok
    # 0.95 m/s is above the 0.882 m/s the NMPC allows: the first stage cannot be feasible
    assert (sparse.slack.max() > 1e-4) == slack_active
    np.testing.assert_allclose(dense.w, sparse.w, rtol=0, atol=1e-7)
    np.testing.assert_allclose(dense.slack, sparse.slack, rtol=0, atol=1e-7)


def test_warm_started_solves_stay_equal(controller):
    w, p = moving_problem(controller, 0.5)
    dense, sparse = DaqpRti(controller.ocp), ClarabelRti(controller.ocp)
    for _ in range(5):  # iterate to convergence; DAQP reuses its active set between calls
        a, b = sparse.solve(w, p), dense.solve(w, p)
        np.testing.assert_allclose(b.w, a.w, rtol=0, atol=1e-7)
        w = a.w


def test_compiled_condensing_equals_numpy(controller):
    """condense.c (condensing, factorisation, the QP in v) and its numpy statement give the same QP."""
    backend = DaqpRti(controller.ocp)
    assert backend._lib is not None, "no C compiler: the compiled condensing is not tested"
    w, p = moving_problem(controller, 0.95)
    assert backend._condensed_qp(w, p)
    out = {k: np.zeros_like(v) for k, v in backend._out.items()}
    blocks = dict(zip(BLOCKS, backend._blocks.outputs))
    condense_numpy(controller.ocp.N, backend.row_node, blocks, *backend._bounds, backend._u_bar, out)
    for key in ("H", "f", "lower", "upper", "m"):
        np.testing.assert_allclose(out[key], backend._out[key], rtol=1e-12, atol=1e-12, err_msg=key)
    assert factor_numpy(controller.ocp.N, backend.row_node, blocks, backend.box, out)
    for key in ("M", "A_v", "f_v"):
        np.testing.assert_allclose(out[key], backend._out[key], rtol=0, atol=1e-10, err_msg=key)
    X = backend._M[NX * (controller.ocp.N + 1):]  # du = X v: X X' is the inverse of H
    np.testing.assert_allclose(backend._H @ X @ X.T, np.eye(backend.nu), rtol=0, atol=1e-9)
    # the bounds in v: the box's, then the rows'
    for side in ("lower", "upper"):
        in_du, in_v = backend._out[side], getattr(backend, f"_{side}_v")
        np.testing.assert_array_equal(in_v, np.concatenate([in_du[backend.box], in_du[backend.nu:]]), err_msg=side)
    # DAQP's solution back to w and the slacks: condense.c's recover against numpy
    v = np.linspace(-0.1, 0.1, backend.nu)
    compiled = backend._recovered(v, w)
    lib, backend._lib = backend._lib, None
    try:
        in_numpy = backend._recovered(v, w)
        assert backend._recovered(np.where(np.arange(v.size) == 3, np.inf, v), w) is None
    finally:
        backend._lib = lib
    assert backend._recovered(np.where(np.arange(v.size) == 3, np.nan, v), w) is None
    for name, a, b in zip(("w", "slack"), compiled, in_numpy):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=name)
    assert compiled[1].max() > 0.0  # some row is violated at that v: the slacks are tested


def test_stage_blocks_are_the_expressions_of_the_ocp(controller):
    """The stage-wise function (one compiled function per distinct stage, mapped) gives every block bit for bit as
    the OCP's expressions do."""
    import casadi as ca

    from solvers.stage_blocks import block_expressions

    ocp = controller.ocp
    expressions, row_node = block_expressions(ocp)
    reference = ca.Function("reference", [ocp.w, ocp.p], [expressions[k] for k in BLOCKS])
    backend = DaqpRti(ocp)
    np.testing.assert_array_equal(backend.row_node, row_node)
    for speed in (0.4, 0.95):
        w, p = moving_problem(controller, speed)
        for key, expected, got in zip(BLOCKS, reference(w, p), backend._blocks(w, p)):
            np.testing.assert_array_equal(got, np.asarray(expected).ravel(), err_msg=key)


def test_stage_blocks_code_does_not_grow_with_the_horizon(tmp_path):
    """The interior stages share one function: at N = 40 the compiled code computes with as many operations as at
    N = 10 (what gcc takes its time over), and so do its calls."""
    from solvers.stage_blocks import stage_blocks_function

    code = {}
    for N in (10, 40):
        fn, _ = stage_blocks_function(controller_at_horizon(tmp_path, N).ocp)
        inner = [f.n_instructions() for f in fn.find_functions() if f.class_name() == "SXFunction"]
        code[N] = (sum(inner), fn.n_instructions())
    assert code[40] == code[10]
    assert code[40][0] < 5000  # the O(N) function had 62k operations at N = 40

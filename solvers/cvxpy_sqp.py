"""Gauss-Newton SQP to convergence; each QP is one parametrised (DPP) cvxpy problem solved by Clarabel.

At the iterate w, with R, h, g and their Jacobians J, J_h, J_g from the OCP:

    min  ||J dw + R||^2 + rho * sum(sigma)
    s.t. J_h dw + h = 0
         lbg - sigma <= J_g dw + g <= ubg + sigma,  sigma >= 0
         lbw <= w + dw <= ubw

The problem is built once with every number that changes as a cvxpy Parameter, so each iteration
only assigns values and re-solves (cvxpy keeps the parameter-to-data map and Clarabel's workspace).
Converged when max |dw| < step_tolerance (1e-6; Gauss-Newton converges linearly, so each factor of
ten below that costs one or two more QPs where the reference comes to rest), at most 20 QPs.
A fixed point dw = 0 of Gauss-Newton SQP satisfies the NLP's own KKT conditions (the Hessian
approximation changes the step, not the stationarity), so converged it agrees with a full NLP solver.
"""

from __future__ import annotations

import time

import casadi as ca
import cvxpy as cp
import numpy as np
from scipy import sparse

from swmrctl.compiled import fast
from swmrctl.ocp import OCP

from .base import Backend, Solution

_GOOD = {cp.OPTIMAL, cp.OPTIMAL_INACCURATE}
CLARABEL_OPTIONS = {
    "presolve_enable": False,  # else Clarabel refuses in-place data updates and cvxpy rebuilds it every QP
    "iterative_refinement_enable": False,  # as in clarabel-rti: twice the time for no visible accuracy
}


def _sparse_product(sp: ca.Sparsity, nonzeros: cp.Parameter, x: cp.Expression) -> cp.Expression:
    """M @ x for a matrix M of sparsity sp given by its nonzeros.

    cvxpy Parameters are dense: a parameter of M's full shape would make cvxpy map every entry,
    zero or not, at each solve. Scattering only the nonzeros, M x = Rows (m * (Cols x)) with constant
    0/1 selection matrices, keeps the parameter as small as M is sparse and stays DPP.
    """
    rows, cols = (np.asarray(v) for v in sp.get_triplet())
    k = np.arange(rows.size)
    pick_rows = sparse.csr_matrix((np.ones(k.size), (rows, k)), shape=(sp.size1(), k.size))
    pick_cols = sparse.csr_matrix((np.ones(k.size), (k, cols)), shape=(k.size, sp.size2()))
    return pick_rows @ cp.multiply(nonzeros, pick_cols @ x)


class CvxpySqp(Backend):
    name = "cvxpy-sqp"
    kind = "SQP"

    def __init__(self, ocp: OCP, step_tolerance: float = 1e-6, max_iterations: int = 20):
        super().__init__(ocp)
        self.step_tolerance = step_tolerance
        self.max_iterations = max_iterations
        w, p = ocp.w, ocp.p
        box_hi = np.flatnonzero(np.isfinite(ocp.ubw)).tolist()
        box_lo = np.flatnonzero(np.isfinite(ocp.lbw)).tolist()
        parts = [ocp.residual, ocp.equality, ocp.inequality]
        jacobians = [ca.jacobian(e, w) for e in parts]
        pieces = []
        for e, J in zip(parts, jacobians):
            pieces += [e, ca.vertcat(*J.nonzeros())]
        # How far each box lets w move, up and down.
        pieces += [ca.DM(ocp.ubw[box_hi]) - w[box_hi], w[box_lo] - ca.DM(ocp.lbw[box_lo])]
        # One output vector, one Parameter: cvxpy validates every Parameter at each assignment.
        self._linearise = fast(ca.Function("sqp_linearisation", [w, p], [ca.vertcat(*pieces)]))
        self._linearisation = cp.Parameter(sum(e.numel() for e in pieces))
        ends = np.cumsum([0] + [e.numel() for e in pieces])
        r, J_nz, h, Jh_nz, g, Jg_nz, room_hi, room_lo = (
            self._linearisation[a:b] for a, b in zip(ends[:-1], ends[1:])
        )

        dw = cp.Variable(ocp.nw)
        sigma = cp.Variable(ocp.ng, nonneg=True)
        J_dw, Jh_dw, Jg_dw = (_sparse_product(J.sparsity(), nz, dw) for J, nz in zip(jacobians, (J_nz, Jh_nz, Jg_nz)))
        upper = np.flatnonzero(np.isfinite(ocp.ubg))
        lower = np.flatnonzero(np.isfinite(ocp.lbg))
        constraints = [
            Jh_dw + h == 0,
            Jg_dw[upper] + g[upper] - sigma[upper] <= ocp.ubg[upper],
            Jg_dw[lower] + g[lower] + sigma[lower] >= ocp.lbg[lower],
            dw[box_hi] <= room_hi,
            -dw[box_lo] <= room_lo,
        ]
        cost = cp.sum_squares(J_dw + r) + ocp.settings.slack_penalty * cp.sum(sigma)
        self._qp = cp.Problem(cp.Minimize(cost), constraints)
        assert self._qp.is_dpp()
        self._dw, self._sigma = dw, sigma

    def solve(self, w_guess: np.ndarray, p: np.ndarray) -> Solution:
        w = w_guess.copy()
        sigma = np.zeros(self.ocp.ng)
        prepare = solve = 0.0
        status = f"not converged in {self.max_iterations} iterations"
        for iteration in range(1, self.max_iterations + 1):
            t0 = time.perf_counter()
            linearisation = self._linearise(w, p)[0]
            if not np.all(np.isfinite(linearisation)):
                ok, status = False, "not a number in the linearisation"
                break
            self._linearisation.value = linearisation
            t1 = time.perf_counter()
            try:
                self._qp.solve(solver=cp.CLARABEL, warm_start=True, **CLARABEL_OPTIONS)
                qp_status = self._qp.status
            except cp.SolverError:
                qp_status = "not solved"
            t2 = time.perf_counter()
            prepare += t1 - t0
            solve += t2 - t1
            dw = self._dw.value
            ok = qp_status in _GOOD and dw is not None and bool(np.all(np.isfinite(dw)))
            if not ok:
                status = f"QP {qp_status}".replace("_", " ")
                break
            w = w + dw
            sigma = np.maximum(self._sigma.value, 0.0)
            if np.max(np.abs(dw)) < self.step_tolerance:
                status = "converged"
                break
        # At the iteration limit w is still an SQP iterate, each of its QPs solved: a better plan
        # than one real-time iteration gives, so it is used (status says it did not converge).
        return Solution(
            w=w if ok else w_guess,
            slack=sigma if ok else np.zeros(self.ocp.ng),
            ok=ok,
            status=status,
            prepare_ms=prepare * 1e3,
            solve_ms=solve * 1e3,
            iterations=iteration,
        )

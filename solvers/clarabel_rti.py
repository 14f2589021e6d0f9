"""Real-time iteration with Clarabel: one Gauss-Newton SQP step per control step (sparse QP)."""

from __future__ import annotations

import time

import clarabel
import numpy as np
from scipy import sparse

from swmrctl.compiled import fast
from swmrctl.ocp import OCP
from swmrctl.ocp_qp import gauss_newton_qp

from .base import Backend, Solution

_GOOD = {"Solved", "AlmostSolved"}


class ClarabelRti(Backend):
    name = "clarabel-rti"
    kind = "RTI"

    def __init__(self, ocp: OCP):
        super().__init__(ocp)
        self.layout = gauss_newton_qp(ocp)
        self._qp = fast(self.layout.function)  # compiled once per OCP, called through buffers
        self._solver = None
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.settings.presolve_enable = False  # data updates in place need the full structure
        self.settings.input_sparse_dropzeros = False
        self.settings.max_iter = 60
        # Measured on the MPO-700 OCP: refinement roughly doubles the solve time and changes u_0 by
        # less than 1e-9 (static regularisation keeps the KKT factorisation accurate on its own).
        self.settings.iterative_refinement_enable = False

    def reset(self) -> None:
        self._solver = None  # its equilibration was made from the first problem it was built with

    def _matrices(self, P_nz, A_nz):
        lay = self.layout
        P = sparse.csc_matrix((P_nz, lay.P_row, lay.P_colind), shape=lay.P_shape)
        A = sparse.csc_matrix((A_nz, lay.A_row, lay.A_colind), shape=lay.A_shape)
        return P, A

    def solve(self, w_guess: np.ndarray, p: np.ndarray) -> Solution:
        t0 = time.perf_counter()
        P_nz, q, A_nz, b = self._qp(w_guess, p)
        t1 = time.perf_counter()
        if self._solver is None:
            P, A = self._matrices(P_nz, A_nz)
            cones = [clarabel.ZeroConeT(self.layout.n_eq), clarabel.NonnegativeConeT(A.shape[0] - self.layout.n_eq)]
            self._solver = clarabel.DefaultSolver(P, q, A, b, cones, self.settings)
        else:
            self._solver.update(P=P_nz, q=q, A=A_nz, b=b)
        result = self._solver.solve()
        t2 = time.perf_counter()
        status = str(result.status)
        z = np.asarray(result.x)
        ok = status in _GOOD and bool(np.all(np.isfinite(z)))
        nw = self.ocp.nw
        return Solution(
            w=w_guess + z[:nw] if ok else w_guess,
            slack=np.maximum(z[nw:], 0.0) if ok else np.zeros(self.ocp.ng),
            ok=ok,
            status=status,
            linearise_ms=(t1 - t0) * 1e3,
            solve_ms=(t2 - t1) * 1e3,
            iterations=int(result.iterations),
        )

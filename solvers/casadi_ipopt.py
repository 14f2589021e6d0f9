"""The full NLP solved to convergence every control step by IPOPT, through one CasADi nlpsol.

Variables (w, sigma); cost ||R||^2 + rho * sum(sigma); constraints h = 0, the softened rows
g - sigma <= ubg and g + sigma >= lbg (one sigma per row, one-sided rows get one side), and the
boxes on w with sigma >= 0. Every call starts from the shifted plan and from the multipliers of the
previous call (IPOPT's warm start), so a step usually takes a handful of iterations.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from swmrctl.ocp import OCP

from .base import Backend, Solution

_GOOD = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}

IPOPT_OPTIONS = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-8,  # so that its answer agrees with the other backends'
    "linear_solver": "mumps",
    "hessian_approximation": "exact",  # measured: limited-memory takes twice the iterations, thrice the time
    "warm_start_init_point": "yes",
    "mu_init": 1e-4,  # started near the solution: a large barrier would first push the iterate away from it
    # Measured on the quick slalom: where the reference comes to rest and many sign constraints are
    # active, the monotone barrier needs up to 55 iterations (p99 35); the adaptive barrier with the
    # LOQO rule, which picks mu from the warm start's own complementarity, 31 (p99 15).
    "mu_strategy": "adaptive",
    "mu_oracle": "loqo",
    "warm_start_bound_push": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    # The KKT systems are small and well scaled: MUMPS' own scaling costs ~30 % of a solve, changes nothing.
    "mumps_permuting_scaling": 0,
    "mumps_scaling": 0,
    "max_iter": 100,
}


class CasadiIpopt(Backend):
    name = "casadi-ipopt"
    kind = "NLP"

    def __init__(self, ocp: OCP):
        super().__init__(ocp)
        rho = ocp.settings.slack_penalty
        sigma = ca.SX.sym("sigma", ocp.ng)
        upper = np.flatnonzero(np.isfinite(ocp.ubg)).tolist()
        lower = np.flatnonzero(np.isfinite(ocp.lbg)).tolist()
        g = ocp.inequality
        constraints = ca.vertcat(ocp.equality, g[upper] - sigma[upper], g[lower] + sigma[lower])
        n_eq = ocp.equality.numel()
        self._lbg = np.concatenate([np.zeros(n_eq), np.full(len(upper), -np.inf), ocp.lbg[lower]])
        self._ubg = np.concatenate([np.zeros(n_eq), ocp.ubg[upper], np.full(len(lower), np.inf)])
        self._lbx = np.concatenate([ocp.lbw, np.zeros(ocp.ng)])
        self._ubx = np.concatenate([ocp.ubw, np.full(ocp.ng, np.inf)])
        nlp = {
            "x": ca.vertcat(ocp.w, sigma),
            "p": ocp.p,
            "f": ca.sumsqr(ocp.residual) + rho * ca.sum1(sigma),
            "g": constraints,
        }
        self._solver = ca.nlpsol("ocp", "ipopt", nlp, {"ipopt": IPOPT_OPTIONS, "print_time": False, "show_eval_warnings": False})
        self._lam_x = np.zeros(ocp.nw + ocp.ng)
        self._lam_g = np.zeros(constraints.numel())

    def reset(self) -> None:
        """No multipliers from an earlier Moving phase (IPOPT's warm start is within one)."""
        self._lam_x[:] = 0.0
        self._lam_g[:] = 0.0

    def solve(self, w_guess: np.ndarray, p: np.ndarray) -> Solution:
        t0 = time.perf_counter()
        x0 = np.concatenate([w_guess, np.zeros(self.ocp.ng)])
        result = self._solver(
            x0=x0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg,
            lam_x0=self._lam_x, lam_g0=self._lam_g,
        )
        t1 = time.perf_counter()
        stats = self._solver.stats()
        status = stats["return_status"]
        z = np.asarray(result["x"]).ravel()
        ok = status in _GOOD and bool(np.all(np.isfinite(z)))
        nw = self.ocp.nw
        if ok:  # a failed solve's multipliers would spoil the next warm start
            self._lam_x = np.asarray(result["lam_x"]).ravel()
            self._lam_g = np.asarray(result["lam_g"]).ravel()
        return Solution(
            w=z[:nw] if ok else w_guess,
            slack=np.maximum(z[nw:], 0.0) if ok else np.zeros(self.ocp.ng),
            ok=ok,
            status=status.replace("_", " ").lower(),
            linearise_ms=0.0,  # IPOPT's function evaluations are interleaved with its iterations
            solve_ms=(t1 - t0) * 1e3,
            iterations=int(stats["iter_count"]),
        )

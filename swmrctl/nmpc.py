"""The NMPC of Sect. III-D around any backend: references, warm start, fallback.

Each control step: Algorithm 1 gives chi_ref, u_ref, y_ref from the current state; the previous
solution, shifted by one control period (the NMPC nodes are dt apart, the control period is
shorter, so the shift interpolates), is the linearisation point with node 0 set to the measured
state; the backend improves it. When the backend fails, the previous plan, shifted to the current
time, is used instead (and counted), until the plan runs out.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from solvers.base import Backend

from .compiled import BufferedFunction, fast
from .model import NX
from .ocp import OCP


@dataclass
class NmpcResult:
    u0: np.ndarray | None  # None: no solution and no plan left (the tracker must stop)
    ok: bool  # the backend solved this step
    stg_ms: float
    prepare_ms: float
    solve_ms: float
    slack_max: float
    status: str


class Nmpc:
    def __init__(self, ocp: OCP, backend: Backend, state_trajectory: BufferedFunction, control_period: float):
        self.ocp = ocp
        self.backend = backend
        self.stg = state_trajectory
        self.period = control_period
        self.excess = fast(ocp.commanded_excess())
        self.max_refinements = 3
        self.signs = np.ones(ocp.n)
        self._plan: tuple[np.ndarray, np.ndarray] | None = None  # (states, inputs) of the last solution
        self._plan_age = 0.0  # s since the plan was computed
        self.failures = 0

    def activate(self, signs: np.ndarray) -> None:
        """Start a new Moving phase with the wheels' branch signs fixed (constraint (8))."""
        self.signs = np.asarray(signs, dtype=float)
        self._plan = None

    @staticmethod
    def _shifted(states: np.ndarray, inputs: np.ndarray, fraction: float):
        """Plan moved forward in time by fraction * dt, by linear interpolation between nodes
        (the last state extrapolated, the last input held)."""
        x = states.copy()
        x[:-1] += fraction * (states[1:] - states[:-1])
        x[-1] += fraction * (states[-1] - states[-2])
        u = inputs.copy()
        u[:-1] += fraction * (inputs[1:] - inputs[:-1])
        return x, u

    def plan_input(self) -> np.ndarray | None:
        """The last plan's input at the current time, or None when it has run out."""
        if self._plan is None:
            return None
        k = int(self._plan_age / self.ocp.settings.dt)
        if k >= self.ocp.N:
            return None
        return self._plan[1][k]

    def solve(self, chi_k: np.ndarray, z_ref: np.ndarray, z_ref_dot: np.ndarray, z_ref_ddot: np.ndarray) -> NmpcResult:
        """z_ref*: (3, N+1) reference pose and derivatives at the NMPC nodes."""
        ocp, N = self.ocp, self.ocp.N
        t0 = time.perf_counter()
        X_ref, U_ref, Y_ref = self.stg(chi_k, z_ref.ravel("F"), z_ref_dot.ravel("F"), z_ref_ddot.ravel("F"), self.signs)
        states_ref = X_ref.reshape(N + 1, NX)
        inputs_ref = U_ref.reshape(N, 3)
        p = np.concatenate([chi_k, Y_ref, U_ref, self.signs])
        if self._plan is None:
            guess_x, guess_u = states_ref.copy(), inputs_ref.copy()
        else:
            guess_x, guess_u = self._shifted(*self._plan, self._plan_age / ocp.settings.dt)
            guess_x[0] = chi_k
        stg_ms = (time.perf_counter() - t0) * 1e3
        sol = self.backend.solve(np.concatenate([guess_x.ravel(), guess_u.ravel()]), p)
        # One Gauss-Newton step is exact for the first period's bounds only near its linearisation
        # point; after a large step (at activation, after a disturbance) the commands it gives may
        # exceed a limit. Then iterate again from the new point, a few times at most.
        for _ in range(self.max_refinements):
            if not sol.ok or self.excess(sol.w, p)[0][0] <= 0.0:
                break
            again = self.backend.solve(sol.w, p)
            again.prepare_ms += sol.prepare_ms
            again.solve_ms += sol.solve_ms
            again.iterations += sol.iterations
            sol = again
        slack_max = float(sol.slack.max()) if sol.slack.size else 0.0
        if sol.ok:
            self._plan = ocp.unpack(sol.w)
            self._plan_age = 0.0
            u0 = self._plan[1][0].copy()
        else:
            self.failures += 1
            u0 = self.plan_input()
            u0 = None if u0 is None else u0.copy()
        return NmpcResult(u0, sol.ok, stg_ms, sol.prepare_ms, sol.solve_ms, slack_max, sol.status)

    def advance(self) -> None:
        """One control period has passed since the plan in use was computed."""
        if self._plan is not None:
            self._plan_age += self.period

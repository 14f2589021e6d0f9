"""The NMPC of Sect. III-D around any backend: references, warm start, fallback.

Each control step, one compiled call evaluates the reference at the nodes, runs Algorithm 1
(chi_ref, u_ref, y_ref from the current state) and shifts the previous solution by one control
period (the NMPC nodes are dt apart, the control period is shorter, so the shift interpolates);
that is the linearisation point, node 0 set to the measured state; the backend improves it.
When the backend fails, the previous plan, shifted to the current time, is used instead (and
counted), until the plan runs out. The step is split in two, `prepare_step` (the phase stg of the
timings) then `solve` (the backend's phases linearise and solve), so that the tracker can look at the
state trajectory before it asks the backend to follow it; all three depend on the measured state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from solvers.base import Backend

from .compiled import BufferedFunction, fast
from .model import NU, NX
from .ocp import OCP


@dataclass
class NmpcResult:
    u0: np.ndarray | None  # None: no solution and no plan left (the tracker must stop)
    ok: bool  # the backend solved this step
    stg_ms: float
    linearise_ms: float
    solve_ms: float
    slack_max: float
    status: str
    ref_pose: np.ndarray  # the reference pose at this step's time


@dataclass
class PreparedStep:
    """One step's OCP parameters and linearisation point, before the backend has run."""

    p: np.ndarray
    guess: np.ndarray
    z_0: np.ndarray  # the reference pose at this step's time
    stg_ms: float
    turns_back: bool  # the state trajectory reverses wheel 1 (s_1 v_1S < 0) at some node


class Nmpc:
    def __init__(self, ocp: OCP, backend: Backend, preparation: BufferedFunction, control_period: float):
        """preparation: `state_trajectory.step_preparation_function`, compiled."""
        self.ocp = ocp
        self.backend = backend
        self.preparation = preparation
        self.period = control_period
        self.excess = fast(ocp.commanded_excess())
        self.max_refinements = 3
        self.signs = np.ones(ocp.n)
        self._plan: np.ndarray | None = None  # w of the last solution
        self._no_plan = np.zeros(ocp.nw)
        self._plan_age = 0.0  # s since the plan was computed
        self._inputs_at = NX * (ocp.N + 1)  # where u_0 starts in w

    def activate(self, signs: np.ndarray) -> None:
        """Start a new Moving phase with the wheels' branch signs fixed (constraint (8))."""
        self.signs = np.asarray(signs, dtype=float)
        self._plan = None

    def plan_input(self) -> np.ndarray | None:
        """The last plan's input at the current time, or None when it has run out."""
        if self._plan is None:
            return None
        k = int(self._plan_age / self.ocp.settings.dt)
        if k >= self.ocp.N:
            return None
        i = self._inputs_at + NU * k
        return self._plan[i:i + NU]

    def predicted_poses(self) -> tuple[np.ndarray, float] | None:
        """The last plan's poses (x, y, theta) at its N+1 nodes, dt apart, and how long ago [s] its first node was;
        None without a plan."""
        if self._plan is None:
            return None
        states = self._plan[:self._inputs_at].reshape(self.ocp.N + 1, NX)
        return states[:, :3].copy(), self._plan_age

    def prepare_step(
        self, chi_k: np.ndarray, x: np.ndarray, coefficients: np.ndarray, rate: np.ndarray
    ) -> PreparedStep:
        """x, coefficients, rate: the reference at the N+1 nodes (TabulatedReference.node_data)."""
        t0 = time.perf_counter()
        plan = self._plan
        p, w_ref, w_shift, z_0 = self.preparation(
            chi_k, x, coefficients, rate, self.signs,
            self._no_plan if plan is None else plan, self._plan_age / self.ocp.settings.dt,
        )
        guess = w_ref if plan is None else w_shift
        turns_back = bool(np.any(self.signs[0] * p[self.ocp.v1_ref_index] < 0.0))
        return PreparedStep(p, guess, z_0, (time.perf_counter() - t0) * 1e3, turns_back)

    def solve(self, step: PreparedStep) -> NmpcResult:
        p, guess = step.p, step.guess
        sol = self.backend.solve(guess, p)
        # One Gauss-Newton step is exact for the first period's bounds only near its linearisation
        # point; after a large step (at activation, after a disturbance) the commands it gives may
        # exceed a limit. Then iterate again from the new point, a few times at most.
        for _ in range(self.max_refinements):
            if not sol.ok or self.excess(sol.w, p)[0][0] <= 0.0:
                break
            again = self.backend.solve(sol.w, p)
            again.linearise_ms += sol.linearise_ms
            again.solve_ms += sol.solve_ms
            again.iterations += sol.iterations
            sol = again
        slack_max = float(sol.slack.max()) if sol.slack.size else 0.0
        if sol.ok:
            # `guess` is the preparation's output buffer, rewritten next step: never keep it
            self._plan = sol.w.copy() if sol.w is guess else sol.w
            self._plan_age = 0.0
            u0 = self._plan[self._inputs_at:self._inputs_at + NU].copy()
        else:
            u0 = self.plan_input()
            u0 = None if u0 is None else u0.copy()
        return NmpcResult(u0, sol.ok, step.stg_ms, sol.linearise_ms, sol.solve_ms, slack_max, sol.status, step.z_0.copy())

    def advance(self) -> None:
        """One control period has passed since the plan in use was computed."""
        if self._plan is not None:
            self._plan_age += self.period

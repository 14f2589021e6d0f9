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


class ReferenceJointSpeeds:
    """Every wheel's joint speed |p_dot_iS| in the planned reference (0 once it has ended), tabulated once per run on
    the reference table's grid: the sign constraints' margins follow it (ocp_constraints.sign_margin), and Moving
    joins a reference that starts slower than the base where it is fast enough (time_reaching)."""

    def __init__(self, table, kinematics):
        """table: the run's reference_table.TabulatedReference; kinematics: the robot's WheelKinematics."""
        self.duration, self.h = table.duration, table.h
        t = np.linspace(0.0, self.duration, int(round(self.duration / self.h)) + 1)
        z, z_dot, _ = table.sample(t)
        c, s = np.cos(z[:, 2]), np.sin(z[:, 2])
        twist = np.stack([c * z_dot[:, 0] + s * z_dot[:, 1], -s * z_dot[:, 0] + c * z_dot[:, 1], z_dot[:, 2]])
        speeds = np.hypot(twist[0][:, None] - twist[2][:, None] * kinematics.a[None, :],
                          twist[1][:, None] + twist[2][:, None] * kinematics.b[None, :])
        self._speeds = speeds.astype(np.float32)  # (times, n)
        self._fastest = self._speeds.max(axis=1)  # (times,) the fastest joint's speed
        self._slowest = self._speeds.min(axis=1)  # (times,) the slowest joint's speed
        self._last = len(t) - 1

    def time_reaching(self, speed: float, epsilon: float, since: float) -> float:
        """The first time from `since` on (on the grid) at which the reference's fastest joint moves at `speed` or
        faster, or every joint at `epsilon` or faster, whichever comes first; `since` if neither ever does."""
        k0 = int(max(since, 0.0) / self.h)  # the grid point at or before `since`
        if k0 >= self._last:
            return since
        ends = np.flatnonzero((self._fastest[k0:] >= speed) | (self._slowest[k0:] >= epsilon))
        return since if not ends.size or ends[0] == 0 else max(since, (k0 + int(ends[0])) * self.h)

    def at(self, times: np.ndarray) -> np.ndarray:
        """(len(times), n) the joint speeds at the times, linear between grid points; 0 from the end on."""
        u = np.minimum(np.maximum(times, 0.0), self.duration) / self.h
        k = np.minimum(u.astype(np.int64), self._last - 1)
        f = (u - k)[:, None]
        out = self._speeds[k] * (1.0 - f) + self._speeds[k + 1] * f
        out[times >= self.duration] = 0.0
        return out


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
        self._plan_age = 0.0
        reset = getattr(self.backend, "reset", None)  # (Backend.reset; a wrapper or a test's stand-in may have none)
        if reset is not None:
            reset()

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
        self, chi_k: np.ndarray, x: np.ndarray, coefficients: np.ndarray, rate: np.ndarray, ref_speeds: np.ndarray
    ) -> PreparedStep:
        """x, coefficients, rate: the reference at the N+1 nodes (TabulatedReference.node_data); ref_speeds (N+1, n):
        its joint speeds there (ReferenceJointSpeeds.at)."""
        t0 = time.perf_counter()
        plan = self._plan
        p, w_ref, w_shift, z_0 = self.preparation(
            chi_k, x, coefficients, rate, self.signs, ref_speeds.ravel(),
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

"""The tracker's estimate of v_1S and omega (Sect. II-C's reduced state beyond the pose and beta_1).

No encoder measures them: the estimate integrates the input the tracker applies (v_1S += T a,
omega += T a_omega). It is the state the wheel commands are made from, and it is not pulled towards
the odometry twist a measurement may carry: wheels lag their commands, and a blend that compared
odometry with the applied values leaked every acceleration away (docs/method.md, section 3.3).
"""

from __future__ import annotations

import numpy as np

from ..kinematics import WheelKinematics


class ReducedState:
    """v_1S and omega, integrated from the applied input."""

    def __init__(self, kinematics: WheelKinematics, period: float):
        self.kinematics = kinematics
        self.period = period
        self.v = 0.0
        self.omega = 0.0
        self._last_u: tuple[float, float] | None = None  # (a, a_omega) the last integration applied
        self._last_t: float | None = None  # the measurement's time at the last step (clock)

    def twist(self, beta_1: float) -> np.ndarray:
        """The body twist (v_x, v_y, omega) of the estimate, with wheel 1 steered at beta_1."""
        return self.kinematics.twist_from_reduced(beta_1, self.v, self.omega)

    def integrate(self, u: np.ndarray) -> None:
        """u = (a, a_omega, omega_1) applied over one control period."""
        self.v += self.period * u[0]
        self.omega += self.period * u[1]
        self._last_u = (float(u[0]), float(u[1]))

    def clock(self, t: float) -> None:
        """A step at measured time t: the time that really passed since the last step's is caught up with
        (catch_up; the summary counts the late steps: run_summary.LATE_FACTOR)."""
        if self._last_t is not None:
            self.catch_up(t - self._last_t)
        self._last_t = t

    def catch_up(self, elapsed: float) -> None:
        """The step after the last integration came `elapsed` s after it, not one period: the input was applied
        that long (a late step is not a slow base). At most one period more is integrated (a stall's command
        was held, not accelerated on)."""
        if self._last_u is None or elapsed <= 0.0:  # (a clock that did not move on: nothing to catch up)
            self._last_u = None
            return
        extra = min(elapsed, 2.0 * self.period) - self.period
        if abs(extra) > 1e-9 * self.period:
            a, a_omega = self._last_u
            self.v += extra * a
            self.omega += extra * a_omega
        self._last_u = None

    def take(self, v: float, omega: float) -> None:
        """v_1S and omega given, not integrated (a twist follower's command, a fault ramp's)."""
        self.v, self.omega = v, omega

    def come_to_rest(self) -> None:
        """The base is at rest (the end of Stopping)."""
        self.v = self.omega = 0.0
        self._last_u = None

    def curvature(self) -> float:
        """Curvature omega / v_1S of the current motion (0 for a straight line)."""
        v, omega = self.v, self.omega
        return 0.0 if abs(omega) < 1e-12 else (omega / v if abs(v) > 1e-12 else float("inf"))

"""Rigid-body twist from wheel states (least squares, as odometry does) and its integration on SE(2).

Shared by the wheel-level simulator (which moves the base by this twist) and by the state estimator
on a real robot (which integrates it from the measured joint states).
"""

from __future__ import annotations

import math

import numpy as np


class WheelGeometry:
    """Precomputed geometry for the per-wheel rolling and no-lateral-slip equations."""

    def __init__(self, positions: np.ndarray, caster_offset: float):
        self.positions = np.asarray(positions, dtype=float)
        self.b = self.positions[:, 0].copy()
        self.a = self.positions[:, 1].copy()
        self.d = float(caster_offset)
        self.n = self.positions.shape[0]

    def wheel_equations(self, beta: np.ndarray) -> np.ndarray:
        """(2n, 3) matrix mapping a body twist (v_x, v_y, omega) to each wheel's
        (v_iS + d*omega, lateral velocity of S_i): rolling rows first, then lateral rows."""
        c, s = np.cos(beta), np.sin(beta)
        rolling = np.column_stack([c, s, -self.a * c + self.b * s + self.d])
        lateral = np.column_stack([-s, c, self.b * c + self.a * s])
        return np.vstack([rolling, lateral])

    def fit_twist(self, beta, steer_rate, drive_velocity) -> tuple[np.ndarray, float]:
        """Body twist that best fits the wheels, and the slip: the largest equation residual [m/s].

        Each wheel rolls with v_iW = v_iS + d (omega + omega_i) and does not slide sideways; wheel
        states that no rigid-body motion explains leave a residual, which is slip.
        """
        M = self.wheel_equations(np.asarray(beta, float))
        rhs = np.concatenate([np.asarray(drive_velocity, float) - self.d * np.asarray(steer_rate, float), np.zeros(self.n)])
        twist, *_ = np.linalg.lstsq(M, rhs, rcond=None)
        slip = float(np.max(np.abs(M @ twist - rhs)))
        return twist, slip


def integrate_pose(pose: np.ndarray, twist: np.ndarray, h: float) -> np.ndarray:
    """Exact SE(2) exponential: move pose (x, y, theta) by a constant body twist for h seconds."""
    x, y, th = pose
    vx, vy, w = twist
    phi = w * h
    if abs(phi) < 1e-6:
        sa, ca_ = 1.0 - phi * phi / 6.0, phi / 2.0
    else:
        sa, ca_ = math.sin(phi) / phi, (1.0 - math.cos(phi)) / phi
    dx_b = (sa * vx - ca_ * vy) * h
    dy_b = (ca_ * vx + sa * vy) * h
    c, s = math.cos(th), math.sin(th)
    return np.array([x + c * dx_b - s * dy_b, y + s * dx_b + c * dy_b, th + phi])

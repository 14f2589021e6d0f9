"""The reference tabulated once on a fine grid and evaluated by quintic Hermite interpolation: what the control
loop samples at the N+1 NMPC nodes every period (swmrctl.trajectory builds the analytic reference)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .trajectory import Reference

# Quintic Hermite basis on [0, 1] for (z0, h z0', h^2 z0'', h^2 z1'', h z1', z1), as coefficients of
# 1, t, ..., t^5: it matches value, first and second derivative at both ends of every interval.
_HERMITE = np.array([
    [1, 0, 0, -10, 15, -6],
    [0, 1, 0, -6, 8, -3],
    [0, 0, 0.5, -1.5, 1.5, -0.5],
    [0, 0, 0, 0.5, -1, 0.5],
    [0, 0, 0, -4, 7, -3],
    [0, 0, 0, 10, -15, 6],
], dtype=float)
_POWERS = np.arange(6)
MAX_SEGMENTS = 65536  # intervals of the table: 10.9 min of reference at the 10 ms step
BUILD_CHUNK = 4096  # intervals tabulated at a time (41 s of reference at the 10 ms step)


class TabulatedReference:
    """The same reference, sampled once on a fine grid and evaluated by quintic Hermite interpolation.

    The control loop samples the reference at the N+1 NMPC nodes every period; evaluating the
    analytic path, heading and timing there costs dozens of small numpy operations. This table
    matches the reference's pose and its first two derivatives at every grid node, and between
    nodes it is within O(h^6) of a smooth reference (h = `step`); at the smooth profile's C2 joints
    within O(h^3 * jerk). Tests bound the error on every shipped trajectory: 1e-12 m (rad) on the
    pose, 1e-10 on its velocity, 1e-8 on its acceleration. A reference longer than MAX_SEGMENTS steps is
    tabulated coarser, in bounded memory: an hour's every 55 ms, within 2.2e-8 m (1.8e-6 m/s, 4.2e-4 m/s^2) at
    the smooth profile's joints and 1e-12 m elsewhere.
    """

    def __init__(self, reference: Reference, step: float = 0.01):
        self.reference = reference
        self.name = reference.name
        self.duration = reference.duration
        # at most MAX_SEGMENTS intervals (9.4 MB): a longer reference is tabulated coarser (an hour's every 55 ms)
        segments = min(MAX_SEGMENTS, max(1, int(np.ceil(self.duration / step))))
        self.h = self.duration / segments
        t = np.linspace(0.0, self.duration, segments + 1)
        h = self.h
        self._coef = np.empty((segments, 6, 3))  # (segments, 6 powers, 3)
        for first in range(0, segments, BUILD_CHUNK):  # in chunks: an hour's reference sampled at once took 150 MB
            last = min(first + BUILD_CHUNK, segments)
            z, zd, zdd = reference.sample(t[first:last + 1])
            # per interval k: the six Hermite control values (6, 3), turned into polynomial coefficients
            control = np.stack([z[:-1], h * zd[:-1], h * h * zdd[:-1], h * h * zdd[1:], h * zd[1:], z[1:]], axis=1)
            self._coef[first:last] = np.einsum("bp,kbd->kpd", _HERMITE, control)
            if first == 0:
                self._start = z[0].copy()
        self._final = z[-1].copy()
        self._segments = segments
        self._direction = reference.start_direction()
        # rows of d^j/dt^j x^p at x (times h^j), as multipliers of x^(p - j)
        self._scale = np.array([[1.0] * 6, [float(p) for p in range(6)], [float(p * (p - 1)) for p in range(6)]])
        self._coef_rows = np.ascontiguousarray(self._coef.reshape(segments, 6 * 3))  # per interval, power-major
        self._inv_h = 1.0 / h
        self._inside_rate: dict[int, np.ndarray] = {}

    def node_data(self, t: np.ndarray):
        """What `hermite_pose` needs to evaluate the table at the ascending times t (the control loop's fast path).

        Returns (x, coefficients, rate): each time's position in its interval (0..1), the 18
        polynomial coefficients of that interval per time (power-major, then x, y, theta; all the
        times' rows in one flat array), and 1/h inside (0, duration), 0 outside (where the
        reference is at rest). `sample` gives the same values; tests check that they agree.
        """
        # (called every control period: a few plain ufuncs, which cost less than np.clip and masks)
        u = np.minimum(np.maximum(t, 0.0), self.duration) * self._inv_h
        k = u.astype(np.int64)
        np.minimum(k, self._segments - 1, out=k)
        if t[0] > 0.0 and t[-1] < self.duration:
            rate = self._inside_rate.get(t.size)
            if rate is None:  # read only: callers copy it into their buffers
                rate = self._inside_rate[t.size] = np.full(t.size, self._inv_h)
        else:
            rate = ((t > 0.0) & (t < self.duration)) * self._inv_h
        return u - k, self._coef_rows.take(k, axis=0).ravel(), rate

    def sample(self, t):
        times = np.asarray(t, dtype=float)
        flat = times.reshape(-1)
        u = np.clip(flat, 0.0, self.duration) / self.h
        k = np.minimum(u.astype(np.int64), self._segments - 1)
        x = u - k
        m = flat.size
        powers = np.empty((m, 3, 6))
        xp = x[:, None] ** _POWERS  # (m, 6)
        powers[:, 0] = xp
        powers[:, 1, 0] = 0.0
        powers[:, 1, 1:] = xp[:, :-1]
        powers[:, 2, :2] = 0.0
        powers[:, 2, 2:] = xp[:, :-2]
        powers *= self._scale
        inside = (flat > 0.0) & (flat < self.duration)
        out = powers @ self._coef[k]  # (m, 3 orders, 3 coordinates)
        z = out[:, 0]
        z_dot = out[:, 1] * (inside / self.h)[:, None]
        z_ddot = out[:, 2] * (inside / (self.h * self.h))[:, None]
        if times.ndim == 0:
            return z[0], z_dot[0], z_ddot[0]
        return z, z_dot, z_ddot

    def start_pose(self) -> np.ndarray:
        return self._start.copy()

    def final_pose(self) -> np.ndarray:
        return self._final.copy()

    def start_direction(self) -> np.ndarray:
        return self._direction.copy()

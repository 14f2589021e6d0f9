"""The fastest timing of a path under every wheel's limits (`timing: {profile: fastest}`), by TOPP-RA.

Along a fixed path the wheels' quantities are linear in the path speed (feasibility.py): with x = ṡ² and u = s̈,
the driving velocity |A_i ṡ| and steering rate |B_i ṡ| bound x from above at every s, and the drive acceleration
A_i u + A_i′ x is linear in (u, x). That is the problem TOPP-RA (Pham & Pham 2018, the `toppra` package) solves:
the time-optimal ṡ(s) from rest to rest. Its s̈ is bang-bang (piecewise constant), so the state trajectory
generator would see the reference's acceleration jump; the profile is therefore smoothed in time (its s(t), ṡ(t),
s̈(t) convolved with a compact C² kernel: a smooth s(t) from rest to rest, C⁴) and then scaled uniformly in time so
that its largest wheel quantity reaches the limit (feasibility.check: velocities scale with 1/c, accelerations with
1/c²). docs/method.md ("The fastest timing") gives the figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_GRID_POINTS = 1001  # TOPP-RA's grid in s
_KERNEL_S = 0.15  # s: half-width of the smoothing kernel (at most a tenth of the optimal duration)
_TIME_STEP = 1e-3  # s: the smoothed profile's table (quintic Hermite between nodes)
_HEADROOM = 1.005  # the scaled profile stays this far inside the limits (the check's grid is not the table's)


@dataclass(frozen=True)
class TabulatedTiming:
    """A timing law s(t) from a table of s, ṡ, s̈ at uniform times (step h), quintic Hermite in between (C² across
    nodes: scipy's BPoly.from_derivatives), stretched in time by `stretch` (s(t) = table(t / stretch)). At rest
    at 0 before t = 0 and at 1 after."""

    h: float
    s: np.ndarray
    s_dot: np.ndarray
    s_ddot: np.ndarray
    stretch: float = 1.0

    def __post_init__(self):
        from scipy.interpolate import BPoly

        nodes = self.h * np.arange(len(self.s))
        poly = BPoly.from_derivatives(nodes, np.column_stack([self.s, self.s_dot, self.s_ddot]))
        object.__setattr__(self, "_polys", (poly, poly.derivative(1), poly.derivative(2)))

    @property
    def duration(self) -> float:
        return self.h * (len(self.s) - 1) * self.stretch

    def scaled(self, stretch: float) -> TabulatedTiming:
        return TabulatedTiming(self.h, self.s, self.s_dot, self.s_ddot, self.stretch * stretch)

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.stretch
        times = np.asarray(t, float)
        local = np.clip(times / c, 0.0, self.h * (len(self.s) - 1))
        s, s_dot, s_ddot = (poly(local) for poly in self._polys)
        inside = (times > 0) & (times < self.duration)
        return s, np.where(inside, s_dot / c, 0.0), np.where(inside, s_ddot / c**2, 0.0)


def _toppra_profile(rates, bounds) -> tuple[np.ndarray, np.ndarray]:
    """TOPP-RA's time-optimal ṡ at the grid rates.s, from rest to rest, under the bounds; raises RuntimeError when
    it finds none."""
    import toppra
    from toppra.constraint import DiscretizationType, LinearConstraint

    s = rates.s
    n = rates.A.shape[1]

    def top(coefficient: np.ndarray, limits: tuple[float, float]) -> np.ndarray:
        lo, hi = limits
        with np.errstate(divide="ignore"):
            largest = np.where(coefficient > 0, hi / coefficient, np.where(coefficient < 0, lo / coefficient, np.inf))
        return np.min(largest, axis=1) ** 2

    x_max = np.minimum(top(rates.A, bounds.drive_velocity), top(rates.B, bounds.steer_velocity))
    x_max = np.minimum(x_max, 1e12)
    lo, hi = bounds.drive_acceleration

    class WheelLimits(LinearConstraint):
        def __init__(self):
            super().__init__()
            self.identical = True
            self.discretization_type = DiscretizationType.Collocation

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            F = np.vstack([np.eye(n), -np.eye(n)])
            g = np.concatenate([np.full(n, hi), np.full(n, -lo)])
            xbound = np.column_stack([np.zeros(len(s)), x_max])
            return rates.A, rates.dA, np.zeros_like(rates.A), F, g, None, xbound

    path = toppra.SplineInterpolator(s, np.column_stack([s]))
    problem = toppra.algorithm.TOPPRA([WheelLimits()], path, gridpoints=s, solver_wrapper="seidel")
    problem.compute_parameterization(0.0, 0.0)
    data = problem.problem_data
    if data.sd_vec is None or not np.all(np.isfinite(data.sd_vec)):
        raise RuntimeError(f"TOPP-RA found no parametrisation ({data.return_code})")
    s_dot = np.maximum(data.sd_vec, 0.0)
    stops = np.flatnonzero(s_dot[1:-1] <= 1e-9)
    if stops.size:  # a wheel's limit holds the path at rest there (its joint on the ICR: steering rate unbounded)
        raise RuntimeError(f"the wheels' limits stop the path at s = {s[stops[0] + 1]:.3f}")
    return s, s_dot


def _kernel(width: float, step: float) -> np.ndarray:
    """A cubic B-spline bump of half-width `width` sampled every `step`, summing to 1 (C²: so is s̈ after it)."""
    r = np.arange(-width, width + step / 2, step) / width * 2.0  # in (-2, 2)
    a = np.abs(r)
    bump = np.where(a < 1, 2 / 3 - a**2 + a**3 / 2, np.where(a < 2, (2 - a) ** 3 / 6, 0.0))
    return bump / bump.sum()


def smoothed_timing(s: np.ndarray, s_dot: np.ndarray) -> TabulatedTiming:
    """The profile ṡ(s) (from rest to rest) as a timing law, smoothed in time: s(t) (0 before, 1 after) convolved
    with a C² kernel; s, ṡ and s̈ each convolved, so they stay consistent and the ends stay exactly at rest."""
    ds = np.diff(s)
    mean = 0.5 * (s_dot[:-1] + s_dot[1:])
    dt = np.where(mean > 0, ds / np.maximum(mean, 1e-300), 0.0)
    times = np.concatenate([[0.0], np.cumsum(dt)])
    T = float(times[-1])
    accel = np.where(dt > 0, (s_dot[1:] ** 2 - s_dot[:-1] ** 2) / (2 * ds), 0.0)  # constant over each interval
    width = min(_KERNEL_S, 0.1 * T)
    step = min(_TIME_STEP, T / 4000)
    pad = width + step
    grid = np.arange(-pad, T + pad + step / 2, step)
    inside = np.clip(grid, 0.0, T)
    k = np.clip(np.searchsorted(times, inside, side="right") - 1, 0, len(dt) - 1)
    tau = inside - times[k]
    # the unsmoothed profile at the grid: constant s̈ over each interval (the interval's own)
    raw_ddot = np.where((grid > 0) & (grid < T), accel[k], 0.0)
    raw_dot = np.where((grid > 0) & (grid < T), s_dot[k] + accel[k] * tau, 0.0)
    raw_s = np.where(grid <= 0, 0.0, np.where(grid >= T, 1.0, s[k] + s_dot[k] * tau + 0.5 * accel[k] * tau**2))
    kernel = _kernel(width, step)
    half = len(kernel) // 2
    padded = np.concatenate([np.zeros(half), raw_s, np.ones(half)])
    smooth_s = np.convolve(padded, kernel, mode="valid")
    smooth_dot = np.convolve(raw_dot, kernel, mode="same")
    smooth_ddot = np.convolve(raw_ddot, kernel, mode="same")
    # from the first to the last node that moves: the ends are at rest
    moving = np.flatnonzero((smooth_s > 0) & (smooth_s < 1))
    first, last = max(moving[0] - 1, 0), min(moving[-1] + 1, len(grid) - 1)
    table = slice(first, last + 1)
    s_table = smooth_s[table].copy()
    s_table[0], s_table[-1] = 0.0, 1.0
    dot, ddot = smooth_dot[table].copy(), smooth_ddot[table].copy()
    dot[[0, -1]] = 0.0
    ddot[[0, -1]] = 0.0
    return TabulatedTiming(step, s_table, dot, ddot)


def fastest_reference(reference, robot, margin: float | None = None):
    """The reference's path and heading under the fastest timing within the robot's limits less `margin`
    (default nmpc.bound_margin): TOPP-RA, smoothed, scaled to reach the limits. Raises RuntimeError when TOPP-RA
    finds no parametrisation."""
    from .feasibility import branch_signs, check, path_rates

    margin = robot.nmpc.bound_margin if margin is None else margin
    bounds = robot.bounds.shrunk(margin)
    signs = branch_signs(robot, reference)
    rates = path_rates(robot, reference, np.linspace(0.0, 1.0, _GRID_POINTS), signs)
    s, s_dot = _toppra_profile(rates, bounds)  # RuntimeError when it finds none
    timing = smoothed_timing(s, s_dot)
    candidate = reference.retimed(timing, timing.duration)
    scale = check(robot, candidate, margin=margin).fastest_duration_s / timing.duration * _HEADROOM
    timing = timing.scaled(scale)
    return reference.retimed(timing, timing.duration)

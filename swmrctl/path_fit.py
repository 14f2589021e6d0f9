"""Splines through (or near) given points: a planner's polyline, a recording's noisy rows, a spreadsheet rounded to
millimetres. The state trajectory generation differentiates the path twice more than the wheels' steering does, so
corners and noise that an interpolating spline reproduces make the wheels steer without bound; a smoothing spline
that stays within a stated tolerance of every point rounds them off (docs/method.md, "Paths from planners and
recordings")."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

DEGREE = 5  # C4: the path's third derivative (the tangent heading's second) is continuous
_SEARCH_STEPS = 40  # bisection steps on log λ


@dataclass(frozen=True)
class ColumnSpline:
    """Splines of one parameter, one per column, evaluated together like a vector-valued BSpline: (s, nu) -> (m, k),
    or (m,) for one column made with `squeeze`."""

    splines: tuple
    squeeze: bool = False

    def __call__(self, s: np.ndarray, nu: int = 0) -> np.ndarray:
        columns = [spline(s, nu) for spline in self.splines]
        return columns[0] if self.squeeze else np.column_stack(columns)


def interpolant(u: np.ndarray, values: np.ndarray):
    """The interpolating spline of degree min(5, points - 1) through values (m,) or (m, k) at the parameters u."""
    from scipy.interpolate import make_interp_spline

    return make_interp_spline(u, values, k=min(DEGREE, len(u) - 1))


def smooth_column(u: np.ndarray, values: np.ndarray, tolerance: float):
    """The smoothing spline of values (m,) over u (cubic, least ∫f″² for its fit: scipy's make_smoothing_spline)
    with the largest smoothing whose largest deviation from the values is within `tolerance` (bisection on log λ),
    resampled densely by a quintic interpolant so that the path is C4 as the others are; interpolating when
    tolerance is 0 or the points are too few."""
    from scipy.interpolate import make_smoothing_spline

    exact = interpolant(u, values)
    if tolerance <= 0 or len(u) <= DEGREE + 1:
        return exact
    span = float(u[-1] - u[0])
    def fit(log_lam: float):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return make_smoothing_spline(u, values, lam=float(np.exp(log_lam)) * span**3)

    def within(spline) -> bool:
        return bool(np.max(np.abs(spline(u) - values)) <= tolerance)

    low, high, best = -40.0, 20.0, None  # log λ (λ in units of span³)
    top = fit(high)
    if within(top):
        best = top
    else:
        for _ in range(_SEARCH_STEPS):
            middle = 0.5 * (low + high)
            candidate = fit(middle)
            if within(candidate):
                low, best = middle, candidate
            else:
                high = middle
            if high - low < 0.1:
                break
    if best is None:
        return exact
    dense = np.linspace(u[0], u[-1], max(_DENSE_POINTS, 8 * len(u)))
    return interpolant(dense, best(dense))


def smooth_columns(u: np.ndarray, values: np.ndarray, tolerance: float) -> ColumnSpline:
    """smooth_column of each column, within `tolerance` each."""
    return ColumnSpline(tuple(smooth_column(u, values[:, k], tolerance) for k in range(values.shape[1])))


# A recording rests at its start and end while it moves slower than this fraction of its top speed: that head and
# tail are dropped (their noise would be the direction the reference leaves in).
REST_FRACTION = 0.02
_DENSE_STEP = 0.01  # s: the recording's smoothed curve is resampled this densely (at least _DENSE_POINTS points)
_DENSE_POINTS = 2000


@dataclass(frozen=True)
class Recording:
    """A recording (rows with times) as a geometric path and a timing law.

    path(u, nu) -> (m, k): the smoothed curve of the recorded columns over its own arc-length parameter u ∈ [0, 1]
    (the heading's radian counted as `heading_length` metres); the timing table (step h from the departure) gives
    u, u̇, ü at the recording's times: the file's own timing."""

    path: object  # a BSpline of all k columns
    h: float
    u: np.ndarray
    u_dot: np.ndarray
    u_ddot: np.ndarray
    residuals: np.ndarray  # (m, k): the smoothed curve less the rows, at their times

    @property
    def duration(self) -> float:
        return self.h * (len(self.u) - 1)


def _resting_ends(values: np.ndarray, tolerances: np.ndarray) -> tuple[int, int]:
    """The first and last row of the motion: the rows before the last one within the tolerances of the first row
    (the recording at rest, or at rest but for its noise) are left out, and so are those after the first one
    within them of the last row. A smoothing spline through a rest and then a start would swing back before it
    leaves (it rounds the corner in time), and its direction there would be the rest's noise."""
    def within(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.all(np.abs(a - b) <= tolerances, axis=-1)

    head = within(values, values[0])
    tail = within(values, values[-1])
    first = int(np.argmin(head)) - 1 if not head.all() else 0
    last = len(values) - int(np.argmin(tail[::-1])) if not tail.all() else len(values) - 1
    if last - first < 5:  # too little motion left to smooth: keep every row
        return 0, len(values) - 1
    return max(first, 0), min(last, len(values) - 1)


def recorded_path(t: np.ndarray, values: np.ndarray, tolerances: np.ndarray, weights: np.ndarray) -> Recording:
    """Smooth each column of values (m, k) over the times t within its tolerance, drop the resting head and tail
    (the rows within the tolerances of the first and of the last, then what the smoothed curve covers slower than
    REST_FRACTION of its top speed, the speed measured with `weights` on the columns), and
    re-parametrise what is left by its arc length: a path whose derivative never vanishes where the recording
    moves, and the recording's own timing along it."""
    rows_t, rows = t, values
    first, last = _resting_ends(values, tolerances)
    t, values = t[first:last + 1], values[first:last + 1]
    smooth = ColumnSpline(tuple(smooth_column(t, values[:, k], tolerances[k]) for k in range(values.shape[1])))
    step = min(_DENSE_STEP, (t[-1] - t[0]) / _DENSE_POINTS)
    grid = np.linspace(t[0], t[-1], int(round((t[-1] - t[0]) / step)) + 1)
    rate, acceleration = smooth(grid, 1) * weights, smooth(grid, 2) * weights
    speed = np.linalg.norm(rate, axis=1)
    moving = np.flatnonzero(speed >= REST_FRACTION * speed.max())
    span = slice(int(moving[0]), int(moving[-1]) + 1)
    grid, rate, acceleration, speed = grid[span], rate[span], acceleration[span], speed[span]
    # arc length by the trapezoid rule on the dense grid, and its rates: σ̇ = |ẋ|, σ̈ = ẋ·ẍ / |ẋ|
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(grid))])
    total = float(arc[-1])
    u = arc / total
    keep = np.concatenate([[True], np.diff(u) > 1e-12])
    points = smooth(grid[keep])
    path = interpolant(u[keep], points)
    accel = np.einsum("ij,ij->i", rate, acceleration) / np.maximum(speed, 1e-300)
    inside = np.clip(rows_t, grid[0], grid[-1])  # every row, the resting ones against the rest pose
    return Recording(path, float(grid[1] - grid[0]), u, speed / total, accel / total, smooth(inside) - rows)

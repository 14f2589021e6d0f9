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
_SEARCH_STEPS = 40  # bisection steps on log(smoothing factor)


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


def _smoothing_spline(u: np.ndarray, values: np.ndarray, factor: float):
    from scipy.interpolate import BSpline, UnivariateSpline

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # fitpack's notes on the knots it could not place
        spline = UnivariateSpline(u, values, k=DEGREE, s=factor)
    knots, coefficients, degree = spline._eval_args
    return BSpline(knots, coefficients, degree)


def smooth_column(u: np.ndarray, values: np.ndarray, tolerance: float):
    """The smoothest degree-5 spline of values (m,) over u whose largest deviation from them is within `tolerance`
    (bisection on fitpack's smoothing factor; interpolating when tolerance is 0 or the points are too few)."""
    exact = interpolant(u, values)
    if tolerance <= 0 or len(u) <= DEGREE + 1:
        return exact

    def within(spline) -> bool:
        return bool(np.max(np.abs(spline(u) - values)) <= tolerance)

    high = len(u) * tolerance**2  # every point off by the tolerance
    best = _smoothing_spline(u, values, high)
    if within(best):
        return best
    low, best = np.log(high) - 30.0, exact
    log_high = np.log(high)
    for _ in range(_SEARCH_STEPS):
        middle = 0.5 * (low + log_high)
        candidate = _smoothing_spline(u, values, float(np.exp(middle)))
        if within(candidate):
            low, best = middle, candidate
        else:
            log_high = middle
        if log_high - low < 0.05:
            break
    return best


def smooth_columns(u: np.ndarray, values: np.ndarray, tolerance: float) -> ColumnSpline:
    """smooth_column of each column, within `tolerance` each."""
    return ColumnSpline(tuple(smooth_column(u, values[:, k], tolerance) for k in range(values.shape[1])))

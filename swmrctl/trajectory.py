"""Reference pose trajectories z_ref(t) = (x, y, θ) with analytic first and second time derivatives.

A reference is a path p(s) and a heading θ(s) over the path parameter s ∈ [0, 1], and a timing law
s(t). With ′ = d/ds the chain rule gives ż = z′·ṡ and z̈ = z″·ṡ² + z′·s̈. The state trajectory generation
needs z̈, and the tangent heading's θ″ needs p‴, so every path provides its derivatives up to third order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np

if TYPE_CHECKING:  # scipy.interpolate takes ~1 s to import: only trajectories with splines pay for it
    from scipy.interpolate import BSpline

    from .config import RobotConfig, Samples

from .config import (
    CirclePath,
    LemniscatePath,
    LinePath,
    OrientationConfig,
    SamplesPath,
    SlalomPath,
    SmoothingConfig,
    TimingConfig,
    TrajectoryConfig,
    WaypointsPath,
    read_samples,
)

__all__ = ["Reference", "build_reference"]

# Dense grid in s for continuous heading branches, centroids and geometric checks.
_GRID = np.linspace(0.0, 1.0, 20001)
# Inward/outward headings are undefined at the center; closer than this they turn too fast to follow.
_CENTER_CLEARANCE = 1e-3
# A path that starts at rest in s (samples with their own times that begin at rest) leaves its start along the
# secant to where it is first this far away (metres, a radian of heading counting as _HEADING_LENGTH metres).
_DEPARTURE_LENGTH = 0.02
_HEADING_LENGTH = 0.1

PathDerivatives = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # p, p′, p″, p‴: each (m, 2)
HeadingDerivatives = tuple[np.ndarray, np.ndarray, np.ndarray]  # θ, θ′, θ″: each (m,)


def _wrap(angle: float) -> float:
    """The angle in (-π, π]."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


# ------------------------------------------------------------------------------------------ paths


class _Path(Protocol):
    center: np.ndarray | None  # the point inward/outward headings refer to by default

    def __call__(self, s: np.ndarray) -> PathDerivatives: ...


@dataclass(frozen=True)
class _Circle:
    center: np.ndarray
    radius: float
    start_angle: float
    turns: float

    def __call__(self, s: np.ndarray) -> PathDerivatives:
        rate = 2.0 * math.pi * self.turns  # dφ/ds
        phi = self.start_angle + rate * s
        radial = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        tangential = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        r = self.radius
        return (
            self.center + r * radial,
            r * rate * tangential,
            -r * rate**2 * radial,
            -r * rate**3 * tangential,
        )


@dataclass(frozen=True)
class _Slalom:
    start: np.ndarray
    heading: float
    length: float
    amplitude: float
    periods: float
    center = None

    def __call__(self, s: np.ndarray) -> PathDerivatives:
        w = 2.0 * math.pi * self.periods
        a, sin, cos, zero = self.amplitude, np.sin(w * s), np.cos(w * s), np.zeros_like(s)
        local = (
            np.stack([self.length * s, a * sin], axis=-1),
            np.stack([np.full_like(s, self.length), a * w * cos], axis=-1),
            np.stack([zero, -a * w**2 * sin], axis=-1),
            np.stack([zero, -a * w**3 * cos], axis=-1),
        )
        rotation = _rotation(self.heading).T  # rows are points: p_world = p_local · Rᵀ
        return (self.start + local[0] @ rotation, *(d @ rotation for d in local[1:]))


def _quotient(numerator: list[np.ndarray], denominator: list[np.ndarray]) -> list[np.ndarray]:
    """Derivatives 0..3 of q = N/D from those of N and D (Leibniz's rule applied to N = q·D)."""
    n, d = numerator, denominator
    q0 = n[0] / d[0]
    q1 = (n[1] - q0 * d[1]) / d[0]
    q2 = (n[2] - 2 * q1 * d[1] - q0 * d[2]) / d[0]
    q3 = (n[3] - 3 * q2 * d[1] - 3 * q1 * d[2] - q0 * d[3]) / d[0]
    return [q0, q1, q2, q3]


@dataclass(frozen=True)
class _Lemniscate:
    """Lemniscate of Bernoulli (x, y) = size·(cos φ, sin φ cos φ)/(1 + sin²φ), from its center at φ = -π/2."""

    center: np.ndarray
    size: float
    loops: float

    def __call__(self, s: np.ndarray) -> PathDerivatives:
        rate = 2.0 * math.pi * self.loops  # dφ/ds
        phi = -0.5 * math.pi + rate * s
        sin, cos, sin2, cos2 = np.sin(phi), np.cos(phi), np.sin(2 * phi), np.cos(2 * phi)
        # φ-derivatives 0..3 of cos φ, of sin φ cos φ = sin 2φ / 2 and of 1 + sin²φ = (3 - cos 2φ) / 2.
        denominator = [1 + sin**2, sin2, 2 * cos2, -4 * sin2]
        x = _quotient([cos, -sin, -cos, sin], denominator)
        y = _quotient([sin2 / 2, cos2, -2 * sin2, -4 * cos2], denominator)
        derivatives = [self.size * rate**k * np.stack([x[k], y[k]], axis=-1) for k in range(4)]
        derivatives[0] = derivatives[0] + self.center
        return tuple(derivatives)


@dataclass(frozen=True)
class _Line:
    start: np.ndarray
    end: np.ndarray
    center = None

    def __call__(self, s: np.ndarray) -> PathDerivatives:
        chord = np.broadcast_to(self.end - self.start, (len(s), 2))
        zero = np.zeros((len(s), 2))
        return self.start + s[:, None] * chord, chord, zero, zero


@dataclass(frozen=True)
class _SplinePath:
    """A degree-5 spline (C4) through points, or within the smoothing tolerance of them (path_fit); fewer than 6
    points give one polynomial."""

    spline: BSpline
    center = None

    def __call__(self, s: np.ndarray) -> PathDerivatives:
        return tuple(self.spline(s, nu) for nu in range(4))


def _fitted(u: np.ndarray, points: np.ndarray, smoothing: SmoothingConfig | None) -> BSpline:
    """The spline of the points (m, 2) over u: interpolating without smoothing, else within its tolerance of each
    point (each coordinate within tolerance/√2)."""
    from .path_fit import interpolant, smooth_columns

    if smoothing is None or smoothing.tolerance == 0:
        return interpolant(u, points)
    return smooth_columns(u, points, smoothing.tolerance / math.sqrt(2.0))


def _chord(points: np.ndarray) -> np.ndarray:
    """The chord-length parameter of consecutive distinct points, normalised to [0, 1]."""
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return chord / chord[-1]


@dataclass(frozen=True)
class _SampleFit:
    """What a samples CSV gives the reference: the path of its positions (and of its headings, None when an
    orientation mode gives the heading) over a geometric parameter, its own timing along them (None without
    times), and how far they are from the rows."""

    path: object  # (s, nu) -> (m, 2)
    heading: object | None  # (s, nu) -> (m,)
    timing: object | None  # the file's own timing: s, ṡ, s̈ at t (timing.TabulatedTiming)
    deviation: dict
    xy: np.ndarray


def _sample_fit(cfg: TrajectoryConfig, samples: Samples, follow_theta: bool) -> _SampleFit:
    """Rows with times (a recording): smoothed in time within `smoothing`, the resting head and tail dropped, and
    re-parametrised by arc length (path_fit.recorded_path), their own timing kept. Rows without times (a
    planner's path): the chord-length parameter of the rows, rows that repeat the one before dropped, smoothed
    within the tolerance. So the path, and the direction it leaves its start in, are the rows' geometry whatever
    timing is put on top."""
    from .path_fit import ColumnSpline, recorded_path, smooth_column
    from .timing import TabulatedTiming

    smoothing = cfg.smoothing or SmoothingConfig()
    theta = None
    if follow_theta:
        theta = np.unwrap(samples.theta)
        theta += _wrap(theta[0]) - theta[0]
    pose = samples.xy if theta is None else np.column_stack([samples.xy, theta])
    if samples.t is not None:
        tolerances = np.array([smoothing.tolerance / math.sqrt(2.0)] * 2 + [smoothing.angle] * (theta is not None))
        weights = np.array([1.0, 1.0] + [_HEADING_LENGTH] * (theta is not None))
        recording = recorded_path(samples.t, pose, tolerances, weights)
        deviation = {"position_m": float(np.max(np.hypot(recording.residuals[:, 0], recording.residuals[:, 1])))}
        heading = None
        if theta is not None:
            deviation["heading_rad"] = float(np.max(np.abs(recording.residuals[:, 2])))
            heading = ColumnSpline((lambda s, nu: recording.path(s, nu)[:, 2],), True)
        timing = TabulatedTiming(recording.h, recording.u, recording.u_dot, recording.u_ddot)
        return _SampleFit(lambda s, nu: recording.path(s, nu)[:, :2], heading, timing, deviation, samples.xy)
    scaled = pose if theta is None else np.column_stack([samples.xy, _HEADING_LENGTH * theta])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(scaled, axis=0), axis=1) > 1e-9])
    if keep.sum() < 2:
        raise cfg.error("orientation", "the samples' positions never change: leave orientation out to follow their "
                                       "theta")
    u = _chord(scaled[keep])
    path = _fitted(u, samples.xy[keep], smoothing)
    heading = None
    if theta is not None:
        heading = ColumnSpline((smooth_column(u, theta[keep], smoothing.angle),), True)
    return _SampleFit(path, heading, None, {}, samples.xy)


def _path(cfg: TrajectoryConfig, samples: _SampleFit | None) -> _Path:
    path = cfg.path
    if isinstance(path, CirclePath):
        return _Circle(np.array(path.center), path.radius, path.start_angle, path.turns)
    if isinstance(path, SlalomPath):
        return _Slalom(np.array(path.start), path.heading, path.length, path.amplitude, path.periods)
    if isinstance(path, LemniscatePath):
        return _Lemniscate(np.array(path.center), path.size, path.loops)
    if isinstance(path, LinePath):
        return _Line(np.array(path.from_), np.array(path.to))
    if isinstance(path, WaypointsPath):
        points = np.array(path.points)
        return _SplinePath(_fitted(_chord(points), points, cfg.smoothing))
    assert isinstance(path, SamplesPath) and samples is not None
    return _SplinePath(samples.path)


# --------------------------------------------------------------------------------------- headings


class _Heading(Protocol):
    def __call__(self, s: np.ndarray, path: PathDerivatives) -> HeadingDerivatives: ...


@dataclass(frozen=True)
class _Constant:
    heading: float

    def __call__(self, s: np.ndarray, path: PathDerivatives) -> HeadingDerivatives:
        zero = np.zeros_like(s)
        return np.full_like(s, self.heading), zero, zero


@dataclass(frozen=True)
class _Rate:
    start: float
    change: float  # total heading change over the path: rate · duration

    def __call__(self, s: np.ndarray, path: PathDerivatives) -> HeadingDerivatives:
        return self.start + self.change * s, np.full_like(s, self.change), np.zeros_like(s)


class _VectorDirection:
    """θ = atan2(v) + offset of a plane vector v(s): the tangent p′, or c - p (inward), or p - c (outward).

    atan2 is unwrapped on a dense grid once; each evaluation takes the branch closest to the grid's.
    """

    def __init__(self, vector: Callable[[PathDerivatives], tuple[np.ndarray, ...]], offset: float, path: _Path):
        self._vector = vector
        self._offset = offset
        v = vector(path(_GRID))[0]
        branch = np.unwrap(np.arctan2(v[:, 1], v[:, 0]) + offset)
        self._branch = branch + (_wrap(branch[0]) - branch[0])

    def __call__(self, s: np.ndarray, path: PathDerivatives) -> HeadingDerivatives:
        v, v1, v2 = self._vector(path)
        raw = np.arctan2(v[:, 1], v[:, 0]) + self._offset
        theta = raw + 2 * np.pi * np.round((np.interp(s, _GRID, self._branch) - raw) / (2 * np.pi))
        norm2 = np.einsum("ij,ij->i", v, v)
        cross1 = v[:, 0] * v1[:, 1] - v[:, 1] * v1[:, 0]
        cross2 = v[:, 0] * v2[:, 1] - v[:, 1] * v2[:, 0]
        # θ′ = (v × v′)/|v|²;  θ″ = (v × v″)/|v|² - 2 (v × v′)(v · v′)/|v|⁴
        dot1 = np.einsum("ij,ij->i", v, v1)
        return theta, cross1 / norm2, cross2 / norm2 - 2 * cross1 * dot1 / norm2**2


@dataclass(frozen=True)
class _SplineHeading:
    """The samples' own theta column (unwrapped), interpolated like their positions."""

    spline: BSpline

    def __call__(self, s: np.ndarray, path: PathDerivatives) -> HeadingDerivatives:
        return tuple(self.spline(s, nu) for nu in range(3))


def _heading(cfg: TrajectoryConfig, orientation: OrientationConfig | None, path: _Path, duration: float,
             samples: _SampleFit | None) -> _Heading:
    if orientation is None:
        assert samples is not None and samples.heading is not None
        return _SplineHeading(samples.heading)
    if orientation.mode == "fixed":
        return _Constant(_wrap(orientation.offset))
    if orientation.mode == "rate":
        return _Rate(_wrap(orientation.offset), orientation.rate * duration)
    p, p1, _, _ = path(_GRID)
    if orientation.mode == "tangent":
        speed = np.linalg.norm(p1, axis=1)
        if speed.min() <= 1e-9 * speed.max():
            s = _GRID[np.argmin(speed)]
            raise cfg.error(
                "orientation.mode",
                f"the path comes to a halt at s = {s:.3f}, where its tangent is undefined; "
                "use mode fixed or rate",
            )
        return _VectorDirection(lambda d: d[1:], orientation.offset, path)
    center = _center(orientation, path, p)
    distance = np.linalg.norm(p - center, axis=1)
    if distance.min() < _CENTER_CLEARANCE:
        s = _GRID[np.argmin(distance)]
        raise cfg.error(
            "orientation.center",
            f"mode {orientation.mode} points at ({center[0]:g}, {center[1]:g}), which the path passes within "
            f"{_CENTER_CLEARANCE:g} m of (at s = {s:.3f}); set `orientation.center` to a point off the path",
        )
    if orientation.mode == "inward":
        return _VectorDirection(lambda d: (center - d[0], -d[1], -d[2]), orientation.offset, path)
    return _VectorDirection(lambda d: (d[0] - center, d[1], d[2]), orientation.offset, path)


def _center(orientation: OrientationConfig, path: _Path, points: np.ndarray) -> np.ndarray:
    if orientation.center is not None:
        return np.array(orientation.center)
    if path.center is not None:
        return path.center
    return points.mean(axis=0)  # the centroid of the path, uniform in s


# ----------------------------------------------------------------------------------------- timing


class _Timing(Protocol):
    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class _ConstantTiming:
    duration: float

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        moving = (t >= 0) & (t <= self.duration)
        return np.clip(t / self.duration, 0.0, 1.0), np.where(moving, 1.0 / self.duration, 0.0), np.zeros_like(t)


@dataclass(frozen=True)
class _SmoothTiming:
    """ṡ = V·h(τ) over each ramp with h(τ) = 3τ² - 2τ³, V in between; V = 1/(T - ramp) so that s(T) = 1.

    h(0) = h′(0) = 0 and h(1) = 1, h′(1) = 0: the reference starts and ends at rest with zero acceleration
    and s is C2. s is h's integral H(τ) = τ³ - τ⁴/2 over the ramps (H(1) = 1/2), linear in between.
    """

    duration: float
    ramp: float

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T, ramp = self.duration, self.ramp
        V = 1.0 / (T - ramp)
        rise = np.clip(t / ramp, 0.0, 1.0)  # τ of the starting ramp
        fall = np.clip((T - t) / ramp, 0.0, 1.0)  # τ of the ending ramp, counted back from T

        def h(tau):
            return tau**2 * (3 - 2 * tau)

        def dh(tau):
            return 6 * tau * (1 - tau)

        def H(tau):
            return tau**3 * (1 - tau / 2)

        s = np.where(
            t <= ramp,
            V * ramp * H(rise),
            np.where(t >= T - ramp, 1.0 - V * ramp * H(fall), V * (t - ramp / 2)),
        )
        return s, V * h(np.minimum(rise, fall)), V / ramp * (dh(rise) - dh(fall))


def _timing(timing: TimingConfig | None, duration: float) -> _Timing:
    if timing is not None and timing.profile == "smooth":
        return _SmoothTiming(duration, timing.ramp)
    return _ConstantTiming(duration)  # also samples without timing: s = t/T reproduces their own times


# -------------------------------------------------------------------------------------- reference


class Reference:
    """A reference pose trajectory over t ∈ [0, duration], at rest at its start pose before and at its
    final pose after."""

    def __init__(self, name: str, duration: float, path: _Path, heading: _Heading, timing: _Timing,
                 direction: np.ndarray | None = None, deviation: dict | None = None):
        self.name = name
        self.duration = duration
        self._path = path
        self._heading = heading
        self._timing = timing
        # the unit direction in which the reference leaves its start (default: z′ at s = 0)
        self._direction = _start_direction(self._geometry) if direction is None else direction
        # samples and smoothed waypoints: how far the path is from the given points, {"position_m", "heading_rad"}
        self.deviation = deviation

    def _geometry(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """z(s), z′(s), z″(s), each (m, 3)."""
        path = self._path(s)
        theta = self._heading(s, path)
        return tuple(np.column_stack([path[k], theta[k]]) for k in range(3))

    def geometry(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pose z(s) and its first two derivatives in the path parameter s ∈ [0, 1], each (len(s), 3)."""
        return self._geometry(np.asarray(s, dtype=float).reshape(-1))

    def path_timing(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The timing law: s, ṡ, s̈ at the times t (1-D)."""
        return self._timing(np.asarray(t, dtype=float).reshape(-1))

    def retimed(self, timing: _Timing, duration: float, name: str | None = None) -> Reference:
        """The same path and heading under another timing law."""
        return Reference(name or self.name, duration, self._path, self._heading, timing, self._direction,
                         self.deviation)

    def sample(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose z = (x, y, θ), its first and its second time derivative at the times t.

        Each has shape (len(t), 3), or (3,) for a scalar t. θ is continuous (unwrapped, starting in (-π, π]).
        For t < 0 the start pose at rest, for t > duration the final pose at rest.
        """
        times = np.asarray(t, dtype=float)
        s, s_dot, s_ddot = self._timing(times.reshape(-1))
        z, z1, z2 = self._geometry(s)
        z_dot = z1 * s_dot[:, None]
        z_ddot = z2 * (s_dot**2)[:, None] + z1 * s_ddot[:, None]
        if times.ndim == 0:
            return z[0], z_dot[0], z_ddot[0]
        return z, z_dot, z_ddot

    def start_pose(self) -> np.ndarray:
        return self._geometry(np.zeros(1))[0][0]

    def final_pose(self) -> np.ndarray:
        return self._geometry(np.ones(1))[0][0]

    def start_direction(self) -> np.ndarray:
        """Unit direction (ẋ, ẏ, θ̇), world frame, in which the reference leaves its start.

        From the path's geometry, whatever the timing on top (the smooth profile starts at rest): the path
        derivative d/ds at s = 0, or where the path itself starts at rest in s (samples with their own times that
        begin at rest) the secant to where it is first _DEPARTURE_LENGTH away.
        """
        return self._direction.copy()


def _start_direction(geometry) -> np.ndarray:
    z, z1, _ = geometry(_GRID)
    scale = np.array([1.0, 1.0, _HEADING_LENGTH])
    speed = np.linalg.norm(z1 * scale, axis=1)
    if speed[0] > 1e-3 * speed.max():
        return z1[0] / np.linalg.norm(z1[0])
    away = np.linalg.norm((z - z[0]) * scale, axis=1)
    far = np.flatnonzero(away >= min(_DEPARTURE_LENGTH, 0.5 * away.max()))
    chord = z[far[0]] - z[0]
    return chord / np.linalg.norm(chord)


def _deviation(reference: Reference, fit: _SampleFit | None, waypoints: np.ndarray | None) -> dict | None:
    """How far the path is from the given points: a recording's smoothed curve from its rows at their times; a
    planner's path from its rows (or smoothed waypoints) at their chord-length parameters."""
    if fit is not None and fit.deviation:
        return fit.deviation
    if fit is None and waypoints is None:
        return None
    points = fit.xy if fit is not None else waypoints
    distinct = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
    z = reference.geometry(_chord(points[distinct]))[0]
    deviation = {"position_m": float(np.max(np.linalg.norm(z[:, :2] - points[distinct], axis=1)))}
    return deviation


def _orientation(cfg: TrajectoryConfig, samples: Samples | None) -> OrientationConfig | None:
    """The heading's mode; None: the samples' own theta column."""
    if cfg.orientation is not None or samples is None:
        return cfg.orientation
    return None if samples.theta is not None else OrientationConfig()  # no theta column: tangent, as other paths


def build_reference(cfg: TrajectoryConfig, robot: RobotConfig | None = None) -> Reference:
    """The reference of a trajectory file; reads the CSV of a `samples` path. The `fastest` timing profile needs
    the robot whose wheel limits it is fastest for. Raises ConfigError if that file is missing or malformed, if
    the geometry makes the heading undefined, or if the fastest profile has no robot or no timing."""
    samples = read_samples(cfg) if isinstance(cfg.path, SamplesPath) else None
    orientation = _orientation(cfg, samples)
    fit = _sample_fit(cfg, samples, orientation is None) if samples is not None else None
    if samples is not None and orientation is not None:
        _check_moves(cfg, fit)
    fastest = cfg.timing is not None and cfg.timing.profile == "fastest"
    if fastest and orientation is not None and orientation.mode == "rate":
        raise cfg.error("orientation.mode", "mode rate turns at `rate` over the duration, which the fastest "
                                            "profile finds only from the heading; use fixed, tangent, inward or "
                                            "outward, or a timing with a duration")
    if cfg.timing is not None:
        duration = cfg.timing.duration if not fastest else 1.0  # the fastest profile's is found below
        timing = _timing(cfg.timing, duration)
    else:
        timing = fit.timing
        duration = timing.duration
    path = _path(cfg, fit)
    heading = _heading(cfg, orientation, path, duration, fit)
    waypoints = np.array(cfg.path.points) if isinstance(cfg.path, WaypointsPath) and cfg.smoothing else None
    reference = Reference(cfg.name, duration, path, heading, timing)
    reference.deviation = _deviation(reference, fit, waypoints)
    if fastest:
        from .timing import fastest_reference

        if robot is None:
            raise cfg.error("timing.profile", "profile fastest times the path for a robot's wheel limits: it needs "
                                              "the robot (as `swmrctl track` and `check` give it)")
        try:
            reference = fastest_reference(reference, robot, cfg.timing.margin)
        except RuntimeError as exc:
            raise cfg.error("timing.profile", f"no fastest timing within robot '{robot.name}''s limits: {exc}") \
                from None
    return reference


def _check_moves(cfg: TrajectoryConfig, fit: _SampleFit) -> None:
    """An orientation mode ignores the file's theta: the positions must change."""
    if np.all(fit.xy == fit.xy[0]):
        raise cfg.error(
            "orientation", "the samples' positions never change: leave orientation out to follow their theta"
        )

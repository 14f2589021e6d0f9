"""Whether a reference asks the wheels for more than their limits, before anything moves (`swmrctl check`, and the
warning at the start of `swmrctl track`).

Along a fixed path z(s) every wheel quantity of the state trajectory generator is a function of s times the path
speed: the reduced state χ follows from (z, z′ṡ) and the input u from z̈ = z″ṡ² + z′s̈ through the model's
decoupling z̈ = m(χ) + H(χ)u (Algorithm 1 without feedback, on the reference itself). So with ′ = d/ds

    joint speed  |ṗ_iS| = J_i(s) ṡ,   driving velocity  v_iW = A_i(s) ṡ,   steering rate  ω_i = B_i(s) ṡ,
    drive acceleration  v̇_iW = A_i′(s) ṡ² + A_i(s) s̈,

where J_i, A_i, B_i are the model's wheel quantities (SwmrModel.wheel_quantities) at ṡ = 1, s̈ = 0 (docs/method.md,
"Feasibility and the fastest timing"). `path_rates` evaluates them; `check` compares a reference's wheel
quantities against the limits shrunk by the bound margin, finds where it passes near a singularity, and the
shortest duration of the same path and profile (a timing scaled uniformly in time: velocities scale with 1/c and
accelerations with 1/c², so it is found exactly, without a search). reference_check.fastest_duration is that, for
a robot and a trajectory file; reference_check.run_check is `swmrctl check`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import casadi as ca

    from .config import RobotConfig
    # (annotations only: a Reference is swmrctl.trajectory's, which imports this module through swmrctl.timing)

QUANTITIES = ("drive_velocity", "drive_acceleration", "steer_velocity")
_DIFFERENCE_STEP = 1e-5  # in s ∈ [0, 1]: the central difference of A_i(s) (smooth, evaluated exactly)
_TIME_STEP = 0.005  # s: the check's grid, at most _MOST_POINTS
_MOST_POINTS = 100_001
CHECK_CHUNK = 8192  # grid points evaluated at a time by `check` (its memory: a few MB, whatever the duration)
_SLACK = 1.0 + 1e-9  # a ratio this close to 1 is on the limit, not beyond it


def reduced_state_function(model) -> ca.Function:
    """(z[3], ż[3], s[n]) -> χ = (x, y, θ, β_1, v_1S, ω) on branch s_1: the state whose pose rates are ż (model (5):
    the body twist is Rᵀ(θ) ż and joint 1 moves with it)."""
    import casadi as ca

    z, z_dot, s = ca.SX.sym("z", 3), ca.SX.sym("z_dot", 3), ca.SX.sym("s", model.n)
    c, sn = ca.cos(z[2]), ca.sin(z[2])
    body = ca.vertcat(c * z_dot[0] + sn * z_dot[1], -sn * z_dot[0] + c * z_dot[1])
    omega = z_dot[2]
    d1 = body[0] - omega * model.a[0]
    n1 = body[1] + omega * model.b[0]
    beta_1 = ca.atan2(s[0] * n1, s[0] * d1)
    v_1 = s[0] * ca.sqrt(d1**2 + n1**2)
    return ca.Function("reduced_state", [z, z_dot, s], [ca.vertcat(z, beta_1, v_1, omega)])


@lru_cache(maxsize=16)
def _rate_function(positions: tuple, caster_offset: float) -> ca.Function:
    """(z, z′, z″, s) -> (J, A, B, u): every wheel's joint speed, driving velocity and steering rate at ṡ = 1, s̈ = 0,
    and the model's input u there, from the symbolic model."""
    import casadi as ca

    from .kinematics import WheelKinematics
    from .model import SwmrModel

    model = SwmrModel(WheelKinematics(np.array(positions), caster_offset))
    z, z1, z2, s = ca.SX.sym("z", 3), ca.SX.sym("z1", 3), ca.SX.sym("z2", 3), ca.SX.sym("s", model.n)
    chi = reduced_state_function(model)(z, z1, s)
    m, H = model.decoupling(chi)
    u = ca.solve(H, z2 - m)
    _, rate, speed, drive = model.wheel_quantities(chi, u, s)
    from .compiled import compile_function

    return compile_function(ca.Function("path_rates", [z, z1, z2, s], [ca.fabs(speed), drive, rate, u]))


@dataclass(frozen=True)
class PathRates:
    """The wheel quantities per unit path speed at path parameters s (each (m, n)): J joint speed, A driving
    velocity, B steering rate, dA = A′(s)."""

    s: np.ndarray
    J: np.ndarray
    A: np.ndarray
    B: np.ndarray
    dA: np.ndarray


_CHUNK = 2048  # points per call of the mapped function


@lru_cache(maxsize=16)
def _mapped(function):
    return function.map(_CHUNK)


def _evaluate(function, reference: Reference, s: np.ndarray, signs: np.ndarray):
    """The function's outputs at every s, (len(s), ·) each, in chunks of _CHUNK (the last one padded)."""
    z, z1, z2 = reference.geometry(s)
    m = len(s)
    padded = -(-m // _CHUNK) * _CHUNK
    inputs = [np.pad(a.T, ((0, 0), (0, padded - m)), mode="edge") for a in (z, z1, z2)]
    branches = np.repeat(signs[:, None], _CHUNK, axis=1)
    mapped = _mapped(function)
    parts = [mapped(*(a[:, k:k + _CHUNK] for a in inputs), branches) for k in range(0, padded, _CHUNK)]
    return [np.concatenate([np.array(part[i]) for part in parts], axis=1).T[:m] for i in range(len(parts[0]))]


def path_rates(robot: RobotConfig, reference: Reference, s: np.ndarray, signs: np.ndarray) -> PathRates:
    """J, A, B and A′ of every wheel at the path parameters s, on the branches `signs` (branch_signs)."""
    function = _rate_function(tuple(map(tuple, robot.positions)), robot.caster_offset)
    J, A, B, _ = _evaluate(function, reference, s, signs)
    h = _DIFFERENCE_STEP
    ahead, behind = np.minimum(s + h, 1.0), np.maximum(s - h, 0.0)
    dA = (_evaluate(function, reference, ahead, signs)[1] - _evaluate(function, reference, behind, signs)[1]) \
        / (ahead - behind)[:, None]
    return PathRates(s, J, A, B, dA)


def branch_signs(robot: RobotConfig, reference: Reference, start_steering=None) -> np.ndarray:
    """The sign of every wheel's v_iS as the run fixes it: the wheels set to the reference's start configuration
    (each wheel's angle nearest 0 mod π, as the tracker's start configuration from wheels at 0; or
    `start_steering`), each rolling along its joint's velocity there one way or the other."""
    from .kinematics import WheelKinematics

    kinematics = WheelKinematics(robot.positions, robot.caster_offset)
    direction, theta = reference.start_direction(), float(reference.start_pose()[2])
    c, s = np.cos(theta), np.sin(theta)
    twist = np.array([c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1], direction[2]])
    if kinematics.icr_on_joint(twist):  # the tracker starts by translating then (tracker/open_loop.py)
        twist = np.array([twist[0], twist[1], 0.0])
    beta = (np.asarray(start_steering, float) if start_steering is not None
            else kinematics.steering_for(twist, np.zeros(robot.n)))
    joint = kinematics.joint_velocities(twist)
    along = joint[:, 0] * np.cos(beta) + joint[:, 1] * np.sin(beta)
    return np.where(along < 0, -1.0, 1.0)


def ratio(values: np.ndarray, limits: tuple[float, float]) -> np.ndarray:
    """How far each value goes towards its side's limit: value / max for values >= 0, value / min below."""
    lo, hi = limits
    return np.maximum(values / hi, values / lo)


@dataclass
class Feasibility:
    """What `check` found; `as_json` is the file `--json` writes."""

    feasible: bool
    duration_s: float
    worst: dict  # {"wheel", "quantity", "t", "value", "limit"}: where a quantity comes closest to (or beyond) its limit
    fastest_duration_s: float  # the shortest duration of the same path and profile that is feasible
    near_singular: list[dict] = field(default_factory=list)  # {"wheel", "t_from", "t_to", "duration_s", ...}
    peak: dict = field(default_factory=dict)  # by quantity: the largest fraction of its limit it reaches
    margin: float = 0.0

    def as_json(self) -> dict:
        return {"feasible": self.feasible, "duration_s": self.duration_s, "worst": self.worst,
                "fastest_duration_s": self.fastest_duration_s, "near_singular": self.near_singular,
                "peak_fraction": self.peak, "margin": self.margin}

    def describe(self) -> str:
        """One paragraph: infeasible (where, by how much, the fastest feasible duration) or feasible; near
        singularities."""
        w = self.worst
        if self.feasible:
            text = (f"the reference is feasible: at most {w['ratio']:.0%} of a wheel limit (wheel {w['wheel']} "
                    f"{w['quantity']} {w['value']:.3g} of ±{abs(w['limit']):.3g} at t = {w['t']:.2f} s)")
        else:
            text = (f"the reference asks wheel {w['wheel']} for a {w['quantity']} of {w['value']:.3g} at t = "
                    f"{w['t']:.2f} s, beyond its limit of {abs(w['limit']):.3g} in magnitude (the robot's limit less the bound margin "
                    f"{self.margin:g}); the same path and profile are feasible in {self.fastest_duration_s:.2f} s "
                    f"or more, not {self.duration_s:.2f} s")
        for near in self.near_singular[:3]:
            text += (f"; wheel {near['wheel']}'s joint moves slower than sign_epsilon from t = {near['t_from']:.2f} "
                     f"to {near['t_to']:.2f} s (least {near['min_joint_speed']:.2g} m/s"
                     + (", the ICR on its steering axis" if near["icr_on_joint"] else "") + ")")
        if len(self.near_singular) > 3:
            text += f"; and {len(self.near_singular) - 3} more such intervals"
        return text


def time_grid(duration: float) -> np.ndarray:
    return np.linspace(0.0, duration, int(min(_MOST_POINTS, max(2001, duration / _TIME_STEP + 1))))


@dataclass(frozen=True)
class WheelSeries:
    """The wheel quantities of a reference at the times t (each (m, n))."""

    t: np.ndarray
    joint_speed: np.ndarray
    drive_velocity: np.ndarray
    drive_acceleration: np.ndarray
    steer_velocity: np.ndarray


def wheel_series(robot: RobotConfig, reference: Reference, signs: np.ndarray, t: np.ndarray | None = None) -> WheelSeries:
    """Every wheel's joint speed, driving velocity, drive acceleration and steering rate along the reference."""
    t = time_grid(reference.duration) if t is None else t
    s, s_dot, s_ddot = reference.path_timing(t)
    rates = path_rates(robot, reference, s, signs)
    sd, sdd = s_dot[:, None], s_ddot[:, None]
    return WheelSeries(t, rates.J * sd, rates.A * sd, rates.dA * sd**2 + rates.A * sdd, rates.B * sd)


def check(robot: RobotConfig, reference: Reference, *, margin: float | None = None, start_steering=None) -> Feasibility:
    """The reference's wheel quantities against the robot's limits shrunk by `margin` (default the robot's
    nmpc.bound_margin), where it passes near a singularity, and the fastest feasible duration of its timing.

    The grid is evaluated CHECK_CHUNK times at a time and reduced as it goes (the largest fraction of each limit
    and where, the slow joints' intervals): the same result as on the whole grid at once, in memory that does not
    grow with the reference's duration."""
    margin = robot.nmpc.bound_margin if margin is None else margin
    bounds = robot.bounds.shrunk(margin)
    signs = branch_signs(robot, reference, start_steering)
    grid = time_grid(reference.duration)
    best = {quantity: None for quantity in QUANTITIES}  # (fraction, value, t, wheel): its worst point so far
    slow = _SlowJoints(robot)
    for first in range(0, len(grid), CHECK_CHUNK):
        series = wheel_series(robot, reference, signs, grid[first:first + CHECK_CHUNK])
        for quantity in QUANTITIES:
            values = getattr(series, quantity)
            fraction = ratio(values, getattr(bounds, quantity))
            k, wheel = np.unravel_index(int(np.argmax(fraction)), fraction.shape)
            top = float(fraction[k, wheel])
            # as argmax on the whole grid: ties go to the earlier point, and a NaN (a singular point) beats any number
            held = best[quantity]
            if held is None or top > held[0] or (np.isnan(top) and not np.isnan(held[0])):
                best[quantity] = (top, float(values[k, wheel]), float(series.t[k]), int(wheel))
        slow.add(series)
        del series, values, fraction  # before the next chunk's are made
    worst, peak, scale = None, {}, 0.0
    for quantity in QUANTITIES:
        top, value, t, wheel = best[quantity]
        limits = getattr(bounds, quantity)
        peak[quantity] = top
        # velocities scale with 1/c under t -> c t, accelerations with 1/c²
        scale = max(scale, top if quantity != "drive_acceleration" else float(np.sqrt(max(top, 0.0))))
        if worst is None or top > worst["ratio"]:
            worst = {"wheel": wheel + 1, "quantity": quantity, "t": t, "value": value,
                     "limit": limits[1] if value >= 0 else limits[0], "ratio": top}
    return Feasibility(
        feasible=bool(worst["ratio"] <= _SLACK), duration_s=float(reference.duration), worst=worst,
        fastest_duration_s=float(reference.duration * scale), near_singular=slow.intervals(),
        peak=peak, margin=margin,
    )


def near_singular(robot: RobotConfig, series: WheelSeries) -> list[dict]:
    """Where, while the reference moves, a wheel's joint is slower than nmpc.sign_epsilon (the NMPC's sign
    constraints then need their slack, and a joint at rest leaves its wheel's steering undefined): each interval
    with its wheel, times, least joint speed and whether the ICR lies on the steering axis. The resting start and
    end, which Starting and Stopping drive, are not counted."""
    slow = _SlowJoints(robot)
    slow.add(series)
    return slow.intervals()


class _SlowJoints:
    """near_singular, fed the series a piece at a time (in order of time): every run of a joint slower than
    sign_epsilon as it goes, with its least speed and whether the ICR is on the joint, and the first and last time
    every joint is clear of it (the moving part). A run inside the moving part lies wholly inside it (every joint is
    clear at both its ends), so the runs kept are those that start and end within it."""

    def __init__(self, robot: RobotConfig):
        self.epsilon = robot.nmpc.sign_epsilon
        self.clear_first = self.clear_last = None  # times of the first and last point with every joint clear
        self.t_first = self.t_last = None  # the series' first and last time
        self.open: dict[int, dict] = {}  # by wheel: its run still going at the end of the last piece
        self.runs: list[dict] = []

    def add(self, series: WheelSeries) -> None:
        from .kinematics import WheelKinematics

        speed, t = series.joint_speed, series.t
        if not len(t):
            return
        if self.t_first is None:
            self.t_first = float(t[0])
        self.t_last = float(t[-1])
        clear = np.all(speed >= self.epsilon, axis=1)
        if clear.any():
            if self.clear_first is None:
                self.clear_first = float(t[int(np.argmax(clear))])
            self.clear_last = float(t[len(t) - 1 - int(np.argmax(clear[::-1]))])
        fastest = np.maximum(speed.max(axis=1), 1e-12)
        for wheel in range(speed.shape[1]):
            slow = speed[:, wheel] < self.epsilon
            edges = np.flatnonzero(np.diff(np.concatenate([[0], slow.astype(int), [0]])))
            for start, stop in zip(edges[::2], edges[1::2]):
                span = slice(start, stop)
                piece = {"t_from": float(t[start]), "t_to": float(t[stop - 1]),
                         "min_joint_speed": float(speed[span, wheel].min()),
                         "icr_on_joint": bool(np.any(speed[span, wheel] < WheelKinematics.ON_JOINT * fastest[span]))}
                going = self.open.pop(wheel, None)
                if going is not None and start == 0:  # the run of the piece before goes on
                    piece = {"t_from": going["t_from"], "t_to": piece["t_to"],
                             "min_joint_speed": min(going["min_joint_speed"], piece["min_joint_speed"]),
                             "icr_on_joint": going["icr_on_joint"] or piece["icr_on_joint"]}
                elif going is not None:
                    self._close(wheel, going)
                if stop == len(t):
                    self.open[wheel] = piece
                else:
                    self._close(wheel, piece)
            if wheel in self.open and not slow[-1]:
                self._close(wheel, self.open.pop(wheel))

    def _close(self, wheel: int, run: dict) -> None:
        self.runs.append({"wheel": wheel + 1, "t_from": run["t_from"], "t_to": run["t_to"],
                          "duration_s": run["t_to"] - run["t_from"], "min_joint_speed": run["min_joint_speed"],
                          "icr_on_joint": run["icr_on_joint"]})

    def intervals(self) -> list[dict]:
        for wheel, run in sorted(self.open.items()):
            self._close(wheel, run)
        self.open.clear()
        if self.clear_first is None:  # no point is clear: the whole series counts
            first, last = self.t_first, self.t_last
        else:
            first, last = self.clear_first, self.clear_last
        found = [run for run in self.runs if run["t_from"] >= first and run["t_to"] <= last]
        return sorted(found, key=lambda near: (near["t_from"], near["wheel"]))

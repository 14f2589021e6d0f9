"""Wheel-level kinematic simulator (target `sim`).

Each control period it takes every wheel's commanded steering rate and driving velocity, clamps
them to the robot's hardware limits, and integrates the full configuration q = (x, y, theta,
beta_1..beta_n): the steering angles by their rates, the base by the rigid-body twist that best
fits the wheels (least squares, as odometry does). Wheel commands that no rigid motion explains
show up as slip, which it reports. It never integrates the controller's reduced model.

Options (all off by default, random ones seeded): first-order steering and drive lag, a command
latency of whole control periods, and Gaussian measurement noise. With any noise on, it measures as the
real robot does: noisy joint states (steering angles, driving velocities) through the wheel odometry
estimator (`swmrctl.estimation`), with any pose noise added on top; without noise it reports the true state.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from swmrctl.estimation import WheelOdometry
from swmrctl.interfaces import Bounds, Measurement, Target, TargetOptionError, WheelCommand
from swmrctl.kinematics import WheelKinematics, integrate_pose


@dataclass(frozen=True)
class SimOptions:
    steer_lag: float = 0.0  # s, time constant of each steering drive (0: ideal)
    drive_lag: float = 0.0  # s, time constant of each driving motor (0: ideal)
    latency_steps: int = 0  # control periods between a command and its effect
    noise_position: float = 0.0  # m, standard deviation of measured x and y
    noise_heading: float = 0.0  # rad, of measured theta
    noise_steering: float = 0.0  # rad, of each measured beta_i
    noise_drive: float = 0.0  # m/s, of each measured driving velocity v_iW
    seed: int = 0
    substeps: int = 0  # integration substeps per period; 0: 1 when ideal, 10 with lag
    # late steps, as a busy computer makes them (tests): every late_every-th command is held late_by s longer
    # than the period before the next measurement (0: none); random ones with late_chance, late_by long each
    late_every: int = 0
    late_by: float = 0.0
    late_chance: float = 0.0

    def checked(self) -> SimOptions:
        """These options, or TargetOptionError for a lag, latency or noise that is not a finite number >= 0, a
        latency beyond MAX_LATENCY or a seed outside 0..MAX_SEED."""
        check_latency_and_seed(self)
        check_non_negative(self, ("steer_lag", "drive_lag", "noise_position", "noise_heading", "noise_steering",
                                  "noise_drive", "latency_steps"))
        return self

    @property
    def ideal(self) -> bool:
        return self.steer_lag == 0 and self.drive_lag == 0

    @property
    def noisy(self) -> bool:
        return any((self.noise_position, self.noise_heading, self.noise_steering, self.noise_drive))


MAX_LATENCY = 1000  # control periods (13 s at 75 Hz): a latency the tracker could not start through
MAX_SEED = 2**64 - 1  # the largest seed the command line takes (numpy takes any integer >= 0)


def _shown(value: int, digits: int) -> str:
    return f"got {value}" if abs(value) < 10**digits else f"got a number of {len(str(abs(value)))} digits"


def check_latency_and_seed(options) -> None:
    """TargetOptionError for a latency outside 0..MAX_LATENCY periods or a seed outside 0..MAX_SEED (a simulator's
    options: `latency_steps`, `seed`); checked before anything else, as a 400-digit number is no float."""
    if not 0 <= options.latency_steps <= MAX_LATENCY:
        raise TargetOptionError("latency_steps", f"must be a whole number of control periods in 0..{MAX_LATENCY}, "
                                f"{_shown(options.latency_steps, 12)}")
    if not 0 <= options.seed <= MAX_SEED:
        raise TargetOptionError("seed", f"must be a whole number in 0..2^64-1, {_shown(options.seed, 20)}")


def check_non_negative(options, names) -> None:
    """TargetOptionError for the first of the fields `names` of `options` that is not a finite number >= 0."""
    for name in names:
        value = getattr(options, name)
        if not np.isfinite(value) or value < 0:
            raise TargetOptionError(name, f"must be a finite number >= 0, got {value}")


class Simulator(Target):
    name = "sim"

    def __init__(self, kinematics: WheelKinematics, bounds: Bounds, period: float, pose, beta,
                 options: SimOptions = SimOptions()):
        self.kinematics = kinematics
        self.period = float(period)
        self.options = options
        self.bounds = bounds  # the drives' own limits: commands beyond them are clipped
        self.pose = np.array(pose, dtype=float)
        self.beta = np.array(beta, dtype=float)
        n = kinematics.n
        self.steer_rate = np.zeros(n)  # actual rates of the drives (differ from commands with lag)
        self.drive_velocity = np.zeros(n)
        self.t = 0.0
        self.slip = 0.0  # largest slip of the last period [m/s]
        self.clamped = False  # whether the last command exceeded a hardware limit
        self._pending = deque([WheelCommand.rest(self.beta)] * options.latency_steps)
        self._rng = np.random.default_rng(options.seed)
        self.substeps = options.substeps or (1 if options.ideal else 10)
        self.odometry = WheelOdometry(kinematics, self.pose) if options.noisy else None
        self.commands = 0  # commands taken
        self._late_rng = np.random.default_rng(options.seed + 1)

    @classmethod
    def for_run(cls, robot, pose, beta, options: SimOptions) -> Simulator:
        return cls(WheelKinematics(robot.positions, robot.caster_offset), robot.bounds, 1.0 / robot.control.rate_hz,
                   pose, beta, options)

    def measure(self) -> Measurement:
        if self.odometry is None:
            return Measurement(self.t, self.pose.copy(), self.beta.copy(), drive=self.drive_velocity.copy())
        o, rng = self.options, self._rng
        n = self.kinematics.n
        steer_angle = self.beta + (rng.normal(0.0, o.noise_steering, n) if o.noise_steering else 0.0)
        drive = self.drive_velocity + (rng.normal(0.0, o.noise_drive, n) if o.noise_drive else 0.0)
        self.odometry.update(self.t, steer_angle, self.steer_rate, drive)
        meas = self.odometry.measurement(self.t)
        if o.noise_position:
            meas.pose[:2] += rng.normal(0.0, o.noise_position, 2)
        if o.noise_heading:
            meas.pose[2] += rng.normal(0.0, o.noise_heading)
        return meas

    def true_pose(self) -> np.ndarray:
        """The base's true pose (x, y, theta), whatever the measurement's noise."""
        return self.pose.copy()

    def _clamp(self, cmd: WheelCommand) -> tuple[np.ndarray, np.ndarray]:
        lo_w, hi_w = self.bounds.steer_velocity
        lo_v, hi_v = self.bounds.drive_velocity
        rate, drive = cmd.steer_rate, cmd.drive_velocity
        r, v = rate.tolist(), drive.tolist()  # a handful of numbers: plain floats are quicker than ufuncs
        rate_out = min(r) < lo_w or max(r) > hi_w
        drive_out = min(v) < lo_v or max(v) > hi_v
        self.clamped = rate_out or drive_out
        return (np.clip(rate, lo_w, hi_w) if rate_out else rate,
                np.clip(drive, lo_v, hi_v) if drive_out else drive)

    def _held(self) -> float:
        """How long the command now taken is held: the period, or longer for a late step."""
        o = self.options
        self.commands += 1
        late = (o.late_every > 0 and self.commands % o.late_every == 0) or (
            o.late_chance > 0 and self._late_rng.random() < o.late_chance)
        return self.period + (o.late_by if late else 0.0)

    def command(self, cmd: WheelCommand) -> None:
        self._pending.append(cmd)
        rate_cmd, drive_cmd = self._clamp(self._pending.popleft())
        held = self._held()
        h = held / self.substeps
        o = self.options
        steer_gain = 1.0 - np.exp(-h / o.steer_lag) if o.steer_lag > 0 else 1.0
        drive_gain = 1.0 - np.exp(-h / o.drive_lag) if o.drive_lag > 0 else 1.0
        slip = 0.0
        for _ in range(self.substeps):
            self.steer_rate += steer_gain * (rate_cmd - self.steer_rate)
            self.drive_velocity += drive_gain * (drive_cmd - self.drive_velocity)
            twist, residual = self.kinematics.fit_twist(self.beta, self.steer_rate, self.drive_velocity)
            slip = max(slip, residual)
            self.pose = integrate_pose(self.pose, twist, h)
            self.beta = self.beta + self.steer_rate * h
        self.slip = slip
        self.t += held

"""What every layer shares: the boundary between the tracker and whatever moves the wheels, the wheel
limits, and the names of the tracker's states.

Imports numpy and the standard library only, so that any module may use it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import Enum

import numpy as np


class State(str, Enum):
    """The tracker's finite state machine (paper Fig. 4), in the order a run visits its states."""

    NOICR = "NoICR"
    READY = "Ready"
    STARTING = "Starting"
    MOVING = "Moving"
    STOPPING = "Stopping"


@dataclass(frozen=True)
class Bounds:
    """Wheel limits as (min, max) pairs: v_iW [m/s], a [m/s^2], omega_i [rad/s]."""

    drive_velocity: tuple[float, float]
    drive_acceleration: tuple[float, float]
    steer_velocity: tuple[float, float]

    def shrunk(self, margin: float) -> Bounds:
        """These bounds with the fraction `margin` of each kept free: every limit scaled by (1 - margin)."""
        keep = 1.0 - margin

        def scaled(pair: tuple[float, float]) -> tuple[float, float]:
            lo, hi = pair
            return keep * lo, keep * hi

        return Bounds(scaled(self.drive_velocity), scaled(self.drive_acceleration), scaled(self.steer_velocity))


@dataclass
class Measurement:
    t: float  # s since the target started
    pose: np.ndarray  # (x, y, theta) of the base
    beta: np.ndarray  # measured steering angles, continuous (unwrapped)
    twist: np.ndarray | None = None  # body twist (v_x, v_y, omega) from wheel odometry, when measured
    drive: np.ndarray | None = None  # measured driving velocity v_iW of every wheel [m/s], when measured (a fault's
    # stop ramps the wheels down from it: swmrctl.tracker.rest)


@dataclass
class WheelCommand:
    """What every wheel is told for one control period (what a real drive gets)."""

    beta: np.ndarray  # steering angle the wheel is at, on its continuous branch [rad]
    steer_rate: np.ndarray  # omega_i [rad/s]
    drive_velocity: np.ndarray  # v_iW, speed of the wheel centre along its rolling direction [m/s]

    @classmethod
    def rest(cls, beta: np.ndarray) -> "WheelCommand":
        """Hold the steering, no driving."""
        n = len(beta)
        return cls(np.array(beta, float), np.zeros(n), np.zeros(n))


class TargetUnavailable(RuntimeError):
    """The target cannot be used (a missing package, a robot that does not answer); nothing was commanded."""

    def __init__(self, message: str, bad_input: bool = False):
        super().__init__(message)
        self.bad_input = bad_input  # the user's input is at fault (exit status 2), not the robot (1)


class TargetOptionError(ValueError):
    """A target's option out of range: `field` of its options class (None: not one field), `problem` what is wrong
    ("must be ..., got ..."); the command line names the flag (hw.targets.target_options)."""

    def __init__(self, field: str | None, problem: str):
        super().__init__(f"{field}: {problem}" if field else problem)
        self.field, self.problem = field, problem


def install_hint(extra: str | None, setup: str | None = None, package: str | None = None) -> str:
    """The command that installs swmrctl's `extra` in its checkout (then `setup`, a step after pip), or the bare
    `package` when no extra has it."""
    if extra is None:
        return f"pip install {package}"
    return f"pip install -e '.[{extra}]'" + (f" && {setup}" if setup else "")


class Target(ABC):
    """What the control loop drives. Besides measure and command, the optional features have defaults here: a
    target overrides those it has."""

    name: str = ""
    realtime: bool = False  # whether the control loop must keep pace with the wall clock
    slip: float = float("nan")  # largest wheel slip of the last period [m/s], when the target measures it
    options = None  # the target's options (a dataclass: hw.targets), recorded in the run's provenance

    @classmethod
    def for_run(cls, robot, pose: np.ndarray, beta: np.ndarray, options) -> Target:
        """The target for a run of `robot` (a RobotConfig) from `pose` with the steering `beta` (a robot: where
        its odometry starts; its wheels are as they are), with its options (hw.targets: the options class)."""
        raise NotImplementedError(f"{cls.__name__} is not made from a robot file (hw.targets lists those that are)")

    @abstractmethod
    def measure(self) -> Measurement: ...

    @abstractmethod
    def command(self, cmd: WheelCommand) -> None:
        """Apply cmd for one control period (the simulator integrates; a robot publishes)."""

    def counters(self) -> dict:
        """What the target counted during the run (e.g. rejected joint-state stamps), for the run's summary."""
        return {}

    def bring_to_rest(self, beta: np.ndarray) -> None:
        """Zero drive velocity, hold the steering: the safe state after any failure."""
        self.command(WheelCommand.rest(beta))

    def true_pose(self) -> np.ndarray | None:
        """The base's true pose (x, y, theta) when the target knows it (a simulator); None: it does not."""
        return None

    def physics_summary(self) -> dict | None:
        """A physics simulator's own figures for the run's summary (`physics`: steps per period, speed factors);
        None for the others."""
        return None

    def describe(self, meas: Measurement, cmd: WheelCommand, state: str) -> str:
        """A dry run's report: the measured steering and the command that would be sent, wheel by wheel."""
        lines = [f"dry run on target {self.name or type(self).__name__}; tracker state {state}.",
                 f"{'wheel':>5}  {'measured beta':>13}  {'steer rate':>10}  {'drive velocity':>14}"]
        for i, beta in enumerate(meas.beta):
            lines.append(f"{i + 1:>5}  {beta:>13.4f}  {cmd.steer_rate[i]:>10.4f}  {cmd.drive_velocity[i]:>14.4f}")
        lines.append("angles in rad, rates in rad/s, velocities in m/s; nothing was sent.")
        return "\n".join(lines)

    def close(self) -> None:
        """Release resources."""

"""The boundary between the tracker and whatever moves the wheels."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass
class Measurement:
    t: float  # s since the target started
    pose: np.ndarray  # (x, y, theta) of the base
    beta: np.ndarray  # measured steering angles, continuous (unwrapped)
    twist: np.ndarray | None = None  # body twist (v_x, v_y, omega) from wheel odometry, when measured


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


class Target(ABC):
    name: str = ""
    realtime: bool = False  # whether the control loop must keep pace with the wall clock

    @abstractmethod
    def measure(self) -> Measurement: ...

    @abstractmethod
    def command(self, cmd: WheelCommand) -> None:
        """Apply cmd for one control period (the simulator integrates; a robot publishes)."""

    def bring_to_rest(self, beta: np.ndarray) -> None:
        """Zero drive velocity, hold the steering: the safe state after any failure."""
        self.command(WheelCommand.rest(beta))

    def close(self) -> None:
        """Release resources."""

"""What asks a ROS 2 target to stop from outside the control loop: the robot's emergency stop (its topic silent
for `hardware.emergency_stop_timeout` is a stop too), and SIGINT, SIGTERM or SIGHUP (one while the robot is
brought to rest is ignored, so that the rest commands go out); and how it stops (RestRamp)."""

from __future__ import annotations

import signal
import threading
import time

import numpy as np

from swmrctl.interfaces import WheelCommand

# What stops a run like Ctrl-C: the terminal closing (SIGHUP) and a service manager (SIGTERM) too.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class EmergencyStop(RuntimeError):
    """The robot's emergency stop is not free."""


class EmergencyStopSilence:
    """When the e-stop topic was last heard, against `timeout` [s]."""

    def __init__(self, timeout: float):
        self.emergency_stop_timeout = timeout
        self._emergency_at: float | None = None  # monotonic time of its last message

    def heard(self) -> None:
        """The e-stop topic was heard (any state): it is not silent."""
        self._emergency_at = time.monotonic()

    def reason(self, topic: str | None) -> str | None:
        """A silent e-stop topic (once heard) is an e-stop: why, or None (also without an e-stop topic)."""
        if topic is None or self._emergency_at is None:
            return None
        age = time.monotonic() - self._emergency_at
        if age > self.emergency_stop_timeout:
            return (f"no emergency stop state on {topic} for {age:.2f} s (hardware."
                    f"emergency_stop_timeout {self.emergency_stop_timeout:g} s): a silent emergency stop is a stop")
        return None


class StopSignals:
    """While installed, the first of STOP_SIGNALS raises KeyboardInterrupt (the signal's name) in the main
    thread, which the control loop treats as Ctrl-C: stop the wheels, then end the run (exit 1)."""

    def __init__(self):
        self.signalled: str | None = None  # the first stop signal received, by name
        self._previous_handlers: dict[int, object] = {}

    def install(self) -> None:
        """Handle the stop signals (only possible in the main thread; elsewhere nothing changes)."""
        if threading.current_thread() is threading.main_thread():
            self._previous_handlers = {s: signal.signal(s, self._on_stop_signal) for s in STOP_SIGNALS}

    def _on_stop_signal(self, signum, frame) -> None:
        if self.signalled is None:
            self.signalled = signal.Signals(signum).name
            raise KeyboardInterrupt(self.signalled)
        # A second signal while the first one brings the robot to rest: let the rest command go out.

    def stopping(self) -> None:
        """The robot is being brought to rest: from now on a stop signal is ignored, so that the rest commands go
        out (as after a first one)."""
        if self.signalled is None:
            self.signalled = "stopping"

    def restore(self) -> None:
        """Give the stop signals back to the handlers they had before install."""
        for signum, handler in self._previous_handlers.items():
            signal.signal(signum, handler)
        self._previous_handlers = {}


class RestRamp:
    """The commands that bring the wheels to rest after a failure, from what they measurably do: every drive from
    its measured velocity `drive_velocity` [m/s] (within the drive limit `limit`) down to zero at `deceleration`
    [m/s^2], on the time that really passed since `start` (monotonic, s), the steering held at `beta`."""

    def __init__(self, beta, drive_velocity, deceleration: float, limit: float, start: float):
        self.beta = np.array(beta, float)
        self.v0 = np.clip(np.asarray(drive_velocity, float), -limit, limit)
        self.deceleration = deceleration
        self.start = start

    @property
    def duration(self) -> float:
        """How long after `start` the last drive reaches zero [s]."""
        return float(np.max(np.abs(self.v0))) / self.deceleration

    def command(self, now: float, period: float) -> WheelCommand:
        """The command for the period from `now` on: the drive velocities the ramp reaches at its end."""
        speed = np.maximum(np.abs(self.v0) - self.deceleration * (now - self.start + period), 0.0)
        return WheelCommand(self.beta.copy(), np.zeros(self.beta.size), np.sign(self.v0) * speed)

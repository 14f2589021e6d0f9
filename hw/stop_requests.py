"""What asks a ROS 2 target to stop from outside the control loop: the robot's emergency stop (its topic silent
for `hardware.emergency_stop_timeout` is a stop too), and SIGINT, SIGTERM or SIGHUP (a second one while the
robot is brought to rest is ignored, so that the rest command goes out)."""

from __future__ import annotations

import signal
import threading
import time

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

    def restore(self) -> None:
        """Give the stop signals back to the handlers they had before install."""
        for signum, handler in self._previous_handlers.items():
            signal.signal(signum, handler)
        self._previous_handlers = {}

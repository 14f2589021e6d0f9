"""The watchdog on swmrctl's own control loop, for a ROS 2 target: a control step much later than its period
means the loop stalled (SIGSTOP, swapping, a starved CPU). On a robot whose driver zeroed the drives meanwhile,
the next command would jump from standstill: the target raises ControlLoopStalled instead, which brings the
robot to rest and ends the run. It counts the steps that missed their period (for the run's summary: a loaded
machine shows there, before it shows as a stall)."""

from __future__ import annotations

import time


class ControlLoopStalled(RuntimeError):
    """A control step came much later than its period: swmrctl itself was paused or starved."""


class LoopWatch:
    """The times of the control steps' measurements and commands, against `period` + `control_overrun` [s]."""

    LATE = 1.5  # a step measured more than this many periods after the one before missed its period

    def __init__(self, period: float, control_overrun: float):
        self.period = period
        self.control_overrun = control_overrun
        self._last_measure: float | None = None  # monotonic time of the last control step's measure
        self._commanded = False  # a command has been published
        self._step_measured = False  # measured since the last command: the next command is a control step's
        self._first_measure: float | None = None
        self.steps = 0  # control steps measured
        self.late_steps = 0  # of them, measured more than LATE periods after the one before
        self.interval_max = 0.0  # s, the longest time between two steps' measurements

    def measured(self) -> bool:
        """A control step measures now: raise ControlLoopStalled if it comes too late after the last one.
        True at the first step."""
        now = time.monotonic()
        last, self._last_measure = self._last_measure, now
        self.steps += 1
        if last is None:
            self._first_measure = now
        else:
            self.interval_max = max(self.interval_max, now - last)
            self.late_steps += now - last > self.LATE * self.period
        if last is not None and now - last - self.period > self.control_overrun:
            raise ControlLoopStalled(
                f"the control loop stalled: {now - last:.3f} s between two steps of {self.period:.4f} s "
                f"(more than hardware.control_overrun {self.control_overrun:g} s late)")
        self._step_measured = True
        return last is None

    def check_receiving(self) -> None:
        """A watchdog on the joint states tripped during a step's measurement: raise ControlLoopStalled instead if
        the loop stalled since the step began. The samples that came meanwhile are still in the reader's queue
        (its thread stopped with the loop), so the newest one taken is as old as the stall: the joint-state
        watchdog would blame the robot for a pause of swmrctl's own."""
        self._check_since_measure("while a step took in the joint states")

    def check_command(self) -> None:
        """Before a command goes out: raise ControlLoopStalled if it comes too late after its step's measurement."""
        if self._commanded and self._step_measured:
            # A stall between this step's measurement and its command (SIGSTOP mid-step) would otherwise send
            # a command made for a robot that has since stopped: the loop's check at the next step is too late.
            # (Not at the first command: the first control step may do one-off work, and nothing moves yet.)
            self._check_since_measure("between a step's measurement and its command")

    def _check_since_measure(self, where: str) -> None:
        if self._last_measure is not None:
            late = time.monotonic() - self._last_measure
            if late > self.control_overrun:
                raise ControlLoopStalled(
                    f"the control loop stalled: {late:.3f} s {where} "
                    f"(more than hardware.control_overrun {self.control_overrun:g} s late)")

    def counters(self) -> dict:
        """For the run's summary: the steps, those that missed their period, the longest interval between two, and
        how far the last step was behind the period's grid from the first (the run's time lost to late steps)."""
        behind = 0.0 if self.steps < 2 else self._last_measure - self._first_measure - (self.steps - 1) * self.period
        return {"steps": self.steps, "late_steps": self.late_steps, "interval_max_s": self.interval_max,
                "behind_s": behind}

    def commanded(self, sent: bool) -> None:
        """A step's command is done (`sent`: published): the check is the step's, once."""
        if sent:
            self._commanded = True
        self._step_measured = False

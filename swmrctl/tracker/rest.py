"""Faults and the stop that follows them: the wheels ramped down from what they measurably do.

A *fault* is anything after which the tracker's own model of the base can no longer be trusted to stop it:

- a measurement that is not finite (pose, steering, measured drive velocities), or of the wrong size;
- an estimated twist (v_1S, omega at the measured steering) that would drive a wheel faster than
  ESTIMATE_FACTOR times its drive limit: the wheels cannot produce it, so the estimate is wrong;
- a command that is not finite or asks a wheel for more than COMMAND_FACTOR times its drive-velocity or
  steering-rate limit (the clamp is for the margin, not for nonsense), or a reference or input that is not
  finite;
- the NMPC having no plan left, and any failure of the loop around the tracker (a watchdog, an e-stop, an
  interrupt, a log that cannot be written: swmrctl.run).

After a fault the tracker is in Stopping with a `RestRamp`: the steering held where it was last measured, every
wheel's drive commanded from its measured driving velocity (the measurement's `drive`; where the target does not
measure it, the last command sent, which was within the limits) down to zero, all wheels scaled alike (a
rigid motion stays one) and the fastest decelerating at the drive acceleration bound (shrunk by the bound
margin). Nothing of it comes from the estimate. It takes at most v_max / a_max; the run is over once every
measured drive is below stop_speed, or REST_WAIT after the ramp reached zero (then the wheels did not follow).
"""

from __future__ import annotations

import math

import numpy as np

from ..interfaces import Bounds, Measurement, WheelCommand

COMMAND_FACTOR = 3.0  # a command beyond this times a wheel's limit is a fault, not clamped and sent
ESTIMATE_FACTOR = 1.5  # an estimated twist whose wheels drive beyond this times the drive limit is a fault
REST_WAIT = 1.0  # s after the ramp reached zero: the run ends even if a measured drive still moves
FAULT = "fault"  # Moving ended by a fault (summary's moving_ended_by)


def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


def measurement_fault(meas: Measurement, n: int) -> str | None:
    """Why the measurement cannot be used (None: it can)."""
    for name, values, size in (("pose", meas.pose, 3), ("steering", meas.beta, n), ("drive velocity", meas.drive, n)):
        if values is None and name == "drive velocity":
            continue
        values = np.asarray(values, dtype=float).ravel()
        if len(values) != size:
            return f"the measured {name} has {len(values)} values, not {size}"
        if not _finite(values.tolist()):
            return f"the measured {name} is not finite ({np.array2string(values, precision=4)})"
    if not math.isfinite(meas.t):
        return f"the measurement's time is not finite ({meas.t})"
    return None


def command_fault(cmd: WheelCommand, u: np.ndarray, ref_pose: np.ndarray, bounds: Bounds) -> str | None:
    """Why the tracker's command must not be sent (None: it may be, clamped to the limits)."""
    for name, values in (("reference pose", ref_pose), ("input u", u), ("steering command", cmd.beta)):
        if not _finite(np.asarray(values, dtype=float).ravel().tolist()):
            return f"the {name} is not finite"
    for name, values, (lo, hi), unit in (("driving velocity", cmd.drive_velocity, bounds.drive_velocity, "m/s"),
                                         ("steering rate", cmd.steer_rate, bounds.steer_velocity, "rad/s")):
        values = values.tolist()
        if not _finite(values):
            return f"the commanded {name} is not finite"
        for i, v in enumerate(values):
            if v > COMMAND_FACTOR * hi or v < COMMAND_FACTOR * lo:
                return (f"wheel {i + 1} was commanded a {name} of {v:.4g} {unit}, more than {COMMAND_FACTOR:g} times "
                        f"its limit [{lo:g}, {hi:g}]")
    return None


def estimate_fault(fastest_drive: float, drive_limit: float) -> str | None:
    """Why the estimated twist, whose fastest wheel drives at `fastest_drive`, cannot be the base's."""
    if not math.isfinite(fastest_drive):
        return "the estimated twist is not finite"
    if fastest_drive > ESTIMATE_FACTOR * drive_limit:
        return (f"the estimated twist drives a wheel at {fastest_drive:.4g} m/s, more than {ESTIMATE_FACTOR:g} times "
                f"the drive limit {drive_limit:g} m/s: the wheels cannot produce it")
    return None


class RestRamp:
    """Every wheel's drive from `drive` [m/s] down to zero, scaled alike, the fastest decelerating at
    `deceleration` [m/s^2]; the steering held at `beta`."""

    def __init__(self, beta: np.ndarray, drive: np.ndarray, deceleration: float, period: float, peak: float = 0.0):
        """peak: a speed that decelerates with the drives and must not decelerate faster either (v_1S)."""
        self.beta = np.array(beta, dtype=float)
        self.start = np.array(drive, dtype=float)
        self.peak = max(float(np.max(np.abs(self.start))) if len(self.start) else 0.0, abs(peak))
        self.deceleration, self.period = deceleration, period
        self.steps = 0  # commands given
        self.zero_steps = 0  # commands given with every drive at zero

    def scale(self, steps: int) -> float:
        """The fraction of the starting drive velocities commanded at the `steps`-th command."""
        if self.peak <= 0.0:
            return 0.0
        return max(0.0, 1.0 - steps * self.period * self.deceleration / self.peak)

    def command(self) -> WheelCommand:
        self.steps += 1
        scale = self.scale(self.steps)
        if scale == 0.0:
            self.zero_steps += 1
        return WheelCommand(self.beta.copy(), np.zeros(len(self.beta)), scale * self.start)

    def duration(self) -> float:
        """s from the first command to the first at zero."""
        return self.peak / self.deceleration if self.peak > 0 else 0.0

    def over(self, meas_drive: np.ndarray | None, stop_speed: float) -> bool:
        """The ramp has reached zero and the wheels are measured at rest (or REST_WAIT has passed since)."""
        if self.zero_steps == 0:
            return False
        if meas_drive is not None and len(meas_drive) == len(self.start) and _finite(np.ravel(meas_drive).tolist()):
            if float(np.max(np.abs(meas_drive))) < stop_speed:
                return True
        elif self.zero_steps >= 2:  # unmeasured: the zero command has held for a period
            return True
        return self.zero_steps * self.period >= REST_WAIT

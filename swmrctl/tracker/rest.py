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

from ..interfaces import Bounds, Measurement, State, WheelCommand
from ..kinematics import WheelKinematics
from .fsm import Step, StepInfo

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


class FaultStop:
    """A run's fault and the stop after it (Tracker.fail): why, the ramp that brings the wheels to rest, the body
    twist it starts from, what it starts from when the fault's measurement is unusable (the last usable
    measurement's steering, the last command's drive velocities within the limits), the events for its next step."""

    def __init__(self, kinematics: WheelKinematics, bounds: Bounds, deceleration: float, period: float):
        self.kinematics, self.bounds, self.deceleration, self.period = kinematics, bounds, deceleration, period
        self.why: str | None = None
        self.ramp: RestRamp | None = None
        self.twist: np.ndarray | None = None  # the body twist the ramp starts from
        self.last_beta: np.ndarray | None = None  # the steering of the last usable measurement
        self.last_drive: np.ndarray | None = None  # the drive velocities last commanded, within the limits
        self.events: list[str] = []  # for the ramp's next step

    def commanded(self, meas: Measurement, cmd: WheelCommand) -> None:
        """A step's command passed every check and is sent: what a later ramp starts from."""
        self.last_beta = meas.beta.copy()
        lo, hi = self.bounds.drive_velocity
        self.last_drive = np.clip(cmd.drive_velocity, lo, hi)

    def estimated(self, fastest_drive: float) -> str | None:
        """Why the estimated twist, whose fastest wheel drives at `fastest_drive`, cannot be the base's (estimate_fault
        against the drive-velocity bound)."""
        lo, hi = self.bounds.drive_velocity
        return estimate_fault(fastest_drive, max(-lo, hi))

    def begin(self, why: str, meas: Measurement | None) -> bool:
        """The ramp from `meas`'s measured drive velocities (the last command's where it measures none or is
        unusable), the steering held as last measured; False (the fault recorded, the ramp kept) while ramping."""
        if self.ramp is not None:
            self.events.append(f"fault while stopping: {why}")
            return False
        n = self.kinematics.n
        usable = meas is not None and measurement_fault(meas, n) is None
        beta = meas.beta if usable else self.last_beta
        if beta is None:
            beta = np.zeros(n) if meas is None or len(meas.beta) != n else np.nan_to_num(meas.beta)
        drive = meas.drive if usable and meas.drive is not None else self.last_drive
        if drive is None:
            drive = np.zeros(n)
        lo, hi = self.bounds.drive_velocity
        drive = np.clip(drive, lo, hi)
        self.twist = self.kinematics.fit_twist(beta, np.zeros(n), drive)[0]
        v1 = self.kinematics.v1s(self.twist, float(beta[0]))
        self.ramp = RestRamp(beta, drive, self.deceleration, self.period, peak=v1 if math.isfinite(v1) else 0.0)
        self.why = why
        self.events.append(f"fault: {why}; the wheels are brought to rest from their measured speeds "
                           f"within {self.ramp.duration():.2f} s")
        return True


def ramp_step(tr, meas: Measurement, step: Step | None = None) -> tuple[WheelCommand, StepInfo]:
    """A step of the tracker's fault ramp (the measurement used for the pose and the rest test where usable; `step`:
    the FSM's step whose rule began it)."""
    faults, kin = tr.faults, tr.kinematics
    ramp = faults.ramp
    usable = measurement_fault(meas, tr.n) is None
    events, rules = (step.events, step.rules) if step is not None else ([], [])
    events.extend(faults.events)
    faults.events = []
    pose = meas.pose if usable else np.full(3, np.nan)
    ref_pose = tr.ref.sample(tr.reference_time(meas.t if math.isfinite(meas.t) else 0.0))[0]
    if ramp.over(meas.drive if usable else None, tr.ctl.stop_speed):  # at rest: Ready, as the rule at_rest
        rules.append("at_rest")
        events.append("at rest")
        tr.finish(meas, pose)  # as the rule at_rest's action, with the pose usable or nan
        tr.state = State.READY
        chi = np.array([pose[0], pose[1], pose[2], ramp.beta[0], 0.0, 0.0])
        info = StepInfo(State.READY, chi, np.zeros(3), np.zeros(tr.n), ref_pose, kin.curvature(ramp.beta),
                        events=events, rules=rules)
        return WheelCommand.rest(ramp.beta), info
    cmd = ramp.command()
    # the ramp's twist: its start's (FaultStop.begin), scaled (the steering held: v_1S and omega scale with the drives)
    twist = ramp.scale(ramp.steps) * faults.twist
    rate = (ramp.scale(ramp.steps) - ramp.scale(ramp.steps - 1)) / tr.period
    est = tr.estimate
    est.take(kin.v1s(twist, float(ramp.beta[0])), float(twist[2]))
    start_v = kin.v1s(faults.twist, float(ramp.beta[0]))
    u = np.array([rate * start_v, rate * float(faults.twist[2]), 0.0])
    chi = np.array([pose[0], pose[1], pose[2], ramp.beta[0], est.v, est.omega])
    speed = kin.drive_velocities(twist, ramp.beta)[1]
    info = StepInfo(State.STOPPING, chi, u, speed, ref_pose, kin.curvature(ramp.beta), events=events, rules=rules)
    return cmd, info

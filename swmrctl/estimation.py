"""State estimation from the wheels' joint states, as on a real robot: no sensor sees the base's pose.

The steering angles are the measured steering joints, unwrapped onto a continuous branch (drivers report
them modulo one revolution). The pose is wheel odometry: the rigid-body twist that best fits the measured
steering rates and driving velocities (least squares, `WheelKinematics.fit_twist`), integrated on SE(2) from
the pose the robot started at. The tracker then corrects its v_1S/omega integrator by that twist.

A ROS target first passes every joint state's stamp through StampCheck: a stamp that the clock does not bear
out is rejected and counted, never integrated.

Used by the MPO-700 driver, and by the simulator when its measurement noise is on, so that simulation
exercises the same estimator.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from .interfaces import Measurement
from .kinematics import WheelKinematics, integrate_pose, wrap_angle


class WheelOdometry:
    """Pose, steering angles and body twist of the base from a stream of joint states."""

    def __init__(self, kinematics: WheelKinematics, pose):
        self.kinematics = kinematics
        self.pose = np.array(pose, dtype=float)
        self.beta: np.ndarray | None = None  # continuous steering angles of the last joint state
        self.twist = np.zeros(3)
        self.slip = 0.0  # residual of the last least-squares fit [m/s]
        self.stamp: float | None = None  # time of the last joint state [s]
        self.drive: np.ndarray | None = None  # driving velocities v_iW of the last joint state [m/s]

    def update(self, stamp: float, steer_angle, steer_rate, drive_velocity) -> None:
        """Take one joint state: steering angles beta_i [rad] (any branch), their rates omega_i [rad/s],
        driving velocities v_iW [m/s], measured at `stamp` [s]."""
        angle = np.asarray(steer_angle, dtype=float)
        if self.beta is None:
            beta = angle.copy()
            mid = beta
        else:
            beta = self.beta + wrap_angle(angle - self.beta)
            # Drive velocities are encoder differences over the last interval: fit them at its midpoint.
            mid = 0.5 * (self.beta + beta)
        twist, self.slip = self.kinematics.fit_twist(mid, steer_rate, drive_velocity)
        if self.stamp is not None and stamp > self.stamp:
            self.pose = integrate_pose(self.pose, twist, stamp - self.stamp)
        self.beta, self.twist, self.stamp = beta, twist, stamp
        self.drive = np.array(drive_velocity, dtype=float)

    def measurement(self, t: float) -> Measurement:
        """What the tracker sees at time t (needs at least one joint state)."""
        if self.beta is None:
            raise RuntimeError("no joint state yet")
        return Measurement(t, self.pose.copy(), self.beta.copy(), self.twist.copy(), self.drive.copy())


class OdometryUntrusted(RuntimeError):
    """The joint states' stamps no longer date the wheel readings: too many were rejected, or there is a gap."""


class StampCheck:
    """Which joint states the odometry may integrate: their header stamps are checked against the clock they were
    taken by (ROS time: this computer's system clock, in s).

    A stamp is rejected (counted, and the joint state left out of the odometry) when it is zero or not finite,
    more than `tolerance` ahead of the clock, more than `max_interval + tolerance` behind it (a clock step, a
    second publisher, a replayed bag; a joint state taken with a newer one waited in the reader while a control
    step came late, and may be older by the time since the last accepted one), not later than the last accepted one (out of
    order, repeated), or when it
    is later than the last accepted one by more than the time between their arrivals plus `tolerance` (a step
    the control clock does not bear out). `accept` raises OdometryUntrusted when more than `limit` stamps were
    rejected within `window` s, or when two accepted stamps are more than `max_interval` apart (a gap the
    odometry cannot integrate across)."""

    def __init__(self, tolerance: float, max_interval: float, limit: int, window: float):
        self.tolerance, self.max_interval, self.limit, self.window = tolerance, max_interval, limit, window
        self.accepted = 0
        self.rejected = 0
        self.reasons: dict[str, int] = {}  # rejections by reason
        self.stamp: float | None = None  # of the last accepted joint state
        self.clock: float | None = None  # the clock when it was taken
        self._recent: deque[float] = deque()  # clock times of the rejections within the window
        self._resumed = False  # the next interval may be of any length

    def resume(self) -> None:
        """Let the next accepted stamp be any time after the last one (the odometry was not in use meanwhile)."""
        self._resumed = True

    def problem(self, stamp: float, clock: float, queued: bool = False) -> str | None:
        """Why a joint state stamped `stamp` and taken at `clock` may not be integrated, or None; `queued`: a newer
        one was taken with it (its age is the late step's, not the robot's)."""
        tol = self.tolerance
        if not math.isfinite(stamp) or stamp <= 0.0:
            return "zero"
        if stamp - clock > tol:
            return "ahead of the clock"
        # A queued joint state may be older by the time since the last one was accepted (the step's lateness).
        late = clock - self.clock if queued and self.clock is not None else 0.0
        if clock - stamp > self.max_interval + tol + late:
            return "behind the clock"
        if self.stamp is not None:
            if stamp <= self.stamp:
                return "out of order"
            if stamp - self.stamp > (clock - self.clock) + tol and not self._resumed:
                return "interval longer than its arrival interval"
        return None

    def accept(self, stamp: float, clock: float, queued: bool = False) -> bool:
        """Whether the odometry may integrate a joint state stamped `stamp` [s], taken when the clock read `clock`
        (`queued`: with a newer one)."""
        reason = self.problem(stamp, clock, queued)
        if reason is None:
            if self.stamp is not None and stamp - self.stamp > self.max_interval and not self._resumed:
                raise OdometryUntrusted(
                    f"the joint states' stamps jump {stamp - self.stamp:.3f} s (more than {self.max_interval:g} s): "
                    "the odometry has a gap")
            # a queued one keeps the clock of the last taken before it: its batch shares one lateness
            keep = queued and self.clock is not None
            self.stamp, self.clock, self._resumed = stamp, self.clock if keep else clock, False
            self.accepted += 1
            return True
        self.rejected += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1
        self._recent.append(clock)
        while self._recent and self._recent[0] < clock - self.window:
            self._recent.popleft()
        if len(self._recent) > self.limit:
            raise OdometryUntrusted(
                f"{len(self._recent)} joint states' stamps rejected within {self.window:g} s (more than {self.limit}; "
                f"the last {stamp - clock:+.3f} s off the clock: {reason}): the odometry cannot be trusted")
        return False

    def counters(self) -> dict:
        """For the run's summary."""
        return {"accepted_stamps": self.accepted, "rejected_stamps": self.rejected,
                "rejected_by_reason": dict(sorted(self.reasons.items()))}

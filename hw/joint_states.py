"""A ROS 2 target's joint states in: matched to the robot file's joints by name, their stamps checked
(swmrctl.estimation.StampCheck), integrated into the wheel odometry, and watched.

The watchdogs (README, "Safety") raise JointStatesLost: no joint state received for
`hardware.joint_state_timeout`, or the newest stamped longer ago than that plus `clock_tolerance`; joint states
that do not change for `frozen_joint_state_timeout` while they report a wheel moving or the commands would have
moved one; a joint state without a finite value for a joint the odometry uses. Joint states that do not name
the robot file's joints raise UnknownJoints (the robot file does not describe this robot).
"""

from __future__ import annotations

import time

import numpy as np

from swmrctl.config import HardwareConfig
from swmrctl.estimation import StampCheck, WheelOdometry
from swmrctl.interfaces import WheelCommand

from .joint_map import JointMap
from .ros_types import JointState, Time

# Wheel speeds, commanded or reported, that change the joint states measurably within frozen_joint_state_timeout.
MOVING_DRIVE = 0.02  # m/s
MOVING_STEER = 0.1  # rad/s


class JointStatesLost(RuntimeError):
    """The robot's joint states stopped arriving, went stale, froze, or carry values that are not finite."""


class UnknownJoints(JointStatesLost):
    """The joint states do not name the robot file's joints (the robot file does not describe this robot)."""


class JointStateIntake:
    """The joint states on `topic` (a DDS topic name, for messages) as they come in, and their watchdogs."""

    def __init__(self, hw: HardwareConfig, joints: JointMap, topic: str, odometry: WheelOdometry, period: float):
        self.joints = joints
        self.topic = topic
        self.odometry = odometry
        self.period = period
        self.joint_state_timeout = hw.joint_state_timeout
        self.clock_tolerance = hw.clock_tolerance
        self.frozen_timeout = hw.frozen_joint_state_timeout
        # Joint states are integrated only with stamps the clock bears out, at most a timeout apart.
        self.stamps = StampCheck(hw.clock_tolerance, hw.joint_state_timeout, hw.rejected_stamp_limit,
                                 hw.stamp_window)
        self.slip = float("nan")
        self.rolling_angle = np.zeros(joints.n)  # last measured wheel angles [rad]
        self._index: tuple[tuple[str, ...], np.ndarray] | None = None  # joint name order -> our joints' indices
        self.received_at: float | None = None  # monotonic time of the last joint state (after a first accepted)
        self.stamp = Time()  # its stamp, for the odometry out
        # The newest joint state taken (its stamp accepted or not): stamp [s], steering [rad], drive velocities [m/s].
        self.latest: tuple[float, np.ndarray, np.ndarray] | None = None
        self._joint_values: tuple | None = None  # the last joint state's positions and velocities
        self._changed_at = 0.0  # monotonic time they last changed
        self._reported_motion = False  # whether the last joint state has a wheel moving
        # Since the joint values last changed: how far the commands would have moved a joint, in s at the speeds
        # MOVING_DRIVE, MOVING_STEER, and the monotonic time of the first command that moves one at all. A command
        # counts for the time that really passed until the next one (at most a period plus control_overrun).
        self._commanded_travel = 0.0
        self._commanded_since: float | None = None
        self._command: tuple[float, float] = (0.0, 0.0)  # the last command's speed (as travel) and monotonic time
        self._command_lasts = period + hw.control_overrun

    def _joint_indices(self, names: list[str]) -> np.ndarray:
        key = tuple(names)
        if self._index is None or self._index[0] != key:
            absent = self.joints.absent(names)
            if absent:
                raise UnknownJoints(
                    f"the joint states on {self.topic} lack the joints {', '.join(absent)} "
                    f"named in the robot file's hardware.wheels (they have: {', '.join(names)})")
            self._index = (key, self.joints.indices(names))
        return self._index[1]

    def _values(self, msg: JointState) -> tuple[np.ndarray, np.ndarray]:
        """Our joints' positions and velocities in a joint state, in the order of the joint map; JointStatesLost
        if one the odometry uses is missing or not finite."""
        k = self._joint_indices(msg.name)
        if max(k) >= min(len(msg.position), len(msg.velocity)):
            raise JointStatesLost(f"a joint state on {self.topic} lacks positions or velocities")
        position, velocity = np.asarray(msg.position, float)[k], np.asarray(msg.velocity, float)[k]
        # Steering positions and all velocities feed the odometry (a drive joint's position is not needed).
        unknown = [name for name, ok in zip(self.joints.names, np.isfinite(velocity)) if not ok]
        unknown += [name for name, ok in zip(self.joints.steer_joints, np.isfinite(position[1::2])) if not ok]
        if unknown:
            raise JointStatesLost(f"a joint state on {self.topic} has no finite position or "
                                  f"velocity for {', '.join(unknown)}")
        return position, velocity

    def take(self, msg: JointState, queued: bool = False) -> None:
        """Take one joint state: checked, and integrated into the odometry if its stamp is accepted (`queued`: a
        newer one was taken with it, StampCheck)."""
        position, velocity = self._values(msg)
        received, clock = time.monotonic(), time.time()
        wheels = self.joints.to_wheels(position, velocity)
        stamp = msg.header.stamp.seconds()
        self.latest = (stamp, wheels.beta, wheels.drive_velocity)
        if self.received_at is not None:
            self.received_at = received  # the joint states arrive (whether their stamps are accepted or not)
        # Integrate with the driver's stamps (they date the encoder readings), if the clock bears them out.
        if not self.stamps.accept(stamp, clock, queued):
            return
        # The drive joints' positions are not used but sent back (the driver ignores them): never a NaN.
        self.rolling_angle = np.nan_to_num(wheels.rolling_angle)
        self.odometry.update(stamp, wheels.beta, wheels.steer_rate, wheels.drive_velocity)
        self.slip = self.odometry.slip
        self.received_at = received
        self.stamp = msg.header.stamp
        values = (position.tobytes(), velocity.tobytes())
        if values != self._joint_values:
            self._joint_values, self._changed_at = values, received
            self._commanded_travel, self._commanded_since = 0.0, None
            self._command = (self._command[0], received)  # counted from the change on
        self._reported_motion = bool(np.any(np.abs(wheels.drive_velocity) >= MOVING_DRIVE)
                                     or np.any(np.abs(wheels.steer_rate) >= MOVING_STEER))

    def commanded(self, cmd: WheelCommand) -> None:
        """A command for one period (sent, or in a dry run not): how far it would move the joints."""
        now = time.monotonic()
        self._commanded_travel = self._travel(now)
        speed = max(float(np.max(np.abs(cmd.drive_velocity))) / MOVING_DRIVE,
                    float(np.max(np.abs(cmd.steer_rate))) / MOVING_STEER)
        self._command = (speed, now)
        if speed > 0.0 and self._commanded_since is None:
            self._commanded_since = now

    def _travel(self, now: float) -> float:
        """How far the commands would have moved a joint by `now` (as _commanded_travel), the last one included."""
        speed, at = self._command
        return self._commanded_travel + speed * min(max(now - at, 0.0), self._command_lasts)

    def check(self) -> None:
        """Raise JointStatesLost if the joint states stopped, went stale or froze (after a first one)."""
        now = time.monotonic()
        topic = self.topic
        age = now - self.received_at
        if age > self.joint_state_timeout:
            raise JointStatesLost(
                f"no joint state on {topic} for {age:.2f} s "
                f"(hardware.joint_state_timeout {self.joint_state_timeout:g} s)")
        sent = time.time() - self.stamps.stamp
        if sent > self.joint_state_timeout + self.clock_tolerance:
            raise JointStatesLost(
                f"the newest joint state on {topic} was stamped {sent:.2f} s ago (hardware.joint_state_timeout "
                f"{self.joint_state_timeout:g} s + clock_tolerance {self.clock_tolerance:g} s)")
        # Frozen: unchanged for the timeout while they report a wheel moving, or while the commands would have
        # moved one as far as the threshold speeds do in the timeout.
        frozen = now - self._changed_at
        told = self._commanded_since is not None and self._travel(now) >= self.frozen_timeout
        if frozen > self.frozen_timeout and (self._reported_motion or told):
            frozen = frozen if self._reported_motion else min(frozen, now - self._commanded_since)
            if frozen > self.frozen_timeout:
                raise JointStatesLost(
                    f"the joint states on {topic} have not changed for {frozen:.2f} s while the wheels move or are "
                    f"told to (hardware.frozen_joint_state_timeout {self.frozen_timeout:g} s): a stale publisher?")

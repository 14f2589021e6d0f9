"""The robot as `swmrctl serve` (and `track`, for its streams and bag) drives it, and what serve needs of the robot
file: ServedTarget (the target; the odometry published for a simulator; the pose in the map frame through
map -> odom while a map path is followed; every measurement into the bag), Settings."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..interfaces import Measurement, Target, WheelCommand

SIM_EPOCH = 1_000_000_000.0  # s: a simulator's time 0 in the stamps it publishes and records (2001-09-09)


class MapTransformLost(RuntimeError):
    """A path in the map frame is followed and no map -> odom transform came for hardware.tf_timeout."""


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The planar pose b seen in the frame in which the frame of b is at pose a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])


class ServedTarget(Target):
    """The robot as serve drives it: the target, its odometry published for a simulator (a ROS target publishes
    its own), and the pose given in the map frame while a map-frame path is followed (map -> odom from /tf
    composed with the odometry; MapTransformLost once it is older than tf_timeout)."""

    def __init__(self, target: Target, bus, *, odometry_out=None, stamp: Callable[[float], float],
                 tf_timeout: float = 0.5, recorder=None, realtime: bool = True):
        self.target = target
        self.recorder = recorder
        self.bus = bus
        self.odometry_out = odometry_out
        self.stamp = stamp
        self.tf_timeout = tf_timeout
        self.in_map = False  # give poses in the map frame
        self.recording = True  # the measurements go into the recorder's bag (when it has one open)
        self.realtime = realtime  # serve keeps the wall clock's pace on any target (its paths come in real time)
        self.name = target.name
        self._theta_branch = 0.0  # the map transform's heading, unwrapped from one transform to the next
        if hasattr(target, "true_pose"):
            self.true_pose = self._true_pose

    def __getattr__(self, name: str) -> Any:  # slip, rolling_angle, speed_factor...: the target's
        return getattr(self.__dict__["target"], name)

    def map_pose(self) -> np.ndarray | None:
        """The map -> odom transform, its heading continuous; None if none came within tf_timeout."""
        tf = self.bus.take_tf() if self.bus is not None else None
        if tf is None or time.monotonic() - tf.received > self.tf_timeout:
            return None
        theta = self._theta_branch + math.remainder(tf.pose[2] - self._theta_branch, 2 * math.pi)
        self._theta_branch = theta
        return np.array([tf.pose[0], tf.pose[1], theta])

    def in_frame(self, pose: np.ndarray) -> np.ndarray:
        if not self.in_map:
            return pose
        transform = self.map_pose()
        if transform is None:
            tf = self.bus.map_transform
            age = "none came" if tf is None else f"the last came {time.monotonic() - tf.received:.2f} s ago"
            raise MapTransformLost(f"no {self.bus.map_frame} -> {self.bus.odom_frame} transform for "
                                   f"hardware.tf_timeout {self.tf_timeout:g} s ({age}): the robot was stopped")
        return compose(transform, pose)

    def measure(self) -> Measurement:
        meas = self.target.measure()
        if self.odometry_out is not None:
            from hw.ros_types import Time

            twist = meas.twist if meas.twist is not None else np.zeros(3)
            self.odometry_out.publish(Time.from_seconds(self.stamp(meas.t)), meas.pose, twist)
        odometry = meas
        if self.in_map:
            meas = Measurement(meas.t, self.in_frame(meas.pose), meas.beta, meas.twist)
        if self.recorder is not None and self.recording:
            tf = self.bus.map_transform if self.bus is not None else None
            self.recorder.odometry(odometry, self.stamp(meas.t), None if tf is None else tf.pose)
        return meas

    def forgive_stall(self) -> None:
        """At rest after a stall of the loop: the odometry's next stamp may come after a gap (nothing moved)."""
        intake = getattr(self.target, "intake", None)
        if intake is not None:
            intake.stamps.resume()

    def _true_pose(self) -> np.ndarray:
        truth = self.target.true_pose()
        if self.in_map and self.bus.map_transform is not None:
            return compose(self.bus.map_transform.pose, truth)
        return truth

    def command(self, cmd: WheelCommand) -> None:
        self.target.command(cmd)

    def bring_to_rest(self, beta: np.ndarray) -> None:
        self.target.bring_to_rest(beta)

    def counters(self) -> dict:
        return self.target.counters()

    def close(self) -> None:
        self.target.close()


@dataclass
class Settings:
    """What serve needs of the robot file (hardware.serve and the pose source; their defaults without one)."""

    serve: Any  # config.hardware.ServeConfig
    pose_source: str
    map_frame: str
    tf_timeout: float
    odometry: Any  # config.hardware.OdometryConfig
    namespace: str

    @classmethod
    def of(cls, robot, namespace: str | None) -> Settings:
        from ..config.hardware import OdometryConfig, ServeConfig

        hw = robot.hardware
        if hw is None:
            return cls(ServeConfig(), "odometry", "map", 0.5, OdometryConfig(), namespace or "")
        return cls(hw.serve, hw.pose_source, hw.map_frame, hw.tf_timeout, hw.odometry,
                   hw.namespace if namespace is None else namespace)

    @property
    def frames(self) -> tuple[str, ...]:
        odom = self.odometry.odom_frame
        return (odom, self.map_frame) if self.pose_source == "tf" else (odom,)



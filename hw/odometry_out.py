"""The odometry out of a ROS 2 target: every control step's pose and body twist as nav_msgs/Odometry and, on
/tf, as the odom -> base_link transform (`hardware.odometry`), as Neobotix's neo_omnidrive_node publishes them."""

from __future__ import annotations

import math

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

from .ros_dds import QOS, refuse_non_finite
from .ros_types import (
    Header,
    Odometry,
    Point,
    Pose,
    PoseWithCovariance,
    Quaternion,
    TFMessage,
    Time,
    Transform,
    TransformStamped,
    Twist,
    TwistWithCovariance,
    Vector3,
    dds_topic,
)


def covariance(diagonal) -> list[float]:
    """A row-major 6x6 covariance with this diagonal."""
    matrix = [0.0] * 36
    for k, value in enumerate(diagonal):
        matrix[7 * k] = float(value)
    return matrix


class OdometryOut:
    """nav_msgs/Odometry on `hardware.odometry.topic`, and the odom -> base transform on its `tf_topic`."""

    def __init__(self, participant: DomainParticipant, config, namespace: str):
        self.config = config
        self.topic = dds_topic(namespace, config.topic)
        self.tf_topic = dds_topic(namespace, config.tf_topic) if config.broadcast_tf else None
        self._pose_covariance = covariance(config.pose_covariance_diagonal)
        self._twist_covariance = covariance(config.twist_covariance_diagonal)
        self._odometry = DataWriter(participant, Topic(participant, self.topic, Odometry, qos=QOS), qos=QOS)
        self._tf = None if self.tf_topic is None else DataWriter(
            participant, Topic(participant, self.tf_topic, TFMessage, qos=QOS), qos=QOS)

    def messages(self, stamp: Time, pose, twist) -> tuple[Odometry, TFMessage]:
        """The odometry (pose in the odom frame, body twist in the base frame) and the transform of one step."""
        x, y, theta = (float(v) for v in pose)
        vx, vy, omega = (float(v) for v in twist)
        # A rotation by theta about z.
        rotation = Quaternion(0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta))
        c = self.config
        odometry = Odometry(
            Header(stamp, c.odom_frame), c.base_frame,
            PoseWithCovariance(Pose(Point(x, y, 0.0), rotation), list(self._pose_covariance)),
            TwistWithCovariance(Twist(Vector3(vx, vy, 0.0), Vector3(0.0, 0.0, omega)), list(self._twist_covariance)),
        )
        transform = TransformStamped(Header(stamp, c.odom_frame), c.base_frame,
                                     Transform(Vector3(x, y, 0.0), rotation))
        return odometry, TFMessage([transform])

    def publish(self, stamp: Time, pose, twist) -> None:
        refuse_non_finite("the odometry", pose, twist)
        odometry, tf = self.messages(stamp, pose, twist)
        self._odometry.write(odometry)
        if self._tf is not None:
            self._tf.write(tf)

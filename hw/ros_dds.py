"""What every ROS 2 target's DDS side shares: the QoS of every topic (ROS 2's default profile), and the rule
that nothing non-finite is ever published."""

from __future__ import annotations

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.util import duration

# Reliable, volatile, keep-last 10 on every topic: what ROS 2's default QoS profile is, and what the drivers,
# ros2_control's controllers and tf2's listeners accept.
QOS = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
)


def refuse_non_finite(what: str, *values) -> None:
    """Raise ValueError, before anything is sent, if any of the values is not finite."""
    if not all(np.all(np.isfinite(np.asarray(v, float))) for v in values):
        raise ValueError(f"{what} is not finite; it was not sent")

"""What every ROS 2 target's DDS side shares: the QoS of every topic (ROS 2's default profile), one writer per
robot input (OneWriter), and the rule that nothing non-finite is ever published."""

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

# What a robot target's readers of the robot's own streams keep: 100 samples (1 s of joint states at 100 Hz), so
# that a control step that comes late (up to the loop-stall watchdog's `control_overrun`) still takes in every
# joint state published meanwhile and the odometry integrates them all, instead of finding a gap in their stamps
# that the robot did not make. History is not a requested/offered policy: any writer's QoS matches it.
INPUT_QOS = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(100),
)


def refuse_non_finite(what: str, *values) -> None:
    """Raise ValueError, before anything is sent, if any of the values is not finite."""
    if not all(np.all(np.isfinite(np.asarray(v, float))) for v in values):
        raise ValueError(f"{what} is not finite; it was not sent")


ONE_WRITER = "one writer per robot input (a joint_state_publisher, a simulator or a second driver left running?)"


class SecondWriter(RuntimeError):
    """More than one DDS writer publishes on one of the robot's inputs: which of them is the robot is unknown."""


class OneWriter:
    """One writer per input: the DDS writers matched with `reader`, a reader of the robot's input on `topic` (a DDS
    topic name, for messages). The writer of the first sample taken is the robot's (`from_robot`); `check` raises
    SecondWriter while more than one writer is matched, and `from_robot` for a sample of any other writer (one that
    came and went between two checks). Samples from another writer are never used."""

    def __init__(self, reader, topic: str):
        self.reader, self.topic = reader, topic
        self.handle: int | None = None  # the instance handle of the robot's writer, once a sample was taken

    def check(self) -> None:
        handles = self.reader.get_matched_publications()
        if len(handles) > 1:
            raise SecondWriter(f"a second writer on {self.topic}: {len(handles)} writers publish there "
                               f"({self._participants(handles)}); {ONE_WRITER}")

    def from_robot(self, sample) -> bool:
        """Whether `sample` (as taken: with its sample_info) comes from the robot's writer; the first one decides."""
        handle = sample.sample_info.publication_handle
        if self.handle is None:
            self.handle = handle
        return handle == self.handle

    def foreign(self, sample) -> SecondWriter:
        """The fault of `sample`, taken from a writer other than the robot's."""
        handles = [self.handle, sample.sample_info.publication_handle]
        return SecondWriter(f"a second writer on {self.topic}: a sample came from another writer than the robot's "
                            f"({self._participants(handles)}); {ONE_WRITER}")

    def _participants(self, handles: list[int]) -> str:
        """The writers' DDS participants (GUID prefixes), for messages."""
        keys = []
        for handle in handles:
            try:
                keys.append(str(self.reader.get_matched_publication_data(handle).participant_key)[:13])
            except Exception:  # gone meanwhile, or never discovered: the handle is all there is
                keys.append(f"writer {handle:#x}")
        return "participants " + ", ".join(keys)

"""One test's `swmrctl serve`, and this process on its DDS bus (dds_bus.Bus: its own domain and namespace, loopback):
paths out on swmrctl/path, the status and the streams in, each heard by a Spy.

Importing it sets CYCLONEDDS_URI to the loopback configuration (dds_bus).
"""

from __future__ import annotations

import itertools
import json
import math
import signal
import time
from pathlib import Path

from dds_bus import Bus, wait_until  # noqa: F401  (sets CYCLONEDDS_URI first)
from cyclonedds.core import Policy, Qos
from cyclonedds.sub import DataReader

from hw.ros_types import Header, Path as PathMsg, Point, Pose, PoseStamped, Quaternion, String, Time
from swmrctl.config import load_robot

# A late subscriber of the reference: transient local, as a ROS one would ask for it.
RECENT_QOS = Qos(Policy.Reliability.Reliable(0), Policy.Durability.Volatile, Policy.History.KeepLast(5))
LATE_QOS = Qos(Policy.Reliability.Reliable(0), Policy.Durability.TransientLocal, Policy.History.KeepAll)
STAMPS = itertools.count(1)  # every path a header stamp of its own: its statuses name it
SERVE_TOPICS = {"path": "swmrctl/path", "status": "swmrctl/status", "reference": "swmrctl/reference",
                "plan": "swmrctl/plan", "reference_pose": "swmrctl/reference_pose"}


def pose_stamped(x: float, y: float, theta: float, t: float | None, frame: str) -> PoseStamped:
    stamp = Time() if t is None else Time.from_seconds(t)
    return PoseStamped(Header(stamp, frame), Pose(Point(x, y, 0.0),
                                                  Quaternion(0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2))))


def arc_path(length: float = 1.2, bend: float = 0.25, poses: int = 25, *, duration: float | None = None,
             start=(0.0, 0.0, 0.0), frame: str = "odom", heading: float = 0.0) -> PathMsg:
    """A gentle S-bend of `length` m from `start` (its own heading `heading` added), geometric (all stamps zero)
    or timed over `duration` s (stamps from 1000 s: the path's own clock)."""
    x0, y0, th0 = start
    c, s = math.cos(th0), math.sin(th0)
    out = []
    for k in range(poses):
        u = k / (poses - 1)
        lx, ly = length * u, bend * math.sin(math.pi * u)
        t = None if duration is None else 1000.0 + duration * u
        out.append(pose_stamped(x0 + c * lx - s * ly, y0 + s * lx + c * ly, th0 + heading * u, t, frame))
    return PathMsg(Header(Time.from_seconds(float(next(STAMPS))), frame), out)


class Serve:
    """`swmrctl serve` on the bus, with a writer of paths and spies on its status and streams."""

    def __init__(self, bus: Bus, *args: str, target: str = "sim", robot: str = "mpo700"):
        self.bus = bus
        self.out = bus.tmp / "runs"
        self.process = bus.start("serve", "-m", "swmrctl.cli", "serve", "--target", target, "--robot", robot,
                                 "--namespace", bus.namespace, "--domain-id", str(bus.domain), "--out",
                                 str(self.out), *args)
        self.paths = bus.writer(SERVE_TOPICS["path"], PathMsg)
        self.status = bus.spy(SERVE_TOPICS["status"], String)
        # The plan and the reference pose come every control step: their readers keep the last few only, and are
        # asked (plans, reference_poses) rather than spied on, not to load the machine the loop runs on.
        self._plan = DataReader(bus.participant, bus.topic(SERVE_TOPICS["plan"], PathMsg), qos=RECENT_QOS)
        self._reference_pose = DataReader(bus.participant, bus.topic(SERVE_TOPICS["reference_pose"], PoseStamped),
                                          qos=RECENT_QOS)
        wait_until(lambda: self.statuses() or self.process.poll() is not None, 120)
        assert self.process.poll() is None, bus.output("serve")
        wait_until(lambda: self.paths.get_matched_subscriptions(), 30)

    def plans(self) -> list[PathMsg]:
        """The last plans received (a few)."""
        return [m for m in self._plan.read(N=10) if isinstance(m, PathMsg)]

    def reference_poses(self) -> list[PoseStamped]:
        return [m for m in self._reference_pose.read(N=10) if isinstance(m, PoseStamped)]

    def statuses(self) -> list[dict]:
        return [json.loads(m.data) for _, m in list(self.status.messages)]

    def send(self, path: PathMsg) -> int:
        """Publish a path (its header stamp made its own); returns how many statuses had been heard before it."""
        before = len(self.status.messages)
        path.header.stamp = Time.from_seconds(float(next(STAMPS)))
        self.sent = path.header.stamp.seconds()
        self.paths.write(path)
        return before

    def outcome(self, since: int, states=("succeeded", "failed", "rejected", "cancelled"), timeout=180.0,
                stamp: float | None = None) -> dict:
        """The first status after `since` in one of `states`, of the path stamped `stamp` (default: the last sent;
        an empty path has none: any)."""
        found: list[dict] = []
        stamp = self.sent if stamp is None else stamp

        def ended() -> bool:
            found[:] = [s for s in self.statuses()[since:] if s["state"] in states
                        and (stamp == "any" or s["path_stamp"] == stamp)]
            return bool(found) or self.process.poll() is not None

        wait_until(ended, timeout)
        assert found, self.bus.output("serve")
        return found[0]

    def stop(self, sig=signal.SIGTERM, timeout: float = 60) -> int:
        self.process.send_signal(sig)
        return self.process.wait(timeout=timeout)

    def run_folders(self) -> list[Path]:
        return sorted(p for p in self.out.iterdir() if p.is_dir() and not p.name.startswith("."))


def bus_for(tmp_path: Path, robot: str = "mpo700", target: str = "sim", fake: str = "fake_drive") -> Bus:
    return Bus(tmp_path, load_robot(robot), target, fake)


def wait_for(condition, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)

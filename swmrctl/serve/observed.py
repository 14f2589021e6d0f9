"""What a followed path's run shows as it goes: its run folder's log sink, teed to the streams (the reference
pose and the NMPC's plan every step, hw/ros_streams.py) and to the bag (swmrctl.bag), row by row.

ObservedFolder is the run folder of `track` (swmrctl.run.folder.RunFolder) whose log sink is a Tee, and whose
summary.json keeps what serve made of the path (`serve`: its stamp, frame, timing, and why it was stopped).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from ..run.folder import LogWriter, RunFolder
from ..run.loop import StepRow


class Tee:
    """A log sink (swmrctl.run.loop.LogSink) that writes each step to the run's log, then hands it to `observe`."""

    def __init__(self, log: LogWriter, observe):
        self.log = log
        self.observe = observe

    def write(self, row: StepRow, e_p: float, e_theta: float) -> None:
        self.log.write(row, e_p, e_theta)
        self.observe(row)

    def close(self) -> None:
        self.log.close()

    def __getattr__(self, name: str):  # rows, error, path: the log's
        return getattr(self.__dict__["log"], name)


class ObservedFolder(RunFolder):
    """The run folder of one followed path (see the module's doc)."""

    def __init__(self, path: Path, server):
        super().__init__(path)
        self.server = server
        self.staging: Path | None = None  # where the path's trajectory file was made
        self.summary: dict | None = None

    def start(self, inputs, n, icr=None):
        return Tee(super().start(inputs, n, icr), self.server.observe_step)

    def finish(self, summary: dict) -> None:
        run = self.server.run_
        if run is not None:
            path = run.path
            summary = {**summary, "serve": {"path_stamp": path.stamp, "frame": path.frame_id, "timed": path.timed,
                                            "poses": len(path.poses), "stopped_by": run.stop_reason}}
        self.summary = summary
        super().finish(summary)


# The plan serialised by rosbags (extra `record`) where it is installed, else by cyclonedds (4 times the cost).
_FAST_PLAN = importlib.util.find_spec("rosbags") is not None


class Streams:
    """The streams of a run (the reference once, the reference pose and the plan every step, the robot's limits
    with the reference and once a second) to the DDS bus (hw/ros_streams.ServeBus; None: none) and the bag
    (swmrctl.bag.Recorder; None: none), stamped by `stamp` (a step's time -> seconds)."""

    LIMITS_PERIOD = 1.0  # s of stamps between two limits messages while a path is followed (a plot draws a line)

    def __init__(self, bus, recorder, stamp, robot):
        from hw.ros_streams import limits_message

        self.bus, self.recorder, self.stamp = bus, recorder, stamp
        self._limits = limits_message(robot)
        self._limits_at = -float("inf")
        if _FAST_PLAN:
            from ..bag import path_cdr

            # rosbags' typestore and its serialiser of a Path, made now, not at a run's first steps (half a second)
            path_cdr(np.zeros((1, 3)), np.zeros(1), 0.0, "odom")

    def step(self, row, tracker, frame: str) -> None:
        from hw.ros_streams import path_message, pose_message
        from hw.ros_types import Time

        self._stamp = self.stamp(row.t)
        stamp = Time.from_seconds(self._stamp)
        reference_pose = pose_message(row.info.ref_pose, stamp, frame)
        poses, times = plan_poses(tracker, row.t)
        stamps = np.array([self.stamp(t) for t in times])
        if _FAST_PLAN:
            from ..bag import path_cdr

            plan = path_cdr(poses, stamps, self.stamp(row.t), frame)
        else:
            plan = path_message(poses, stamps, stamp, frame)
        if self.bus is not None:
            self.bus.reference_pose(reference_pose)
            self.bus.plan(plan)
        if self.recorder is not None:
            self.recorder.step(row, self.stamp(row.t), reference_pose=reference_pose, plan=plan)
        self.limits(row.t)
        self.reference_done()

    def limits(self, t: float, force: bool = False) -> None:
        """The robot's limits, stamped at t: if `force`, else once every LIMITS_PERIOD."""
        stamp = self.stamp(t)
        if not force and stamp - self._limits_at < self.LIMITS_PERIOD:
            return
        self._limits_at = stamp
        if self.bus is not None:
            self.bus.limits(self._limits)
        if self.recorder is not None:
            self.recorder.limits(self._limits, stamp)

    def reference(self, reference, frame: str, t0: float, pool=None) -> None:
        """The timed reference as a nav_msgs/Path (transient local): every 0.1 s, at most 2000 poses. With a `pool`
        (an executor) the message is made, published and serialised for the bag there, not in the control loop (a
        2000-pose reference takes 0.05 s to make and 0.14 s more to serialise for the bag); the bag gets it at the
        first step after (reference_done), logged at that step's time (a bag's log times never go back)."""
        self.limits(t0, force=True)
        if pool is None:
            self._reference_into_bag(*self._publish_reference(reference, frame, t0))
        else:
            self._reference_job = pool.submit(self._publish_reference, reference, frame, t0)

    _reference_job = None

    def _publish_reference(self, reference, frame: str, t0: float) -> tuple[bytes | None, float]:
        from hw.ros_streams import path_message
        from hw.ros_types import Time

        times = np.linspace(0.0, reference.duration, int(min(2000, max(2, reference.duration / 0.1 + 1))))
        poses = reference.sample(times)[0]
        msg = path_message(poses, np.array([self.stamp(t0 + t) for t in times]), Time.from_seconds(self.stamp(t0)),
                           frame)
        if self.bus is not None:
            self.bus.reference(msg)
        data = self.recorder.serialize(msg) if self.recorder is not None and self.recorder.recording else None
        return data, self.stamp(t0)

    def _reference_into_bag(self, data: bytes | None, stamp: float) -> None:
        if data is not None and self.recorder is not None:
            self.recorder.reference_cdr(data, stamp)

    def reference_done(self, wait: bool = False) -> None:
        """The reference made in the pool into the bag, once made (`wait`: now; its error, if any, raised here)."""
        job = self._reference_job
        if job is not None and (wait or job.done()):
            self._reference_job = None
            data, stamp = job.result()
            self._reference_into_bag(data, max(stamp, self._stamp))

    _stamp = -float("inf")  # the last step's


def plan_poses(tracker, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The NMPC's predicted poses (x, y, theta) and their times, from the step at time t (none outside Moving)."""
    from ..interfaces import State

    predicted = tracker.c.nmpc.predicted_poses() if tracker.state == State.MOVING else None
    if predicted is None:
        return np.zeros((0, 3)), np.zeros(0)
    poses, age = predicted
    # The plan was made at the step of its node 0, `age` ago less the period it has been advanced by since.
    times = t + tracker.period - age + tracker.c.ocp.settings.dt * np.arange(len(poses))
    return poses, times

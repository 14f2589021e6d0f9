"""What `swmrctl track` shows and records as serve does: on a ROS target the streams (swmrctl/reference,
swmrctl/plan, swmrctl/reference_pose, hw/ros_streams.py), and with --record the run's run.mcap (swmrctl.bag).

`observe(...)` gives the run folder and the target to run with: the folder's log teed to the streams and the
bag, the target's measurements into the bag."""

from __future__ import annotations

import time

from ..run.folder import RunFolder
from .observed import Streams, Tee

ROS_TARGETS = ("mpo700", "ros2-control")


class ObservedTrack:
    """The streams and the bag of one `track` run."""

    def __init__(self, scenario, target, target_name: str, ros, record: bool):
        from .target import SIM_EPOCH, ServedTarget, Settings

        robot = scenario.robot
        self.scenario = scenario
        settings = Settings.of(robot, None if ros is None else ros.namespace)
        self.frame = settings.odometry.odom_frame
        simulated = target_name not in ROS_TARGETS
        self.stamp = (lambda t: SIM_EPOCH + t) if simulated else (lambda t: time.time())
        self.bus = None
        if not simulated:
            from hw.ros_streams import ServeBus

            self.bus = ServeBus(ros.domain_id, settings.namespace, settings.serve.topics, listen=False,
                                participant=getattr(target, "_participant", None))
        self.recorder = None
        if record:
            from ..bag import Recorder

            self.recorder = Recorder.for_target(robot, target, target_name, settings)
        self.streams = Streams(self.bus, self.recorder, self.stamp, robot)
        self.target = ServedTarget(target, None, stamp=self.stamp, recorder=self.recorder, realtime=target.realtime)

    def folder(self, folder: RunFolder) -> RunFolder:
        """`folder`, its log teed to the streams and the bag once the run starts."""
        observed = self
        start, finish = folder.start, folder.finish

        def started(inputs, n, icr=None):
            log = start(inputs, n, icr)
            if observed.recorder is not None:
                observed.recorder.begin(folder.path, observed.scenario.reference, observed.frame)
            observed.streams.reference(observed.scenario.reference, observed.frame, 0.0)
            return Tee(log, observed.step)

        def finished(summary):
            observed.close()
            finish(summary)

        folder.start, folder.finish = started, finished
        return folder

    def step(self, row) -> None:
        self.streams.step(row, self.scenario.tracker, self.frame)

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.end()
        if self.bus is not None:
            self.bus.close()
            self.bus = None
            self.streams.bus = None


def observe(scenario, target, target_name: str, ros, record: bool) -> tuple[ObservedTrack | None, object]:
    """(the observer, the target to run with); no observer on a simulator without --record. `ros`: a ROS target's
    options (hw.ros_options.RosOptions, checked), None on a simulator."""
    if not record and target_name not in ROS_TARGETS:
        return None, target
    observer = ObservedTrack(scenario, target, target_name, ros, record)
    return observer, observer.target

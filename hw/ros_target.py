"""What every ROS 2 target shares (mpo700, ros2-control): RosTarget, the DDS participant, waiting for the robot,
the commands and the rest command, composed of the joint states in and the wheel odometry on them with their
watchdogs (joint_states.py), the control loop's watchdog (loop_watch.py), the stop requests (stop_requests.py:
the e-stop topic's silence, SIGINT, SIGTERM, SIGHUP), the odometry out (odometry_out.py) and the QoS
(ros_dds.py).

Speaks plain DDS (the `cyclonedds` package; no ROS installation needed). A target subclass names its extra
topics (commands out, an e-stop in) and how a wheel command becomes its messages; this class does the rest:

- nothing is published before the first joint state (and whatever else the subclass waits for) has arrived
  and the commands have a subscriber;
- the watchdogs (README, "Safety") raise in the control loop, which then commands zero drive velocity with the
  steering held (`bring_to_rest`) and ends the run: no joint state received for `hardware.joint_state_timeout`,
  or the newest stamped longer ago than that plus `clock_tolerance`; joint states that do not change for
  `frozen_joint_state_timeout` while they report a wheel moving or the commands would have moved one; a
  non-finite joint value; the odometry's stamps untrusted (swmrctl.estimation.StampCheck: too many rejected,
  or a gap); a control step more than
  `control_overrun` late (the loop stalled); a stop the subclass reports (an e-stop, or its topic silent for
  `emergency_stop_timeout`); SIGINT, SIGTERM or SIGHUP (a second one while the robot is brought to rest is
  ignored, so that the rest command goes out);
- a stop already reported when the robot answers (an e-stop pressed at start), or a signal while waiting for it,
  ends the run before anything is commanded;
- nothing non-finite is ever published;
- every control step, the pose the tracker is given (wheel odometry in the trajectory's frame, from the pose
  the run starts at) goes out as nav_msgs/Odometry and, on /tf, as the odom -> base_link transform
  (`hardware.odometry`), as Neobotix's neo_omnidrive_node publishes them;
- a dry run has no writer at all: it reads the robot and cannot publish anything.
"""

from __future__ import annotations

import time

import numpy as np
from cyclonedds.core import Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from swmrctl.config import RobotConfig
from swmrctl.estimation import OdometryUntrusted, WheelOdometry
from swmrctl.interfaces import Measurement, Target, TargetUnavailable, WheelCommand
from swmrctl.kinematics import WheelKinematics

from .joint_map import JointMap
from .joint_states import JointStateIntake, JointStatesLost, UnknownJoints
from .loop_watch import LoopWatch
from .odometry_out import OdometryOut
from .ros_dds import INPUT_QOS, QOS, OneWriter, SecondWriter, refuse_non_finite
from .ros_options import RosOptions
from .ros_types import JointState, dds_topic
from .stop_requests import EmergencyStop, EmergencyStopSilence, RestRamp, StopSignals

POLL = 0.01  # s, between looks at the topics while connecting
# s after the participant is created: the start waits at least this long, so that the robot's inputs' writers that
# already publish are discovered, and a second one refuses the start rather than failing the first step (the
# writer of an rclpy node, Fast DDS, was matched 1.13-1.14 s after the participant, on loopback)
DISCOVERY = 1.5
# A shipped robot file of each hardware.interface, for messages.
EXAMPLES = {"neobotix": "hw/robots/mpo700.yaml", "ros2_control": "hw/robots/swerve3.yaml"}


class RosTarget(Target):
    """A robot driven over ROS 2 through its joint states (see the module's doc). Subclasses set `interface`
    (the robot file's `hardware.interface` they drive) and `driver` (what answers, for messages) and implement
    `_open`, `_publish` and `describe`; `_take_extra`, `_waiting_for` and `_stop_reason` when they read more."""

    realtime = True
    interface = ""  # the hardware.interface this target drives
    driver = ""  # what answers on the robot's side, for messages

    @classmethod
    def for_run(cls, robot: RobotConfig, pose, beta, options: RosOptions) -> RosTarget:
        """Odometry starts at `pose`: the robot is to stand there; `beta` is what its wheels measure."""
        return cls(robot, pose, options)

    def __init__(self, robot: RobotConfig, start_pose, ros: RosOptions = RosOptions()):
        hw = robot.hardware
        namespace, domain_id, dry_run = ros.namespace, ros.domain_id or 0, ros.dry_run
        if hw is None:
            raise TargetUnavailable(
                f"robot file {robot.source} has no `hardware` section: target {self.name} needs the joint names "
                f"of every wheel (see {EXAMPLES[self.interface]})", bad_input=True)
        if hw.interface != self.interface:
            raise TargetUnavailable(
                f"robot file {robot.source} has hardware.interface {hw.interface}: target {self.name} drives a "
                f"robot of interface {self.interface} (see {EXAMPLES[self.interface]})", bad_input=True)
        self.hardware = hw
        self.options = ros  # for the run's provenance
        self.bounds = robot.bounds
        self.n = robot.n
        self.period = 1.0 / robot.control.rate_hz
        self.dry_run = dry_run
        self.joints = JointMap.from_robot(robot)
        self.namespace = hw.namespace if namespace is None else namespace
        self.topics = {key: dds_topic(self.namespace, value)
                       for key, value in hw.topics.model_dump().items() if value is not None}
        self.where = f"ROS_DOMAIN_ID {domain_id}, namespace '{self.namespace}'"
        self.odometry = WheelOdometry(WheelKinematics(robot.positions, robot.caster_offset), start_pose)
        self.intake = JointStateIntake(hw, self.joints, self.topics["joint_states"], self.odometry, self.period)
        self.loop = LoopWatch(self.period, hw.control_overrun)
        self.emergency_topic: str | None = None  # the e-stop topic the subclass reads, if any (set in _open)
        self.emergency_silence = EmergencyStopSilence(hw.emergency_stop_timeout)
        self.signals = StopSignals()
        self._writers: list[DataWriter] = []
        self._inputs: list[OneWriter] = []  # the robot's inputs: one writer each
        self.joint_state_observer = None  # called with every joint state received (swmrctl.bag records them)

        self.odometry_out = None
        self._last_drive: np.ndarray | None = None  # the drive velocities last commanded (bring_to_rest's ceiling)
        # Before the participant: a signal from now on ends the wait for the robot as one while waiting does.
        self.signals.install()
        try:
            self._participant = DomainParticipant(domain_id)
            self._created = time.monotonic()
            self._joint_states = self._robot_input("joint_states", JointState)
            self._joint_state_writer = self._inputs[-1]
            self._open()
            if not dry_run and hw.odometry.publish:
                self.odometry_out = OdometryOut(self._participant, hw.odometry, self.namespace)
            self.t0 = time.monotonic()
            self._connect(hw.startup_timeout)
        except KeyboardInterrupt as exc:
            self.close()
            raise TargetUnavailable(f"interrupted ({exc or 'SIGINT'}) while waiting for the {self.driver}. "
                                    "Nothing was commanded.") from None
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ for subclasses
    def _reader(self, key: str, data_type, qos: Qos = QOS) -> DataReader:
        p = self._participant
        return DataReader(p, Topic(p, self.topics[key], data_type, qos=QOS), qos=qos)

    def _robot_input(self, key: str, data_type) -> DataReader:
        """A reader of what the robot publishes on the topic of `key`: one writer only (ros_dds.OneWriter), every
        sample of the last second kept until a step takes it (ros_dds.INPUT_QOS)."""
        reader = self._reader(key, data_type, INPUT_QOS)
        self._inputs.append(OneWriter(reader, self.topics[key]))
        return reader

    def _writer(self, key: str, data_type) -> DataWriter | None:
        """A writer on the topic of `key`, or None in a dry run (which may not publish)."""
        if self.dry_run:
            return None
        p = self._participant
        writer = DataWriter(p, Topic(p, self.topics[key], data_type, qos=QOS), qos=QOS)
        self._writers.append(writer)
        return writer

    def _open(self) -> None:
        """Create the subclass's own readers and writers."""

    def _take_extra(self) -> None:
        """Take what the subclass reads besides the joint states."""

    def _waiting_for(self) -> list[str]:
        """What the subclass still waits for before the first command (empty: nothing)."""
        return []

    def _stop_reason(self) -> str | None:
        """Why the robot must stop now (an e-stop), or None."""
        return None

    def _emergency_stop_heard(self) -> None:
        """The subclass heard its e-stop topic (any state): the topic is not silent."""
        self.emergency_silence.heard()

    def _publish(self, cmd: WheelCommand) -> None:
        """Send one control period's command (never called in a dry run)."""
        raise NotImplementedError

    def steer_target(self, cmd: WheelCommand) -> np.ndarray:
        """The steering angles the wheels are to have reached at the end of the period."""
        return cmd.beta + cmd.steer_rate * self.period

    # ------------------------------------------------------------------ receiving
    @property
    def slip(self) -> float:
        """The wheel odometry's last slip [m/s] (NaN before a first accepted joint state)."""
        return self.intake.slip

    @property
    def rolling_angle(self) -> np.ndarray:
        """The last measured wheel angles [rad], never NaN."""
        return self.intake.rolling_angle

    def _connect(self, timeout: float) -> None:
        """Wait until the joint states (and what the subclass waits for) arrive and the commands have readers."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                # The odometry is not used until the first step: a gap while connecting is none of its concern.
                self.intake.stamps.resume()
                self._receive()
                self._check_writers()
            except (JointStatesLost, OdometryUntrusted, SecondWriter) as exc:
                # Unknown joints: the robot file does not describe this robot (the user's input).
                raise TargetUnavailable(f"{exc}. Nothing was commanded.",
                                        bad_input=isinstance(exc, UnknownJoints)) from None
            missing = []
            if self.intake.received_at is None:
                missing.append(f"no joint states on {self.topics['joint_states']}")
            missing += self._waiting_for()
            for writer in self._writers:
                if not writer.get_matched_subscriptions():
                    missing.append(f"nobody subscribes to {writer.topic.name}")
            if not missing and time.monotonic() < self._created + DISCOVERY:
                time.sleep(POLL)
                continue
            if not missing:
                reason = None if self.dry_run else self._stop_reason()
                if reason is not None:
                    raise TargetUnavailable(f"{reason} at start: release it, then start again. Nothing was "
                                            "commanded.")
                return
            if time.monotonic() > deadline:
                raise TargetUnavailable(
                    f"the {self.driver} did not answer within {timeout:g} s: {'; '.join(missing)} (DDS topics, "
                    f"{self.where}). Is it running there, and does CYCLONEDDS_URI reach the robot's network? "
                    "Nothing was commanded.")
            time.sleep(POLL)

    def _receive(self, newest_only: bool = False) -> None:
        foreign, ours = None, []
        for msg in self._joint_states.take(N=100):
            if isinstance(msg, JointState):
                if self._joint_state_writer.from_robot(msg):
                    ours.append(msg)
                else:
                    foreign = foreign or msg  # never used; the robot's own samples of the batch still are
        if newest_only:
            ours = ours[-1:]
        for i, msg in enumerate(ours):
            self.intake.take(msg, queued=i < len(ours) - 1)
            if self.joint_state_observer is not None:
                self.joint_state_observer(msg)
        if foreign is not None:
            raise self._joint_state_writer.foreign(foreign)
        self._take_extra()

    def _check_writers(self) -> None:
        """Raise SecondWriter while a robot input has more than one writer."""
        for watch in self._inputs:
            watch.check()

    # ------------------------------------------------------------------ Target
    def measure(self) -> Measurement:
        first = not self.dry_run and self.loop.measured()
        if first:
            # The first step: the odometry was not used until now, so the time since connecting is no gap; of the
            # joint states queued since then (up to a second's) the newest is the robot's state.
            self.intake.stamps.resume()
        self._receive(newest_only=first)
        self._check_writers()
        try:
            self.intake.check()
        except JointStatesLost:
            if not self.dry_run:
                self.loop.check_receiving()  # a stall of our own explains it
            raise
        # A dry run sends nothing, so it may look at a robot whose e-stop is pressed (describe shows it).
        reason = None if self.dry_run else (self._stop_reason() or self.emergency_silence.reason(self.emergency_topic))
        if reason is not None:
            raise EmergencyStop(reason)
        meas = self.odometry.measurement(time.monotonic() - self.t0)
        if self.odometry_out is not None:
            self.odometry_out.publish(self.intake.stamp, meas.pose, meas.twist)
        return meas

    def command(self, cmd: WheelCommand) -> None:
        if self.odometry.beta is None:
            raise RuntimeError("no joint state yet: nothing may be commanded")
        if not self.dry_run:
            self.loop.check_command()
        refuse_non_finite("the wheel command", cmd.beta, cmd.steer_rate, cmd.drive_velocity)
        self.intake.commanded(cmd)
        if not self.dry_run:
            self._publish(cmd)
            self._last_drive = np.array(cmd.drive_velocity, float)
        self.loop.commanded(sent=not self.dry_run)

    def bring_to_rest(self, beta: np.ndarray) -> None:
        """Every drive from the velocity it measurably has (the newest joint state of the robot's writer) down to
        zero at the drive deceleration bound, on the time that really passed, the steering held where it is
        (RestRamp): one command a control period, for at most drive_velocity / drive_acceleration."""
        if self.dry_run or self.odometry.beta is None:
            return
        self.signals.stopping()  # a signal from now on is ignored: the rest commands go out
        beta = np.asarray(beta, float)
        if beta.shape != self.odometry.beta.shape or not np.all(np.isfinite(beta)):
            beta = self.odometry.beta  # the last measured steering: finite, checked as it came in
        rested = False
        try:
            _, beta, drive = self._measured_for_rest(beta)
            if self._last_drive is not None and self._last_drive.shape == drive.shape:
                # never faster than last commanded: after the tracker's own ramp to rest (zero sent) a stale
                # measurement (a muted joint-state stream) must not set the wheels going again
                drive = np.sign(drive) * np.minimum(np.abs(drive), np.abs(self._last_drive))
            start = time.monotonic()
            ramp = RestRamp(beta, drive, min(-self.bounds.drive_acceleration[0], self.bounds.drive_acceleration[1]),
                            min(-self.bounds.drive_velocity[0], self.bounds.drive_velocity[1]), start)
            due = start
            while True:
                cmd = ramp.command(time.monotonic(), self.period)
                self._publish(cmd)
                if not np.any(cmd.drive_velocity):
                    rested = True
                    return
                due = max(due + self.period, time.monotonic() - self.period)  # on the period's grid, as the loop
                time.sleep(max(0.0, due - time.monotonic()))
        finally:
            # Whatever cut the ramp short: zero drive velocity at once rather than a moving command held. Delivered
            # before the run ends: deleting a writer (close) lingers until readers acknowledge, for up to Cyclone's
            # WriterLingerDuration (1 s).
            if not rested:
                self._publish(WheelCommand.rest(beta))

    def _measured_for_rest(self, beta: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """The newest joint state of the robot's writer (stamp, steering, drive velocities): taken in from the
        reader's queue; if it is stamped longer ago than joint_state_timeout + clock_tolerance (our own loop
        stalled, and the queue holds what came before), the first fresher one within joint_state_timeout. Without
        any, the newest there is (a stream that stopped). Steering `beta` if none was ever taken."""
        intake, hw = self.intake, self.hardware
        deadline = time.monotonic() + hw.joint_state_timeout
        while True:
            for msg in self._joint_states.take(N=100):
                if isinstance(msg, JointState) and self._joint_state_writer.from_robot(msg):
                    try:
                        intake.take(msg)
                    except (JointStatesLost, OdometryUntrusted):
                        pass  # what the wheels do is still in it (intake.latest) if its values are finite
            latest = intake.latest
            fresh = latest is not None and time.time() - latest[0] <= hw.joint_state_timeout + hw.clock_tolerance
            if fresh or time.monotonic() > deadline:
                return latest if latest is not None else (float("nan"), beta, np.zeros(self.n))
            time.sleep(POLL / 5)

    def counters(self) -> dict:
        return {"odometry": self.intake.stamps.counters(), "control_loop": self.loop.counters()}

    def close(self) -> None:
        # Deleting the participant deletes its readers and writers.
        self._writers = []
        self.odometry_out = None
        for name in list(vars(self)):
            if isinstance(getattr(self, name), (DataReader, DataWriter)):
                setattr(self, name, None)
        self._participant = None
        # Last: a second Ctrl-C while the participant is deleted is still ignored.
        self.signals.restore()


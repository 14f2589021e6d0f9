"""What the fake robots (fake_drive.py: an MPO-700's drive driver; fake_ros2_control.py: a ros2_control swerve
base) share: the wheel-level simulator behind the robot's joint states, on a fixed clock, and the command line.

A fake robot keeps a target for every wheel: a drive velocity and a steering angle to reach within one control
period of the robot file after the command that set it (as a drive's own position loop does). Each tick it moves
the simulated wheels toward those targets, publishes the joint states (steering positions modulo one turn, as
encoders report them, and in an order of its own: readers must match joints by name), and lets its subclass
take commands and publish the rest. Use the fakes only with a loopback CYCLONEDDS_URI.

For the tests of swmrctl's watchdogs a fake can misbehave, `--fault-after S` seconds after the first command
(`--fault KIND`): `burst:OFFSET` publishes 5 extra joint states stamped OFFSET s off (a clock step, a second
publisher, a replayed bag), `stamps:OFFSET` stamps every joint state from then OFFSET s off, `frozen` publishes
the joint state of that moment for ever (freshly stamped, as a stale second publisher), `nan-velocity` one joint
state with a NaN drive velocity, `nan-position` NaN drive positions in every joint state, `silent-estop` stops
publishing the e-stop state, `mute:SECONDS` publishes no joint state for SECONDS (a lost stream: the wheels go on
with the commands that still come, and are seen again after it). OFFSET `zero` stamps them 0. SIGUSR1 starts the
fault at once (whatever `--fault-after` says), once a command has come.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

import numpy as np
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from swmrctl.config import ConfigError, load_robot
from swmrctl.interfaces import Bounds, WheelCommand
from swmrctl.kinematics import WheelKinematics, wrap_angle

from .joint_map import JointMap
from .ros_dds import QOS
from .ros_types import Header, JointState, Time, dds_topic
from .sim import Simulator

# The drives' own bounds: the MPO-700 driver's steering loop's max_steer_vel and its motors' top speed.
FAULTS = ("burst", "stamps", "frozen", "nan-velocity", "nan-position", "silent-estop", "mute")
BURST = 5  # joint states in a burst
DRIVER_LIMITS = Bounds(drive_velocity=(-0.94, 0.94), drive_acceleration=(-10.0, 10.0), steer_velocity=(-8.0, 8.0))


class FakeRobot:
    name = "fake"

    def __init__(self, robot, namespace: str | None, domain_id: int, rate: float, steering, fault=None,
                 fault_after: float = 0.0):
        hw = robot.hardware
        self.fault, self.fault_offset = (fault.split(":") + ["0"])[:2] if fault else (None, "0")
        self.fault_after = fault_after
        self.first_command: float | None = None
        self._frozen: JointState | None = None
        self.n = robot.n
        self.h = 1.0 / rate
        self.command_period = 1.0 / robot.control.rate_hz  # a steering command is reached within it
        self.radius = robot.wheel_radius
        self.joints = JointMap.from_robot(robot)
        beta = np.zeros(self.n) if steering is None else np.asarray(steering, float)
        self.sim = Simulator(WheelKinematics(robot.positions, robot.caster_offset), DRIVER_LIMITS, self.h,
                             np.zeros(3), beta)
        self.drive_angle = np.zeros(self.n)
        self.target_drive = np.zeros(self.n)  # v_iW [m/s]
        self.target_beta = beta.copy()
        self.steer_deadline = 0.0
        self.namespace = hw.namespace if namespace is None else namespace
        self.topics = hw.topics
        self.participant = DomainParticipant(domain_id)
        self.joint_states = self.writer(hw.topics.joint_states, JointState)
        # Published in an order of their own: the steer joints, then the drive joints.
        self.state_order = np.r_[np.arange(1, 2 * self.n, 2), np.arange(0, 2 * self.n, 2)]

    def reader(self, topic: str, data_type) -> DataReader:
        p = self.participant
        return DataReader(p, Topic(p, dds_topic(self.namespace, topic), data_type, qos=QOS), qos=QOS)

    def writer(self, topic: str, data_type) -> DataWriter:
        p = self.participant
        return DataWriter(p, Topic(p, dds_topic(self.namespace, topic), data_type, qos=QOS), qos=QOS)

    def say(self, what: str) -> None:
        print(f"{self.name}: {what}", file=sys.stderr, flush=True)

    def stop(self, why: str) -> None:
        self.say(f"{why}; stopping")
        self.target_drive = np.zeros(self.n)
        self.target_beta = self.sim.beta.copy()

    def steer_to(self, beta: np.ndarray, now: float) -> None:
        """Steer to `beta` the short way, reached one control period from now."""
        self.target_beta = self.sim.beta + wrap_angle(beta - self.sim.beta)
        self.steer_deadline = now + self.command_period

    # ------------------------------------------------------------------ for subclasses
    def take_commands(self, now: float) -> None:
        """Read the commands that arrived and set the targets."""

    def publish_more(self, header: Header, k: int) -> None:
        """Publish what the robot publishes besides its joint states (tick k)."""

    def faulty(self, now: float) -> str | None:
        """The fault injected now, if any."""
        if self.fault is None or self.first_command is None or now - self.first_command < self.fault_after:
            return None
        return self.fault

    def fault_now(self) -> None:
        """Start the fault now (if a command has come: the fault's time counts from the first)."""
        if self.first_command is not None:
            self.fault_after = time.monotonic() - self.first_command

    def _faulty_stamp(self, stamp: float) -> Header:
        return Header(Time.from_seconds(0.0 if self.fault_offset == "zero" else stamp + float(self.fault_offset)), "")

    def joint_state(self, msg: JointState, fault: str | None, stamp: float, now: float) -> list[JointState]:
        """What is published instead of `msg` under `fault`."""
        drives = [k for k, name in enumerate(msg.name) if name in self.joints.drive_joints]
        if fault == "mute":
            return [] if now - self.first_command < self.fault_after + float(self.fault_offset) else [msg]
        if fault == "burst":
            self.fault = None  # once
            shifted = JointState(self._faulty_stamp(stamp), msg.name, msg.position, msg.velocity, msg.effort)
            return [msg] + [shifted] * BURST
        if fault == "stamps":
            msg.header = self._faulty_stamp(stamp)
        elif fault == "frozen":
            self._frozen = self._frozen or msg
            msg = JointState(msg.header, self._frozen.name, self._frozen.position, self._frozen.velocity,
                             self._frozen.effort)
        elif fault == "nan-velocity":
            self.fault = None  # once
            msg.velocity[drives[0]] = float("nan")
        elif fault == "nan-position":
            for k in drives:
                msg.position[k] = float("nan")
        return [msg]

    # ------------------------------------------------------------------ the clock
    def tick(self, now: float, stamp: float, k: int) -> None:
        self.take_commands(now)
        remaining = max(self.steer_deadline - now, self.h)
        rate = (self.target_beta - self.sim.beta) / remaining
        self.sim.command(WheelCommand(self.sim.beta.copy(), rate, self.target_drive))
        self.drive_angle += self.sim.drive_velocity / self.radius * self.h
        s = self.sim
        position, velocity = self.joints.to_joints(self.drive_angle, s.beta, s.steer_rate, s.drive_velocity)
        position[1::2] = wrap_angle(position[1::2])  # encoders count modulo one turn
        order = self.state_order
        names = [self.joints.names[j] for j in order]
        header = Header(Time.from_seconds(stamp), "")
        msg = JointState(header, names, position[order].tolist(), velocity[order].tolist(), [0.0] * len(names))
        fault = self.faulty(now)
        for msg in self.joint_state(msg, fault, stamp, now):
            self.joint_states.write(msg)
        if fault != "silent-estop":
            self.publish_more(header, k)

    def run(self) -> None:
        start, wall = time.monotonic(), time.time()
        k = 0
        while True:
            now = time.monotonic()
            # Fixed steps on the wall clock: the simulated time is the joint states' stamps.
            while start + k * self.h <= now:
                self.tick(now, wall + k * self.h, k)
                k += 1
            time.sleep(max(0.0, start + k * self.h - time.monotonic()))


def _angles(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def fake_main(make, argv, prog: str, description: str, robot: str, add_arguments) -> None:
    """The command line of a fake robot: `make(robot, args)` builds it from the robot file (by default the
    shipped `robot`, whose hardware.interface every robot file given must have) and the options;
    `add_arguments(parser)` adds the fake's own."""
    interface = load_robot(robot).hardware.interface
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--robot", default=robot, help="robot file or shipped name (needs a hardware section)")
    parser.add_argument("--namespace", default=None, help="ROS namespace (default: the robot file's)")
    parser.add_argument("--domain-id", type=int, default=0)
    parser.add_argument("--rate", type=float, default=100.0, help="joint states per second")
    parser.add_argument("--steering", type=_angles, default=None, help="initial steering angles, paper order [rad]")
    parser.add_argument("--fault", default=None, help=f"misbehave: one of {', '.join(FAULTS)} (burst and stamps "
                        "take :OFFSET in s, mute :SECONDS)")
    parser.add_argument("--fault-after", type=float, default=0.0, help="s after the first command")
    add_arguments(parser)
    args = parser.parse_args(argv)
    if args.fault is not None and args.fault.split(":")[0] not in FAULTS:
        parser.error(f"--fault must be one of {', '.join(FAULTS)}")
    try:
        robot = load_robot(args.robot)
    except ConfigError as exc:
        parser.error(str(exc))
    if robot.hardware is None or robot.hardware.interface != interface:
        parser.error(f"robot file {robot.source} needs a hardware section of interface {interface}")
    if args.steering is not None and len(args.steering) != robot.n:
        parser.error(f"--steering needs {robot.n} angles")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    node = make(robot, args)
    signal.signal(signal.SIGUSR1, lambda *_: node.fault_now())
    node.say("ready")
    try:
        node.run()
    except KeyboardInterrupt:
        pass

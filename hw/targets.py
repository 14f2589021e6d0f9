"""Registry of targets (what `swmrctl track --target` drives), as solvers/ has for the NMPC backends: one row per
target naming its class, its options class, the extra that installs what it needs, whether it is a ROS target,
and the command-line options it takes (TARGET_OPTIONS). Adding a target is one module, one row, its tests.

Nothing here imports a target's module (nor numpy: the command line reads this table to make its options): a
target whose package is missing is listed, and asking for it names the extra that installs it
(swmrctl.interfaces.install_hint).
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass, fields
from typing import Any, Optional


@dataclass(frozen=True)
class TargetInfo:
    name: str
    target: str  # "module:Class" of the Target
    options: str  # "module:Class" of its options (a frozen dataclass with `checked()`)
    package: str | None  # the distribution it needs beyond the core's (None: none)
    extra: str | None  # pip extra of swmrctl that installs it
    ros: bool  # a real robot over ROS 2: it starts where the robot stands, at the reference's start
    description: str

    def installed(self) -> bool:
        return self.package is None or importlib.util.find_spec(self.package) is not None

    def check_installed(self) -> None:
        """Raises TargetUnavailable (bad input: exit 2) naming the extra when the package is missing."""
        from swmrctl.interfaces import TargetUnavailable, install_hint

        if not self.installed():
            raise TargetUnavailable(f"target '{self.name}' needs the package {self.package}; install it with: "
                                    f"{install_hint(self.extra)}", bad_input=True)

    def target_class(self) -> type:
        self.check_installed()
        return _load(self.target)

    def options_class(self) -> type:
        return _load(self.options)

    def takes(self) -> list[TargetOption]:
        """The command-line options of this target, in TARGET_OPTIONS' order."""
        return [option for option in TARGET_OPTIONS if self.name in option.targets]


def _load(where: str):
    module, name = where.split(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class TargetOption:
    """One `swmrctl track` option of the targets: `--<name with dashes>`, into the field `field` of the options
    class of every target of `targets`."""

    name: str  # the command line's parameter; the flag is --name-with-dashes
    field: str  # the options classes' field it sets
    type: Any  # its Python type, as Typer reads it
    default: Any
    help: str
    targets: tuple[str, ...]
    note: str = ""  # said after "applies to ..." when it is given to another target

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")


SIMULATORS = ("sim", "mujoco")
ROS_TARGETS = ("mpo700", "ros2-control")

TARGETS: dict[str, TargetInfo] = {
    info.name: info
    for info in [
        TargetInfo("sim", "hw.sim:Simulator", "hw.sim:SimOptions", None, None, False,
                   "the wheel-level kinematic simulator; lag, latency and noise optional"),
        TargetInfo("mujoco", "hw.mujoco_sim:MujocoSim", "hw.mujoco_sim:MujocoOptions", "mujoco", "mujoco", False,
                   "the physics simulator: the robot file's MuJoCo model, joint states and wheel odometry"),
        TargetInfo("mpo700", "hw.mpo700:Mpo700", "hw.ros_options:RosOptions", "cyclonedds", "mpo700", True,
                   "a Neobotix MPO-700 over ROS 2, through Neobotix's drive driver"),
        TargetInfo("ros2-control", "hw.ros2_control:Ros2Control", "hw.ros_options:RosOptions", "cyclonedds",
                   "mpo700", True, "a ros2_control swerve base over ROS 2, through two forward command controllers"),
    ]
}

DEFAULT = "sim"

_LAG_NOTE = "in --target mujoco the servos have their own dynamics"

TARGET_OPTIONS: tuple[TargetOption, ...] = (
    TargetOption("steer_lag", "steer_lag", float, 0.0, "sim: time constant of the steering drives in s (0: ideal).",
                 ("sim",), _LAG_NOTE),
    TargetOption("drive_lag", "drive_lag", float, 0.0, "sim: time constant of the driving motors in s (0: ideal).",
                 ("sim",), _LAG_NOTE),
    TargetOption("latency", "latency_steps", int, 0, "sim, mujoco: command latency in control periods.", SIMULATORS),
    TargetOption("noise_position", "noise_position", float, 0.0, "sim, mujoco: std. dev. of measured x, y (m).",
                 SIMULATORS),
    TargetOption("noise_heading", "noise_heading", float, 0.0, "sim, mujoco: std. dev. of measured heading (rad).",
                 SIMULATORS),
    TargetOption("noise_steering", "noise_steering", float, 0.0,
                 "sim, mujoco: std. dev. of measured steering angles (rad).", SIMULATORS),
    TargetOption("noise_drive", "noise_drive", float, 0.0,
                 "sim, mujoco: std. dev. of measured driving velocities (m/s).", SIMULATORS),
    TargetOption("seed", "seed", int, 0, "sim, mujoco: seed of the measurement noise.", SIMULATORS),
    TargetOption("mujoco_steering", "steering", str, "rate",
                 "mujoco: steering servo input, `rate` (a ramp at the commanded rate) or `position` (one target per "
                 "period, as the MPO-700's driver).", ("mujoco",)),
    TargetOption("mujoco_pose", "pose", str, "odometry",
                 "mujoco: pose fed back to the controller, `odometry` (wheel odometry) or `true`.", ("mujoco",)),
    TargetOption("mujoco_friction", "friction", float, 0.9, "mujoco: friction coefficient of wheel and floor.",
                 ("mujoco",)),
    TargetOption("mujoco_torsion", "torsion", float, 0.0,
                 "mujoco: torsional friction coefficient of the wheel contact in m (0: none).", ("mujoco",)),
    TargetOption("mujoco_payload", "payload_mass", float, 0.0, "mujoco: payload mass on the base in kg.",
                 ("mujoco",)),
    TargetOption("mujoco_payload_offset", "payload_offset", tuple[float, float, float], (0.0, 0.0, 0.0),
                 "mujoco: the payload's position X Y Z on the base in m (from the centre, at floor level).",
                 ("mujoco",)),
    TargetOption("namespace", "namespace", Optional[str], None,
                 "mpo700, ros2-control: ROS namespace of the robot's nodes (default: the robot file's).", ROS_TARGETS),
    TargetOption("domain_id", "domain_id", Optional[int], None,
                 "mpo700, ros2-control: ROS 2 / DDS domain id (default: $ROS_DOMAIN_ID, else 0).", ROS_TARGETS),
    TargetOption("dry_run", "dry_run", bool, False,
                 "mpo700, ros2-control: read the joint states, print the first command, send nothing.", ROS_TARGETS),
)


class UnknownTarget(LookupError):
    pass


def get(name: str) -> TargetInfo:
    if name not in TARGETS:
        raise UnknownTarget(f"unknown target '{name}'; choose one of: {', '.join(TARGETS)}")
    return TARGETS[name]


def _given(option: TargetOption, value) -> bool:
    """Whether `value` differs from the option's default (a tuple option compared as a tuple)."""
    if isinstance(option.default, tuple):
        return tuple(value) != option.default
    return value != option.default


def _applies_to(option: TargetOption) -> str:
    if set(option.targets) <= set(ROS_TARGETS):
        return f"a real robot (--target {' or '.join(option.targets)})"
    return " or ".join(f"--target {name}" for name in option.targets)


def target_options(name: str, values: dict[str, Any]):
    """The options object of target `name` from the command line's `values` (TargetOption.name -> value; absent:
    the default), checked (the options class's `checked()`). Raises ValueError naming the flag: an option that
    another target takes was given, or a value is out of range."""
    from swmrctl.interfaces import TargetOptionError

    info = get(name)
    for option in TARGET_OPTIONS:
        if name not in option.targets and option.name in values and _given(option, values[option.name]):
            note = f": {option.note}" if option.note and name in SIMULATORS else ""
            raise ValueError(f"{option.flag} applies to {_applies_to(option)}, not to --target {name}{note}")
    cls = info.options_class()
    known = {f.name for f in fields(cls)}
    kwargs = {}
    for option in info.takes():
        if option.name in values and option.field in known:
            value = values[option.name]
            kwargs[option.field] = tuple(value) if isinstance(option.default, tuple) else value
    try:
        return cls(**kwargs).checked()
    except TargetOptionError as exc:
        flag = next((o.flag for o in info.takes() if o.field == exc.field), None)
        raise ValueError(f"{flag} {exc.problem}" if flag else exc.problem) from None

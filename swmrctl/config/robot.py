"""The robot file: wheel geometry, limits, the control loop and the NMPC, and (optionally) the hardware
section for the real robot. Every key is documented in docs/files.md."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Callable

import numpy as np
from pydantic import BeforeValidator, Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from ..interfaces import Bounds
from .errors import ROBOT_FILE, invalid, show
from .hardware import HardwareConfig
from .values import (
    DURATION, SAME_POINT, WHEELS, In, Name, Range, count, finite, integer, number, positive, vector, within,
)
from .yaml_nodes import Section, read_yaml, resolve, shipped, source, validate

ROBOTS_PACKAGE = "hw.robots"

# The ranges of the robot file's numbers (docs/files.md, "Robot file", says why each).
POSITION = Range(-20.0, 20.0, "m")  # a steering joint within 20 m of the base frame's origin
CASTER_OFFSET = Range(0.0, 1.0, "m")
WHEEL_RADIUS = Range(0.005, 2.0, "m")
DRIVE_VELOCITY = positive(20.0, "m/s")
DRIVE_ACCELERATION = positive(20.0, "m/s²")
STEER_VELOCITY = positive(30.0, "rad/s")
RATE = Range(1.0, 1000.0, "Hz")
GAIN = positive(100.0)  # kp, kd of Algorithm 1
SPEED = positive(1.0, "m/s")  # the FSM's speed thresholds
APPROACH_ATTEMPTS = (0, 10)  # each one a few seconds at rest and a short move
RULE_HOLD = (1, 100)  # control steps a stop rule's condition holds before it fires
HORIZON = (1, 100)  # N = 100 builds in about a minute; N = 1000 would exhaust gcc's memory
STEP = Range(0.001, 1.0, "s")
WEIGHT = Range(1e-6, 1e6)
SLACK_PENALTY = Range(1.0, 1e6)


def _limit(rule: Range):
    def check(value: Any) -> tuple[float, float]:
        # The robot must be able to stop and to move either way, so 0 lies strictly inside every bound.
        if within(value, rule):
            return (-float(value), float(value))
        if (
            isinstance(value, (list, tuple))
            and len(value) == 2
            and all(finite(v) for v in value)
            and within(-value[0], rule)
            and within(value[1], rule)
        ):
            return (float(value[0]), float(value[1]))
        raise invalid(
            f"must be a number v in {rule} (meaning ±v) or a [min, max] pair with min < 0 < max and "
            f"|min|, max in {rule}, got {show(value)}"
        )

    return check




def _weights(what: str, length: int | None) -> Callable[[Any], float | tuple[float, ...]]:
    # Zero is not a weight: it drops entries of the QP's gradient and Hessian structurally, which the
    # solver backends refuse (and a zero input weight can leave the QP without a unique solution).
    def check(value: Any) -> float | tuple[float, ...]:
        if finite(value) and float(value) in WEIGHT:
            return float(value) if length is None else (float(value),) * length
        return vector(f"a number or a list of {what}, each", length, WEIGHT, most=WHEELS[1] + 5)(value)

    return check


def Bound(rule: Range):  # noqa: N802  (reads as a type)
    return Annotated[tuple[float, float], BeforeValidator(_limit(rule))]


Gains = Annotated[tuple[float, float, float], BeforeValidator(vector("a list of 3 numbers", 3, GAIN))]
Margin = Annotated[float, BeforeValidator(number(Range(0.0, 0.5, open_high=True)))]
# Weights on y(χ): n + 5 of them; RobotConfig checks the length and expands a single number.
StateWeights = Annotated[float | tuple[float, ...], BeforeValidator(_weights("n + 5 numbers", None))]
InputWeights = Annotated[tuple[float, float, float], BeforeValidator(_weights("3 numbers (a, a_ω, ω1)", 3))]


class WheelPos(Section):
    """Steering joint S_i in the base frame [m]: x forward (b_i), y left (a_i)."""

    x: In(POSITION)
    y: In(POSITION)


class Limits(Section):
    """Bounds of every wheel, stored as (min, max); a single number v in the file means (-v, v)."""

    drive_velocity: Bound(DRIVE_VELOCITY)  # v_iW [m/s]
    drive_acceleration: Bound(DRIVE_ACCELERATION)  # a [m/s^2]
    steer_velocity: Bound(STEER_VELOCITY)  # ω_i [rad/s]


class ControlConfig(Section):
    """Control loop, FSM and open-loop phases. Defaults: the paper's Table I and our FSM thresholds."""

    rate_hz: In(RATE) = 75.0
    a_init: In(DRIVE_ACCELERATION) = 0.1  # m/s^2: Starting accelerates v1S with this magnitude
    k_stop: In(positive(100.0, "1/s")) = 1.0  # 1/s: Stopping decelerates with u = -k_stop·(v1S, ω, 0); faster (within the drive
    # acceleration limit) when the state trajectory turns the base back near the end, so it rests on the final pose
    kp: Gains = (4.0, 4.0, 2.0)  # K_P of the state trajectory generation, on (x, y, θ)
    kd: Gains = (2.0, 2.0, 1.0)  # K_D
    # Keys beyond Table I, all optional:
    start_speed: In(SPEED) = 0.03  # m/s: Starting -> Moving once every |dp_iS/dt| >= this
    stop_speed: In(SPEED) = 0.003  # m/s: Stopping -> Ready once every joint speed is below this
    stop_distance: In(positive(10.0, "m")) = 0.01  # m: Moving -> Stopping when within this of the final pose ...
    stop_angle: In(positive(math.pi, "rad")) = 0.02  # rad: ... and heading within this
    stop_lead: In(Range(0.0, DURATION.high, "s")) = 4.0  # s: ... and no earlier than this before the reference ends (the open-loop stop takes ~1/k_stop)
    stop_margin: In(Range(0.0, 1.0, "m")) = 0.0005  # m: Moving ends once the predicted landing error has risen this far above its least
    stop_replan: In(positive(1.0, "m")) = 0.002  # m: Stopping plans K again once its predicted rest drifts this far from the plan
    overrun: In(DURATION) = 5.0  # s: Stopping is forced this long after the reference ends
    # No terminal decision on one sample: a stop rule on a measured quantity (turns_back, at_rest_on_goal,
    # nearest_rest, closest_after_end, crawling) fires once its condition has held for rule_hold consecutive
    # steps, crawling for crawl_time s of measured time besides (a late step is not a slow joint).
    rule_hold: Annotated[int, BeforeValidator(integer(*RULE_HOLD))] = 2
    crawl_time: In(Range(0.0, 10.0, "s")) = 0.03
    noicr_gain: In(positive(100.0, "1/s")) = 3.0  # 1/s: proportional gain of NoICR steering regulation
    noicr_tolerance: In(Range(1e-6, 0.5, "rad")) = 1e-3  # rad: NoICR -> Ready when every wheel is this close to its target (or on average over 1 s)
    icr_tolerance: In(Range(1e-6, 0.5, "rad")) = 0.015  # rad: the wheels admit an ICR when each is this close (mod pi) to
    # the angle its axis has through the least-squares one (a few deviations of steering encoder noise, 2e-3 rad)
    dls_damping: In(Range(1e-6, 1.0, "m/s")) = 0.01  # m/s: damping of the singularity-robust inverse of H (acts below ~this v_1S)
    # The final approach: a base at rest off the final pose by more than approach_distance or approach_angle (but
    # within goal_distance and goal_angle) is moved onto it along the one ICR that joins the two poses, at most
    # approach_attempts times (0: never, the paper's FSM).
    approach_attempts: Annotated[int, BeforeValidator(integer(*APPROACH_ATTEMPTS))] = 2
    approach_distance: In(positive(10.0, "m")) = 0.005  # m
    approach_angle: In(positive(math.pi, "rad")) = 0.005  # rad
    # A run that ends farther than this from the reference's final pose has not tracked it (exit status 1).
    goal_distance: In(positive(10.0, "m")) = 0.05  # m
    goal_angle: In(positive(math.pi, "rad")) = 0.05  # rad
    # A run whose tracking error over Moving exceeds these has not tracked the trajectory (exit status 1); None: off.
    track_distance: In(positive(10.0, "m")) | None = None  # m
    track_angle: In(positive(math.pi, "rad")) | None = None  # rad


class NmpcConfig(Section):
    """The NMPC's horizon, weights and constraint handling."""

    horizon: Annotated[int, BeforeValidator(integer(*HORIZON))] = 5  # N
    dt: In(STEP) = 0.1  # δ [s]
    # Weights on y(χ) = (x, y, θ, β1..βn, v1S, ω); a RobotConfig always holds n + 5 of them.
    w_state: StateWeights = 1.0
    w_input: InputWeights = (1.0, 1.0, 1.0)
    slack_penalty: In(SLACK_PENALTY) = 1000.0  # weight of the slack of softened bounds
    bound_margin: Margin = 0.02  # fraction of each bound kept free as a safety margin
    sign_epsilon: In(Range(1e-4, 1.0, "m/s")) = 0.01  # m/s: ε of the sign constraints (8)


class MassConfig(Section):
    """Masses of the physics model (target mujoco) [kg]. Defaults: the MPO-700's 190 kg."""

    base: In(positive(10000.0, "kg")) = 170.0  # the base without its wheel modules
    module: In(positive(1000.0, "kg")) = 3.0  # each steering module (the link from the steering axis to the wheel)
    wheel: In(positive(1000.0, "kg")) = 2.0  # each wheel


class RobotConfig(Section):
    """A robot file: wheel geometry, limits, control and NMPC settings, and how to drive the real robot."""

    name: Name
    wheels: Annotated[list[WheelPos], BeforeValidator(count(*WHEELS, "wheels"))]
    caster_offset: In(CASTER_OFFSET)  # d [m]
    wheel_radius: In(WHEEL_RADIUS)  # r [m]
    limits: Limits
    control: ControlConfig = Field(default_factory=ControlConfig)
    nmpc: NmpcConfig = Field(default_factory=NmpcConfig)
    hardware: HardwareConfig | None = None  # only needed to drive the real robot
    mass: MassConfig = Field(default_factory=MassConfig)  # only used by the physics simulator
    _source: str = PrivateAttr("<dict>")

    @field_validator("hardware", mode="before")
    @classmethod
    def _hardware_not_null(cls, value: Any) -> Any:
        """`hardware: null` is refused as `control: null` is (leave the key out for none)."""
        if value is None:
            raise invalid("must be a mapping of keys, got None (leave `hardware` out on a robot driven by no ROS "
                          "interface)")
        return value

    @field_validator("wheels")
    @classmethod
    def _distinct_wheels(cls, wheels: list[WheelPos]) -> list[WheelPos]:
        for j, wheel in enumerate(wheels):
            for i in range(j):
                if math.hypot(wheel.x - wheels[i].x, wheel.y - wheels[i].y) <= SAME_POINT:
                    raise invalid(f"is at the same point ({wheel.x:g}, {wheel.y:g}) as wheels[{i}]", j)
        return wheels

    @model_validator(mode="after")
    def _resolve(self, info: ValidationInfo) -> RobotConfig:
        size = self.n + 5
        weights = self.nmpc.w_state
        if isinstance(weights, float):
            weights = (weights,) * size
        elif len(weights) != size:
            raise invalid(
                f"must be one number or a list of n + 5 = {size} weights on "
                f"(x, y, θ, β1..β{self.n}, v1S, ω), got {len(weights)}",
                "nmpc",
                "w_state",
            )
        self.nmpc = self.nmpc.model_copy(update={"w_state": weights})
        if self.hardware is not None and len(self.hardware.wheels) != self.n:
            raise invalid(
                f"must list the joints of all {self.n} wheels, in the order of `wheels`, got {len(self.hardware.wheels)}",
                "hardware",
                "wheels",
            )
        low, high = self.limits.drive_acceleration
        if self.control.a_init > min(-low, high):
            raise invalid(
                f"must be within limits.drive_acceleration ({low:g}, {high:g}) either way, "
                f"got {self.control.a_init:g}",
                "control",
                "a_init",
            )
        self._source = source(info)
        return self

    @property
    def source(self) -> str:
        """The file this robot was read from."""
        return self._source

    @property
    def n(self) -> int:
        return len(self.wheels)

    @property
    def positions(self) -> np.ndarray:
        """Steering joints, shape (n, 2), columns (x forward, y left)."""
        return np.array([[w.x, w.y] for w in self.wheels], dtype=float)

    @property
    def bounds(self) -> Bounds:
        """The wheel limits as (min, max) pairs."""
        lim = self.limits
        return Bounds(lim.drive_velocity, lim.drive_acceleration, lim.steer_velocity)


def shipped_robots() -> list[str]:
    """Names of the robot files shipped in hw/robots/."""
    return shipped(ROBOTS_PACKAGE)


def robot_from_dict(data: dict, source: str = "<dict>") -> RobotConfig:
    """Validate robot data as a robot file's; `source` names it in errors."""
    return validate(RobotConfig, data, source, ROBOT_FILE, {})


def load_robot(ref: str | Path) -> RobotConfig:
    """A robot file: a path, or the name of a shipped robot ("mpo700", "mpo700.yaml")."""
    path = resolve(ref, ROBOTS_PACKAGE, ROBOT_FILE)
    data, lines = read_yaml(path, ROBOT_FILE)
    return validate(RobotConfig, data, str(path), ROBOT_FILE, lines)

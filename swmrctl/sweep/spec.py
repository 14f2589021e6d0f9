"""The sweep spec (docs/sweep.md): YAML validated like the robot files, every error naming the spec file, the
dotted key and the line (exit status 2), and the cross product of runs it makes.

    robots: [mpo700, my_robot.yaml, {random: {count: 4, wheels: [2, 8], seed: 1}}]
    trajectories: [slalom, {random: {count: 6, seed: 2}}]
    solvers: [clarabel-rti]
    controllers: [nmpc]
    targets: [sim, mujoco]
    conditions: {ideal: {}, realistic: {steer_lag: 0.05, latency: 1, noise_steering: 0.002}}
    seeds: [1, 2]
    overrides: {nmpc.horizon: [5, 10]}

Files named in the spec are read relative to the spec's folder (a bare name of a shipped robot or trajectory
also works, as with `swmrctl track`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, field_validator

from ..config.errors import ConfigError, invalid, show
from ..config.values import Range, integer, number
from ..config.yaml_nodes import Loc, Section, locate, read_yaml, validate

SWEEP_FILE = "sweep spec"
TARGETS = ("sim", "mujoco")
MAX_RUNS = 1_000_000  # a cross product beyond this is a typo, not a campaign
# The simulator's options a condition may set: (key, SimOptions field, rule)
LAG = Range(0.0, 10.0, "s")
NOISE = Range(0.0, 1.0)
CONDITION_KEYS = {
    "steer_lag": ("steer_lag", LAG), "drive_lag": ("drive_lag", LAG), "latency": ("latency_steps", None),
    "noise_position": ("noise_position", NOISE), "noise_heading": ("noise_heading", NOISE),
    "noise_steering": ("noise_steering", NOISE), "noise_drive": ("noise_drive", NOISE),
}
# the command line's flags of `swmrctl track` for each condition key
TRACK_FLAGS = {"steer_lag": "--steer-lag", "drive_lag": "--drive-lag", "latency": "--latency",
               "noise_position": "--noise-position", "noise_heading": "--noise-heading",
               "noise_steering": "--noise-steering", "noise_drive": "--noise-drive"}


def _names(what: str):
    def check(value: Any) -> list[str]:
        if not isinstance(value, list) or not value:
            raise invalid(f"must be a non-empty list of {what}, got {show(value)}")
        for i, item in enumerate(value):
            if not isinstance(item, str) or not item.strip():
                raise invalid(f"must be a name, got {show(item)}", i)
        if len(set(value)) != len(value):
            raise invalid(f"lists the same {what[:-1]} twice")
        return value
    return check


Names = Annotated[list[str], BeforeValidator(_names("names"))]


class RandomRobots(Section):
    count: Annotated[int, BeforeValidator(integer(1, 1000))]
    wheels: tuple[int, int] = (2, 8)
    seed: Annotated[int, BeforeValidator(integer(0, 2**32 - 1))] = 0

    @field_validator("wheels", mode="before")
    @classmethod
    def _wheels(cls, value: Any) -> Any:
        if (not isinstance(value, list) or len(value) != 2 or not all(isinstance(v, int) and not isinstance(v, bool)
                                                                       for v in value)
                or not 2 <= value[0] <= value[1] <= 64):
            raise invalid(f"must be [min, max] wheel counts with 2 <= min <= max <= 64, got {show(value)}")
        return tuple(value)


class RandomTrajectories(Section):
    count: Annotated[int, BeforeValidator(integer(1, 10000))]
    seed: Annotated[int, BeforeValidator(integer(0, 2**32 - 1))] = 0
    size: tuple[float, float] = (0.5, 2.0)  # m: the paths' size is drawn in this range
    infeasible: Annotated[float, BeforeValidator(number(Range(0.0, 1.0)))] = 0.1  # share drawn too fast
    max_duration: Annotated[float, BeforeValidator(number(Range(5.0, 3600.0, "s")))] = 30.0  # s: longer ones drawn again

    @field_validator("size", mode="before")
    @classmethod
    def _size(cls, value: Any) -> Any:
        if (not isinstance(value, list) or len(value) != 2 or not all(isinstance(v, (int, float)) and
                                                                      not isinstance(v, bool) and math.isfinite(v)
                                                                      for v in value)
                or not 0.1 <= value[0] <= value[1] <= 100):
            raise invalid(f"must be [min, max] in metres with 0.1 <= min <= max <= 100, got {show(value)}")
        return tuple(float(v) for v in value)


class RandomRobotsItem(Section):
    """A robot of the list: a file or shipped name (held as `file`), or {random: ...}."""

    file: str | None = None
    random: RandomRobots | None = None


class RandomTrajectoriesItem(Section):
    """A trajectory of the list: a file or shipped name (held as `file`), or {random: ...}."""

    file: str | None = None
    random: RandomTrajectories | None = None


def _entries(what: str):
    def check(value: Any) -> Any:
        if not isinstance(value, list) or not value:
            raise invalid(f"must be a non-empty list of {what} (names, files, or {{random: ...}}), got {show(value)}")
        items = []
        for i, item in enumerate(value):
            if isinstance(item, dict):
                if set(item) != {"random"}:
                    raise invalid("must be a name, a file or a mapping of the one key `random`", i)
                items.append(item)
            elif not isinstance(item, str) or not item.strip():
                raise invalid(f"must be a name, a file or {{random: ...}}, got {show(item)}", i)
            else:
                items.append({"file": item})
        return items
    return check


def _condition(value: Any) -> dict:
    if not isinstance(value, dict):
        raise invalid(f"must be a mapping of simulator options ({{}} is ideal), got {show(value)}")
    out = {}
    for key, option in value.items():
        if key not in CONDITION_KEYS:
            raise invalid(f"unknown key; known keys: {', '.join(CONDITION_KEYS)}", key)
        field, rule = CONDITION_KEYS[key]
        out[key] = integer(0, 100)(option) if rule is None else number(rule)(option)
    return out


def _conditions(value: Any) -> Any:
    if not isinstance(value, dict) or not value:
        raise invalid(f"must be a mapping of condition names to simulator options, got {show(value)}")
    out = {}
    for name, options in value.items():
        try:
            out[name] = _condition(options)
        except Exception as err:  # re-located below the condition's name
            ctx = getattr(err, "context", None) or {}
            raise invalid(ctx.get("message", str(err)), name, *ctx.get("at", ())) from None
    return out


def _seeds(value: Any) -> Any:
    if not isinstance(value, list) or not value:
        raise invalid(f"must be a non-empty list of integer seeds, got {show(value)}")
    for i, seed in enumerate(value):
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
            raise invalid(f"must be an integer in [0, 2^32), got {show(seed)}", i)
    if len(set(value)) != len(value):
        raise invalid("lists the same seed twice")
    return value


def _overrides(value: Any) -> Any:
    if not isinstance(value, dict):
        raise invalid(f"must be a mapping of dotted robot-file keys to lists of values, got {show(value)}")
    for key, values in value.items():
        if not isinstance(values, list) or not values:
            raise invalid(f"must be a non-empty list of values, got {show(values)}", key)
    return value


Trajectories = Annotated[list[RandomTrajectoriesItem], BeforeValidator(_entries("trajectories"))]
Targets = Annotated[list[Literal["sim", "mujoco"]], BeforeValidator(_names("targets"))]
Conditions = Annotated[dict[str, dict], BeforeValidator(_conditions)]
Seeds = Annotated[list[int], BeforeValidator(_seeds)]


class SweepSpec(Section):
    robots: Annotated[list[RandomRobotsItem], BeforeValidator(_entries("robots"))]
    trajectories: Trajectories
    solvers: Names = Field(default_factory=lambda: ["clarabel-rti"])
    controllers: Names = Field(default_factory=lambda: ["nmpc"])
    targets: Targets = Field(default_factory=lambda: ["sim"])
    conditions: Conditions = Field(default_factory=lambda: {"ideal": {}})
    seeds: Seeds = Field(default_factory=lambda: [0])
    overrides: Annotated[dict[str, list[Any]], BeforeValidator(_overrides)] = Field(default_factory=dict)


class LoadedSpec:
    """A validated spec and where it came from: `error(key, message)` locates a problem found later."""

    def __init__(self, spec: SweepSpec, path: Path, lines: dict[Loc, int], text: str):
        self.spec, self.path, self.lines, self.text = spec, path, lines, text

    def error(self, loc: Loc, message: str) -> ConfigError:
        dotted = ""
        for part in loc:
            dotted += f"[{part}]" if isinstance(part, int) else (f".{part}" if dotted else str(part))
        return ConfigError(self.path, message, dotted or None, locate(self.lines, loc), SWEEP_FILE)


def load_spec(path: Path, model: type[Section] = SweepSpec, kind: str = SWEEP_FILE) -> LoadedSpec:
    """The spec file, validated; ConfigError naming the file, key and line otherwise."""
    data, lines = read_yaml(Path(path), kind)
    spec = validate(model, data, str(path), kind, lines)
    return LoadedSpec(spec, Path(path), lines, Path(path).read_text(encoding="utf-8"))

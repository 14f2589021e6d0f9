"""The trajectory file: a path, the heading along it and a timing law. Every key is documented in
docs/files.md. A `samples` path names a CSV file; it is read (samples.py) when the reference is built."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from .errors import TRAJECTORY_FILE, ConfigError, invalid, show
from .values import (
    ANGLE,
    COORDINATE,
    DEGREES,
    DURATION,
    LENGTH,
    SAME_POINT,
    WHEELS,
    In,
    Name,
    Point,
    Range,
    finite,
    positive,
    vector,
    within,
)
from .yaml_nodes import Loc, Section, line_of, lines_of, locate, read_yaml, resolve, shipped, source, validate

TRAJECTORIES_PACKAGE = "trajectories"

# The ranges of the trajectory file's numbers (docs/files.md, "Trajectory file", says why each).
# Full turns, periods or loops of a path: at most 1000, so that the heading's branch, unwrapped on a grid of
# 20 000 steps, still sees 20 steps a turn.
CYCLES = positive(1000.0)
WAYPOINTS = (2, 10_000)
RATE = Range(-10.0, 10.0, "rad/s")


def _pose(value: Any) -> tuple[float, float, float]:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 3
        or not (within(value[0], COORDINATE) and within(value[1], COORDINATE) and within(value[2], ANGLE))
    ):
        raise invalid(f"must be an [x, y, theta] triple, x and y in {COORDINATE}, theta in {ANGLE}, got {show(value)}")
    return tuple(float(v) for v in value)


def _turns(value: Any) -> float:
    if not finite(value) or value == 0 or abs(float(value)) not in CYCLES:
        raise invalid(f"must be a non-zero number in [-{CYCLES.high:g}, {CYCLES.high:g}], got {show(value)}")
    return float(value)


def _waypoints(value: Any) -> tuple[tuple[float, float], ...]:
    low, high = WAYPOINTS
    if not isinstance(value, (list, tuple)) or not low <= len(value) <= high:
        got = f"{len(value)} points" if isinstance(value, (list, tuple)) else show(value)
        raise invalid(f"must be a list of {low} to {high} [x, y] points, got {got}")
    points = tuple(vector("an [x, y] pair of numbers", 2, COORDINATE)(p) for p in value)
    for i in range(1, len(points)):
        if math.dist(points[i], points[i - 1]) <= SAME_POINT:
            raise invalid(f"repeats the point before it, {show(list(points[i]))}", i)
    return points


class CirclePath(Section):
    type: Literal["circle"]
    center: Point = (0.0, 0.0)
    radius: In(LENGTH)
    start_angle_deg: In(DEGREES) = 0.0  # where on the circle the path starts
    turns: Annotated[float, BeforeValidator(_turns)] = 1.0  # negative: clockwise

    @property
    def start_angle(self) -> float:
        return math.radians(self.start_angle_deg)


class SlalomPath(Section):
    type: Literal["slalom"]
    start: Point = (0.0, 0.0)
    heading_deg: In(DEGREES) = 0.0  # direction of the slalom's axis
    length: In(LENGTH)
    amplitude: In(Range(0.0, LENGTH.high, "m"))
    periods: In(CYCLES)  # full sine periods over `length`

    @property
    def heading(self) -> float:
        return math.radians(self.heading_deg)


class LemniscatePath(Section):
    type: Literal["lemniscate"]
    center: Point = (0.0, 0.0)
    size: In(LENGTH)  # half-width
    loops: In(CYCLES) = 1.0  # full figure-eights


class LinePath(Section):
    type: Literal["line"]
    from_: Point = Field(alias="from")
    to: Point

    @model_validator(mode="after")
    def _distinct_ends(self) -> LinePath:
        if math.dist(self.from_, self.to) <= SAME_POINT:
            raise invalid(f"must differ from `from`, got {show(list(self.to))}", "to")
        return self


class WaypointsPath(Section):
    type: Literal["waypoints"]
    points: Annotated[tuple[tuple[float, float], ...], BeforeValidator(_waypoints)]


class SamplesPath(Section):
    type: Literal["samples"]
    # CSV t,x,y,theta, named relative to the trajectory file's folder; held here resolved against it
    # (so relative to the working directory, or absolute), once, when the file is validated.
    file: Name
    _line: int | None = PrivateAttr(None)

    @model_validator(mode="after")
    def _resolve(self, info: ValidationInfo) -> SamplesPath:
        base_dir = (info.context or {}).get("base_dir") or Path.cwd()
        self.file = str(Path(base_dir) / self.file)
        self._line = line_of(info, "path", "file")
        return self

    @property
    def line(self) -> int | None:
        """The line of `path.file` in the trajectory file (None if the trajectory came from a dict)."""
        return self._line


PathConfig = Annotated[
    CirclePath | SlalomPath | LemniscatePath | LinePath | WaypointsPath | SamplesPath,
    Field(discriminator="type"),
]
PATH_TYPES = ("circle", "slalom", "lemniscate", "line", "waypoints", "samples")


class OrientationConfig(Section):
    mode: Literal["tangent", "inward", "outward", "fixed", "rate"] = "tangent"
    offset: In(ANGLE) = 0.0  # rad, added to the mode's heading (fixed: the heading itself)
    rate: In(RATE) | None = None  # rad/s, mode rate: heading = offset + rate·duration·s
    center: Point | None = None  # the point inward/outward refer to (default: the path's center or centroid)

    @model_validator(mode="after")
    def _keys_of_mode(self) -> OrientationConfig:
        if self.mode == "rate" and self.rate is None:
            raise invalid("required key is missing (needed by mode rate)", "rate")
        if self.mode != "rate" and self.rate is not None:
            raise invalid(f"is only used by mode rate, not {self.mode}", "rate")
        if self.mode not in ("inward", "outward") and self.center is not None:
            raise invalid(f"is only used by modes inward and outward, not {self.mode}", "center")
        return self


class TimingConfig(Section):
    duration: In(DURATION) | None = None  # s; required but by the fastest profile, which finds its own
    profile: Literal["constant", "smooth", "fastest"] = "smooth"
    ramp: In(Range(0.0, DURATION.high, "s")) | None = None  # s, length of the smooth start and end; default min(3, duration/4)
    # fastest: the fraction of each wheel bound the timing leaves free (default: the robot's nmpc.bound_margin)
    margin: In(Range(0.0, 0.5, open_high=True)) | None = None

    @model_validator(mode="before")
    @classmethod
    def _default_ramp(cls, data: Any) -> Any:
        if isinstance(data, dict) and "ramp" not in data and finite(data.get("duration")):
            return {**data, "ramp": min(3.0, data["duration"] / 4)}
        return data

    @model_validator(mode="after")
    def _keys_of_profile(self) -> TimingConfig:
        if self.profile == "fastest":
            for key in ("duration", "ramp"):
                if getattr(self, key) is not None and key in self.model_fields_set:
                    raise invalid("is not used by the fastest profile, which finds the shortest timing itself", key)
            self.duration = self.ramp = None
            return self
        if self.duration is None:
            raise invalid(f"required key is missing (needed by profile {self.profile})", "duration")
        if self.margin is not None:
            raise invalid(f"is only used by profile fastest, not {self.profile}", "margin")
        if self.profile == "smooth" and not 0 < self.ramp <= self.duration / 2:
            raise invalid(
                f"must be in (0, duration/2] = (0, {self.duration / 2:g}] for the smooth profile, "
                f"got {self.ramp:g}",
                "ramp",
            )
        return self


class SmoothingConfig(Section):
    """How far a `samples` or `waypoints` path may be smoothed off its given points (rounding a planner's corners,
    a recording's noise) so that the wheels can follow it."""

    tolerance: In(Range(0.0, 1.0, "m")) = 0.005  # m, the largest distance of the path from a given point
    angle: In(Range(0.0, 1.0, "rad")) = 0.02  # rad, the same for the heading of samples that keep their theta


class TrajectoryConfig(Section):
    """A trajectory file: a path, the heading along it and a timing law."""

    name: Name
    path: PathConfig
    # None only for samples, whose own theta column is then the heading; otherwise tangent by default.
    orientation: OrientationConfig | None = None
    # None only for samples, which then keep their own times.
    timing: TimingConfig | None = None
    # None: samples are smoothed within the defaults, waypoints interpolated exactly.
    smoothing: SmoothingConfig | None = None
    start_pose: Annotated[tuple[float, float, float], BeforeValidator(_pose)] | None = None  # simulator only
    start_steering: (
        Annotated[tuple[float, ...], BeforeValidator(vector("a list of 1 to 64 angles", None, ANGLE, WHEELS[1]))]
        | None
    ) = None
    _source: str = PrivateAttr("<dict>")
    _lines: dict[Loc, int] = PrivateAttr(default_factory=dict)

    @field_validator("orientation", "timing", "smoothing", mode="before")
    @classmethod
    def _not_null(cls, value: Any, info: ValidationInfo) -> Any:
        """`orientation: null` is refused as a robot file's `control: null` is (leave the key out for its default)."""
        if value is None:
            raise invalid(f"must be a mapping of keys, got None (leave `{info.field_name}` out for its default)")
        return value

    @model_validator(mode="after")
    def _defaults_of_path(self, info: ValidationInfo) -> TrajectoryConfig:
        if not isinstance(self.path, SamplesPath):
            if self.timing is None:
                raise invalid("required key is missing (only samples may leave it out)", "timing")
            if self.orientation is None:
                self.orientation = OrientationConfig()
        self._source = source(info)
        self._lines = lines_of(info)
        return self

    @property
    def source(self) -> str:
        """The file this trajectory was read from."""
        return self._source

    def error(self, key: str, message: str) -> ConfigError:
        """A problem found after validation (building the reference, pairing with a robot), at `key` (dotted
        as `orientation.center`) or, where the file lacks it, at the mapping that would hold it."""
        return ConfigError(self.source, message, key, locate(self._lines, tuple(key.split("."))), TRAJECTORY_FILE)


def shipped_trajectories() -> list[str]:
    """Names of the trajectory files shipped in trajectories/."""
    return shipped(TRAJECTORIES_PACKAGE)


def trajectory_from_dict(data: dict, source: str = "<dict>", base_dir: Path | None = None) -> TrajectoryConfig:
    """Validate trajectory data as a trajectory file's; samples files are relative to `base_dir` (default cwd)."""
    return validate(TrajectoryConfig, data, source, TRAJECTORY_FILE, {}, PATH_TYPES, base_dir=base_dir)


def load_trajectory(ref: str | Path) -> TrajectoryConfig:
    """A trajectory file: a path, or the name of a shipped trajectory ("quick-slalom")."""
    path = resolve(ref, TRAJECTORIES_PACKAGE, TRAJECTORY_FILE)
    data, lines = read_yaml(path, TRAJECTORY_FILE)
    return validate(TrajectoryConfig, data, str(path), TRAJECTORY_FILE, lines, PATH_TYPES, base_dir=path.parent)

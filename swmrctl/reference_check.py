"""`swmrctl check` (run_check) and the fastest feasible duration of a trajectory file for a robot (fastest_duration):
swmrctl.feasibility's check, on the files."""

from __future__ import annotations

import json
import math
from pathlib import Path

from .config import ConfigError, RobotConfig, TrajectoryConfig, load_robot, load_trajectory
from .errors import BadInput
from .feasibility import QUANTITIES, check
from .trajectory import build_reference


def fastest_duration(robot_config: RobotConfig, trajectory_config: TrajectoryConfig, margin: float | None = None) -> float:
    """The shortest duration [s] in which the robot's wheels can follow the trajectory file's path with its
    profile, scaled uniformly in time (a `smooth` profile keeps its ramp's share of the duration), within the limits
    less `margin` (default the robot's nmpc.bound_margin). For `profile: fastest`, that timing's duration.
    Raises ConfigError for a file that gives no reference."""
    reference = build_reference(trajectory_config, robot_config)
    return check(robot_config, reference, margin=margin, start_steering=trajectory_config.start_steering).fastest_duration_s


def retimed(trajectory_config: TrajectoryConfig, duration: float) -> TrajectoryConfig:
    """The trajectory file with its timing scaled uniformly to `duration` (a smooth profile's ramp keeps its share
    of the duration): what fastest_duration measures, e.g. retimed(t, 1.1 * fastest_duration(r, t)) is feasible
    with 10 % to spare. Not for `profile: fastest` or samples keeping their own times (no `timing`)."""
    timing = trajectory_config.timing
    if timing is None or timing.profile == "fastest":
        raise ValueError("only a timing with a duration can be scaled")
    scale = duration / timing.duration
    update = {"duration": duration} | ({"ramp": timing.ramp * scale} if timing.ramp is not None else {})
    return trajectory_config.model_copy(update={"timing": timing.model_copy(update=update)})


def run_check(robot_ref: str, trajectory_ref: str, json_file=None, margin: float | None = None) -> tuple[str, bool]:
    """`swmrctl check`: (the report's text, feasible); writes `json_file` if given. Raises BadInput for bad input."""
    if margin is not None and not (math.isfinite(margin) and 0 <= margin < 0.5):
        raise BadInput(f"--margin must be a number in [0, 0.5), got {margin}")
    try:
        robot = load_robot(robot_ref)
        trajectory = load_trajectory(trajectory_ref)
        if trajectory.start_steering is not None and len(trajectory.start_steering) != robot.n:
            raise trajectory.error("start_steering", f"has {len(trajectory.start_steering)} angles but robot "
                                                     f"'{robot.name}' has {robot.n} wheels")
        reference = build_reference(trajectory, robot)
    except ConfigError as exc:
        raise BadInput(str(exc)) from exc
    found = check(robot, reference, margin=margin, start_steering=trajectory.start_steering)
    result = found.as_json()
    result["deviation"] = reference.deviation
    if json_file is not None:
        try:
            Path(json_file).write_text(json.dumps(result, indent=2) + "\n")
        except OSError as exc:
            raise BadInput(f"--json {json_file}: cannot be written: {exc.strerror or exc}") from exc
    lines = [f"{robot.name} / {trajectory.name}: {reference.duration:.2f} s", found.describe()]
    peaks = ", ".join(f"{q} {found.peak[q]:.0%}" for q in QUANTITIES)
    lines.append(f"largest share of each limit (less the bound margin {found.margin:g}): {peaks}")
    if reference.deviation is not None:
        lines.append("largest deviation from the given points: " + ", ".join(
            f"{v:.4f} {'m' if k == 'position_m' else 'rad'}" for k, v in reference.deviation.items()))
    return "\n".join(lines), found.feasible

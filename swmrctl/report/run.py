"""One run folder, as `swmrctl track --out DIR` writes it: summary.json and log.csv.

The report reads nothing else, so everything it draws must be checkable here: a folder that is missing,
empty or corrupt raises `RunFolderError` naming the folder, the file and the key, column or line at fault.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..run.log_schema import (LIMIT_KEYS, LOG_FILE, SUMMARY_FILE, TRACKING_KEYS, TRACKING_TRUE, TRUE_POSE_COLUMNS,
                              LogError, read_log)

# The true pose "differs" from the one the controller was fed when they are further apart than this [m, rad].
TRUTH_TOLERANCE = 1e-6


class RunFolderError(Exception):
    """A run folder that is missing, empty or corrupt; str() is one paragraph naming the folder and the
    file, key or column at fault."""


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no single truth value
class Run:
    """A run as recorded: its summary, its wheel geometry and limits, and the log's columns (NaN = empty cell)."""

    folder: Path
    name: str
    summary: dict
    wheels: np.ndarray  # (n, 2) steering joints S_i in the base frame, (b_i, a_i) = (forward, left) [m]
    caster_offset: float  # d [m]
    wheel_radius: float  # r [m]
    limits: dict[str, tuple[float, float]]  # drive_velocity, drive_acceleration, steer_velocity: (min, max)
    state: np.ndarray  # FSM state name per step
    columns: dict[str, np.ndarray]  # every numeric column of log.csv, by header name

    @property
    def n_wheels(self) -> int:
        return len(self.wheels)

    @property
    def robot(self) -> str:
        return self.summary["robot"]

    @property
    def trajectory(self) -> str:
        return self.summary["trajectory"]

    @property
    def solver(self) -> str:
        return self.summary["solver"]

    @property
    def target(self) -> str:
        """What the run drove (sim, mujoco, a robot); '' when the summary does not say."""
        target = self.summary.get("target")
        return target if isinstance(target, str) else ""

    @property
    def setting(self) -> str:
        """The target and what made it other than its default (summary.json's `provenance.target_settings`), e.g.
        `sim (steer lag 0.05, latency steps 1)`; the target alone when nothing did or the summary does not say."""
        provenance = self.summary.get("provenance")
        changed = provenance.get("target_settings") if isinstance(provenance, dict) else None
        if not isinstance(changed, dict) or not changed:
            return self.target
        words = ", ".join(f"{name.replace('_', ' ')} {value}" for name, value in changed.items())
        return f"{self.target} ({words})"

    @property
    def rate_hz(self) -> float:
        return float(self.summary["rate_hz"])

    @property
    def tracking(self) -> dict[str, float]:
        """The paper's Table II quantities over Moving (NaN when the run never reached Moving)."""
        return {key: _nan_if_none(self.summary["tracking"][key]) for key in TRACKING_KEYS}

    @property
    def tracking_true(self) -> dict[str, float] | None:
        """The same errors of the true pose, when the target knew it (summary.json's tracking_true)."""
        if TRACKING_TRUE not in self.summary:
            return None
        return {key: _nan_if_none(self.summary[TRACKING_TRUE][key]) for key in TRACKING_KEYS}

    @property
    def true_pose(self) -> np.ndarray | None:
        """(steps, 3): x_true, y_true, theta_true, when the target knew the true pose; else None."""
        if TRUE_POSE_COLUMNS[0] not in self.columns:
            return None
        return np.column_stack([self.columns[name] for name in TRUE_POSE_COLUMNS])

    @property
    def truth_differs(self) -> bool:
        """Whether the true pose is known and differs from the pose the controller was fed (noise, odometry)."""
        truth = self.true_pose
        if truth is None:
            return False
        fed = np.column_stack([self.columns[name] for name in ("x", "y", "theta")])
        return bool(np.max(np.abs(truth - fed)) > TRUTH_TOLERANCE)

    def true_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """e_p and e_theta of the true pose against the reference at every step (NaN where there is none)."""
        x, y, theta = self.true_pose.T
        e_p = np.hypot(x - self.columns["x_ref"], y - self.columns["y_ref"])
        heading = theta - self.columns["theta_ref"]
        return e_p, np.abs(np.arctan2(np.sin(heading), np.cos(heading)))  # |wrap(θ − θ_ref)|, as log.csv's e_theta

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    def per_wheel(self, prefix: str) -> np.ndarray:
        """(steps, n) array of beta, steer_rate or drive_velocity, column i-1 for wheel i."""
        return np.column_stack([self.columns[f"{prefix}_{i}"] for i in range(1, self.n_wheels + 1)])


def load_run(run_dir: Path) -> Run:
    """Read and check a run folder (summary.json and log.csv only)."""
    folder = Path(run_dir)
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise RunFolderError(f"Run folder {folder} {what}; give a folder written by `swmrctl track --out DIR`.")
    summary = _read_summary(folder)
    wheels, caster_offset, wheel_radius = _geometry(folder, summary)
    state, columns = _read_log(folder, n_wheels=len(wheels))
    return Run(
        folder=folder,
        name=folder.resolve().name,
        summary=summary,
        wheels=wheels,
        caster_offset=caster_offset,
        wheel_radius=wheel_radius,
        limits={key: _limit(folder, summary, key) for key in LIMIT_KEYS},
        state=state,
        columns=columns,
    )


def _fault(folder: Path, file: str, problem: str) -> RunFolderError:
    return RunFolderError(
        f"Run folder {folder}: {file} {problem}. The report reads only summary.json and log.csv as written by "
        f"`swmrctl track --out DIR`; re-run the track command or point to another folder."
    )


def _nan_if_none(value) -> float:
    return math.nan if value is None else float(value)


# --- summary.json ---------------------------------------------------------------------------------------


def _read_summary(folder: Path) -> dict:
    path = folder / SUMMARY_FILE
    if not path.is_file():
        raise _fault(folder, SUMMARY_FILE, "is missing")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise _fault(folder, SUMMARY_FILE, f"is not valid JSON (line {error.lineno}, column {error.colno}: "
                                           f"{error.msg})") from None
    except UnicodeDecodeError:
        raise _fault(folder, SUMMARY_FILE, "is not UTF-8 text") from None
    if not isinstance(summary, dict):
        raise _fault(folder, SUMMARY_FILE, "does not hold a JSON object")
    for key in ("robot", "trajectory", "solver"):
        if not isinstance(_key(folder, summary, key), str):
            raise _fault(folder, SUMMARY_FILE, f"key '{key}' is not a string")
    if not _key(folder, summary, "rate_hz", number=True) > 0:
        raise _fault(folder, SUMMARY_FILE, "key 'rate_hz' is not positive")
    for section in ("tracking", *([TRACKING_TRUE] if TRACKING_TRUE in summary else [])):
        for key in TRACKING_KEYS:
            _key(folder, summary, f"{section}.{key}", number=True, nullable=True)
    return summary


def _key(folder: Path, summary: dict, dotted: str, number: bool = False, nullable: bool = False):
    """summary['a']['b'] for 'a.b', checked to be a finite number when asked."""
    value = summary
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise _fault(folder, SUMMARY_FILE, f"has no key '{dotted}'")
        value = value[part]
    if number and not (nullable and value is None) and not _is_finite_number(value):
        raise _fault(folder, SUMMARY_FILE, f"key '{dotted}' is {value!r}, not a finite number")
    return value


def _is_finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _geometry(folder: Path, summary: dict) -> tuple[np.ndarray, float, float]:
    wheels = _key(folder, summary, "geometry.wheels")
    if not (isinstance(wheels, list) and len(wheels) >= 2
            and all(isinstance(w, list) and len(w) == 2 and all(map(_is_finite_number, w)) for w in wheels)):
        raise _fault(folder, SUMMARY_FILE, "key 'geometry.wheels' is not a list of two or more [x, y] pairs")
    caster_offset = _key(folder, summary, "geometry.caster_offset", number=True)
    wheel_radius = _key(folder, summary, "geometry.wheel_radius", number=True)
    if caster_offset < 0 or wheel_radius <= 0:
        raise _fault(folder, SUMMARY_FILE, "has a negative caster offset or a non-positive wheel radius "
                                           "under 'geometry'")
    return np.asarray(wheels, dtype=float), float(caster_offset), float(wheel_radius)


def _limit(folder: Path, summary: dict, key: str) -> tuple[float, float]:
    """[min, max], or a number meaning ±value as in the robot file."""
    value = _key(folder, summary, f"limits.{key}")
    if _is_finite_number(value):
        value = [-value, value]
    if not (isinstance(value, list) and len(value) == 2 and all(map(_is_finite_number, value))
            and value[0] < value[1]):
        raise _fault(folder, SUMMARY_FILE, f"key 'limits.{key}' is {value!r}, not a [min, max] pair with min < max")
    return float(value[0]), float(value[1])


# --- log.csv --------------------------------------------------------------------------------------------


def _read_log(folder: Path, n_wheels: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    try:
        return read_log(folder / LOG_FILE, n_wheels)
    except LogError as error:
        raise _fault(folder, LOG_FILE, str(error)) from None

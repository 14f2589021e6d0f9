"""One run folder, as `swmrctl track --out DIR` writes it: summary.json and log.csv.

The report reads nothing else, so everything it draws must be checkable here: a folder that is missing,
empty or corrupt raises `RunFolderError` naming the folder, the file and the key, column or line at fault.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SUMMARY_FILE = "summary.json"
LOG_FILE = "log.csv"

# The FSM's states (paper Fig. 4), in the order a run visits them.
STATES = ("NoICR", "Ready", "Starting", "Moving", "Stopping")

# Per-step columns the report draws; beta_i, steer_rate_i and drive_velocity_i come on top, one per wheel.
LOG_COLUMNS = (
    "t", "state", "x", "y", "theta", "x_ref", "y_ref", "theta_ref", "v1", "omega", "a", "a_omega", "omega1",
    "step_ms", "solver_ms", "kappa", "icr_x", "icr_y", "e_p", "e_theta",
)
WHEEL_COLUMN_PREFIXES = ("beta", "steer_rate", "drive_velocity")
TRACKING_KEYS = ("e_p_avg", "e_p_max", "e_theta_avg", "e_theta_max")
LIMIT_KEYS = ("drive_velocity", "drive_acceleration", "steer_velocity")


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
    def rate_hz(self) -> float:
        return float(self.summary["rate_hz"])

    @property
    def tracking(self) -> dict[str, float]:
        """The paper's Table II quantities over Moving (NaN when the run never reached Moving)."""
        return {key: _nan_if_none(self.summary["tracking"][key]) for key in TRACKING_KEYS}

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
    for key in TRACKING_KEYS:
        _key(folder, summary, f"tracking.{key}", number=True, nullable=True)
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
    path = folder / LOG_FILE
    if not path.is_file():
        raise _fault(folder, LOG_FILE, "is missing")
    try:
        with path.open(newline="", encoding="utf-8") as file:
            rows = list(csv.reader(file))
    except (UnicodeDecodeError, csv.Error) as error:
        raise _fault(folder, LOG_FILE, f"cannot be read as CSV ({error})") from None
    if not rows:
        raise _fault(folder, LOG_FILE, "is empty")
    header = [name.strip() for name in rows[0]]
    _check_header(folder, header, n_wheels)
    body = rows[1:]
    if not body:
        raise _fault(folder, LOG_FILE, "has a header but no control steps")

    state = []
    values = np.full((len(body), len(header)), np.nan)
    state_at = header.index("state")
    for row_index, row in enumerate(body):
        line = row_index + 2
        if len(row) != len(header):
            raise _fault(folder, LOG_FILE, f"line {line} has {len(row)} cells, the header has {len(header)}")
        for column, cell in enumerate(row):
            cell = cell.strip()
            if column == state_at:
                if cell not in STATES:
                    raise _fault(folder, LOG_FILE, f"line {line}, column 'state': '{cell}' is not one of "
                                                   f"{', '.join(STATES)}")
                state.append(cell)
            elif cell:
                try:
                    values[row_index, column] = float(cell)
                except ValueError:
                    raise _fault(folder, LOG_FILE, f"line {line}, column '{header[column]}': '{cell}' is not "
                                                   f"a number") from None

    columns = {name: values[:, i] for i, name in enumerate(header) if name != "state"}
    t = columns["t"]
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise _fault(folder, LOG_FILE, "column 't' has empty, non-finite or decreasing times")
    for name in ("x", "y", "theta"):  # the measured pose exists at every step, whatever the state
        empty = np.flatnonzero(~np.isfinite(columns[name]))
        if len(empty):
            raise _fault(folder, LOG_FILE, f"line {empty[0] + 2}, column '{name}': the pose is empty or not finite")
    return np.asarray(state), columns


def _check_header(folder: Path, header: list[str], n_wheels: int) -> None:
    duplicated = sorted({name for name in header if header.count(name) > 1})
    if duplicated:
        raise _fault(folder, LOG_FILE, f"repeats column(s) {', '.join(duplicated)}")
    wheel_columns = [f"{prefix}_{i}" for prefix in WHEEL_COLUMN_PREFIXES for i in range(1, n_wheels + 1)]
    missing = [name for name in (*LOG_COLUMNS, *wheel_columns) if name not in header]
    if missing:
        raise _fault(folder, LOG_FILE, f"lacks column(s) {', '.join(missing)} (summary.json's geometry has "
                                       f"{n_wheels} wheels)")
    extra_wheel = [f"{prefix}_{n_wheels + 1}" for prefix in WHEEL_COLUMN_PREFIXES
                   if f"{prefix}_{n_wheels + 1}" in header]
    if extra_wheel:
        raise _fault(folder, LOG_FILE, f"has column(s) {', '.join(extra_wheel)} but summary.json's geometry "
                                       f"has only {n_wheels} wheels")

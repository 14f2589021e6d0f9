"""What a run folder holds, as both its writer (`swmrctl.run`) and its reader (the report) see it.

log.csv has one row per control step, with the columns of `log_columns(n)`: the step's time and FSM
state, the measured and the reference pose, the reduced state and input, each wheel's commanded beta_i,
steering rate and drive velocity, then timings and diagnostics. An empty cell is a value that does not
exist at that step (no ICR, no solver call). summary.json's keys that the reader checks are named here too.

The control step's time (`step_ms`: from the measurement to the clamped command) is split into phases with one
name each in log.csv (`stg_ms`, `linearise_ms`, `solve_ms`, Moving steps only; rest is step_ms less them),
summary.json's `timing_ms` (`stg_p50`, `linearise_p50`, `solve_p50`/`solve_p99`, `rest_p50`, over the Moving
steps) and `swmrctl bench`. Every phase runs after this step's measurement chi_k and depends on it:

- stg: state trajectory generation: the reference at the NMPC's nodes, Algorithm 1 from chi_k, the previous plan
  shifted to now with node 0 set to chi_k, the OCP parameters packed;
- linearise: the backend's QP data at that point (see `solvers.base.Solution.linearise_ms`);
- solve: the backend's QP or NLP solve (linearise and solve both sum the extra iterations the NMPC runs when
  the first period's commands exceed a limit);
- rest: the step less the three: the FSM and its stop rules, the v_1S/omega estimate, the check of the first
  commands against the limits, the wheel commands of the input, the clamp to the limits.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..interfaces import State

SUMMARY_FILE = "summary.json"
LOG_FILE = "log.csv"

# Before the wheel columns: time, FSM state, pose, reference pose, v_1S, omega and u = (a, a_omega, omega_1).
STEP_COLUMNS = ("t", "state", "x", "y", "theta", "x_ref", "y_ref", "theta_ref", "v1", "omega", "a", "a_omega", "omega1")
# One column per wheel and prefix, `beta_1`..`beta_n` and so on: what each wheel was commanded.
WHEEL_COLUMN_PREFIXES = ("beta", "steer_rate", "drive_velocity")
# After the wheel columns.
DIAGNOSTIC_COLUMNS = (
    "step_ms", "solve_ms", "kappa", "icr_x", "icr_y", "slip", "slack", "stg_ms", "linearise_ms", "e_p", "e_theta",
)
# Last, only from a target that knows the true pose of the base (the simulators): that pose, theta continuous.
TRUE_POSE_COLUMNS = ("x_true", "y_true", "theta_true")
# The columns every reader may rely on (with the wheel columns); the others may be absent from a log.
REQUIRED_COLUMNS = (
    *STEP_COLUMNS, "step_ms", "solve_ms", "kappa", "icr_x", "icr_y", "e_p", "e_theta",
)

STATE_NAMES = tuple(state.value for state in State)

# An ICR further than this from the base is at infinity: log.csv's icr_x, icr_y cells are empty [m].
ICR_AT_INFINITY = 1000.0

# summary.json: the tracking errors over Moving (paper Table II) and the wheel limits, each a [min, max] pair.
TRACKING_KEYS = ("e_p_avg", "e_p_max", "e_theta_avg", "e_theta_max")
LIMIT_KEYS = ("drive_velocity", "drive_acceleration", "steer_velocity")
# summary.json: the same errors of the true pose, beside those of the pose the controller was fed (`tracking`,
# `final`), only from a target that knows the true pose.
TRACKING_TRUE = "tracking_true"
FINAL_TRUE = "final_true"
# summary.json: the name of the FSM rule that ended Moving (null: the run never reached Moving).
MOVING_ENDED_BY = "moving_ended_by"


def wheel_columns(n: int) -> list[str]:
    return [f"{prefix}_{i}" for prefix in WHEEL_COLUMN_PREFIXES for i in range(1, n + 1)]


def log_columns(n: int, true_pose: bool = False) -> list[str]:
    """The header of the log.csv of an n-wheeled robot, in order; with the true pose's columns when known."""
    return [*STEP_COLUMNS, *wheel_columns(n), *DIAGNOSTIC_COLUMNS, *(TRUE_POSE_COLUMNS if true_pose else ())]


class LogError(Exception):
    """A log.csv that is missing or corrupt; str() says what is wrong, to follow the file's name."""


def read_log(path: Path, n_wheels: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The FSM state of every step and every numeric column of a log.csv by name (NaN = empty cell)."""
    path = Path(path)
    if not path.is_file():
        raise LogError("is missing")
    try:
        with path.open(newline="", encoding="utf-8") as file:
            rows = list(csv.reader(file))
    except (UnicodeDecodeError, csv.Error) as error:
        raise LogError(f"cannot be read as CSV ({error})") from None
    if not rows:
        raise LogError("is empty")
    header = [name.strip() for name in rows[0]]
    _check_header(header, n_wheels)
    body = rows[1:]
    if not body:
        raise LogError("has a header but no control steps")

    state = []
    values = np.full((len(body), len(header)), np.nan)
    state_at = header.index("state")
    for row_index, row in enumerate(body):
        line = row_index + 2
        if len(row) != len(header):
            raise LogError(f"line {line} has {len(row)} cells, the header has {len(header)}")
        for column, cell in enumerate(row):
            cell = cell.strip()
            if column == state_at:
                if cell not in STATE_NAMES:
                    raise LogError(f"line {line}, column 'state': '{cell}' is not one of {', '.join(STATE_NAMES)}")
                state.append(cell)
            elif cell:
                try:
                    values[row_index, column] = float(cell)
                except ValueError:
                    raise LogError(f"line {line}, column '{header[column]}': '{cell}' is not a number") from None

    columns = {name: values[:, i] for i, name in enumerate(header) if name != "state"}
    t = columns["t"]
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise LogError("column 't' has empty, non-finite or decreasing times")
    true_pose = [name for name in TRUE_POSE_COLUMNS if name in columns]
    if true_pose and len(true_pose) < len(TRUE_POSE_COLUMNS):
        missing = [name for name in TRUE_POSE_COLUMNS if name not in columns]
        raise LogError(f"has column(s) {', '.join(true_pose)} of the true pose but lacks {', '.join(missing)}")
    for name in ("x", "y", "theta", *true_pose):  # the pose (and the truth, when known) exists at every step
        empty = np.flatnonzero(~np.isfinite(columns[name]))
        if len(empty):
            raise LogError(f"line {empty[0] + 2}, column '{name}': the pose is empty or not finite")
    return np.asarray(state), columns


def _check_header(header: list[str], n_wheels: int) -> None:
    duplicated = sorted({name for name in header if header.count(name) > 1})
    if duplicated:
        raise LogError(f"repeats column(s) {', '.join(duplicated)}")
    missing = [name for name in (*REQUIRED_COLUMNS, *wheel_columns(n_wheels)) if name not in header]
    if missing:
        raise LogError(f"lacks column(s) {', '.join(missing)} (summary.json's geometry has {n_wheels} wheels)")
    extra_wheel = [f"{prefix}_{n_wheels + 1}" for prefix in WHEEL_COLUMN_PREFIXES
                   if f"{prefix}_{n_wheels + 1}" in header]
    if extra_wheel:
        raise LogError(f"has column(s) {', '.join(extra_wheel)} but summary.json's geometry has only {n_wheels} wheels")


def deadline_misses(step_ms, period_s: float) -> int:
    """Control steps whose wall time (log.csv's step_ms) exceeded the control period (summary.json's
    `timing.deadline_misses`; the report's step-time figures draw the period)."""
    step_ms = np.asarray(step_ms, float)
    return int(np.sum(step_ms[np.isfinite(step_ms)] > 1e3 * period_s))


def dotted_value(data, key: str):
    """The value at a dotted key (`nmpc.horizon`) of nested mappings, None where it is not set."""
    node = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node

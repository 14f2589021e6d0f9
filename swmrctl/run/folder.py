"""The run folder on disk (docs/files.md, "Run folder"): checked before anything moves, made (or replaced whole)
when the run starts, log.csv written as the run goes, summary.json last, whether the run succeeded or failed.

log.csv is streamed: each step's row is formatted when it happens and the rows go to the file about once a
second (FLUSH_INTERVAL), so that the log never stays in memory and a run cut short keeps what it ran. A write
that fails (a full disk) ends the run (swmrctl.run.loop.LogWriteFailed: the robot is brought to rest); the file is cut
back to its last whole row, and the summary covers the rows it holds.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import BadInput, RunFailed
from .log_schema import ICR_AT_INFINITY, LOG_FILE, SUMMARY_FILE, TRUE_POSE_COLUMNS, log_columns
from .loop import LogWriteFailed, StepRow

FLUSH_INTERVAL = 1.0  # s between writes of log.csv
FORMAT_BATCH = 64  # steps formatted together (their ICRs in one batch), as the run goes
ROBOT_COPY, TRAJECTORY_COPY = "robot.yaml", "trajectory.yaml"
# What makes a folder a run folder (one that --force may replace): every run folder has its input copies.
RUN_FOLDER_FILES = (SUMMARY_FILE, LOG_FILE, ROBOT_COPY)
NAME_PART = 64  # characters of each name in a run folder's name


# A formatted number's trailing zeros (and its point, when nothing follows it but zeros): 0.500000000 -> 0.5,
# 2.000000000 -> 2.0; and what "%f" makes of a number that is not finite (an empty cell).
_TRAILING_ZEROS = re.compile(r"(\.[0-9]*?[0-9])0+(?=,|\r|$)")
_NOT_FINITE = re.compile(r"-?(?:nan|inf)(?=,|\r|$)")


def _tidy(text: str) -> str:
    return _NOT_FINITE.sub("", _TRAILING_ZEROS.sub(r"\1", text))


# Every cell of a log.csv row by its column (log_schema.log_columns: the one place their order is written), as an
# expression of the step: its info `i`, its row `r`, the lists below; a wheel column `<prefix>_<k>` is item k - 1 of
# the prefix's list, a true-pose column item j of `truth`.
_CELLS = {"t": "r.t", "state": "i.state.value", "x": "chi[0]", "y": "chi[1]", "theta": "chi[2]", "x_ref": "ref[0]",
          "y_ref": "ref[1]", "theta_ref": "ref[2]", "v1": "chi[4]", "omega": "chi[5]", "a": "u[0]",
          "a_omega": "u[1]", "omega1": "u[2]", "step_ms": "r.step_ms", "solve_ms": "i.solve_ms", "kappa": "i.kappa",
          "icr_x": "icr[0]", "icr_y": "icr[1]", "slip": "r.slip", "slack": "i.slack", "stg_ms": "i.stg_ms",
          "linearise_ms": "i.linearise_ms", "e_p": "e_p", "e_theta": "e_theta",
          **{name: f"truth[{j}]" for j, name in enumerate(TRUE_POSE_COLUMNS)}}
_WHEEL_LISTS = {"beta": "r.cmd.beta", "steer_rate": "r.cmd.steer_rate", "drive_velocity": "r.cmd.drive_velocity"}


class _RowCells:
    """A step's row of log.csv of an n-wheeled robot as the numbers of its cells (NaN: an empty cell), in the
    order of log_schema.log_columns: one function made once from _CELLS in that order (a row is formatted for
    every step, so it is one tuple expression, not a lookup per cell)."""

    def __init__(self, n: int, truth: bool):
        self.columns = log_columns(n, true_pose=truth)
        cells = []
        for name in self.columns:
            prefix, _, k = name.rpartition("_")
            cells.append(_CELLS[name] if name in _CELLS else f"{prefix}[{int(k) - 1}]")
        lists = "".join(f"    {prefix} = {source}.tolist()\n" for prefix, source in _WHEEL_LISTS.items())
        source = ("def values(r, e_p, e_theta, icr):\n    i = r.info\n    chi, ref, u = i.chi.tolist(), "
                  "i.ref_pose.tolist(), i.u.tolist()\n" + lists
                  + ("    truth = r.true_pose.tolist()\n" if truth else "")
                  + f"    return ({', '.join(cells)},)\n")
        namespace: dict = {}
        exec(compile(source, f"<log.csv row of {n} wheels>", "exec"), namespace)
        self.values = namespace["values"]

    def format(self) -> str:
        """The "%" format of a row: every number with 9 decimals (tidied when the rows are written: `_tidy`), the
        state's name as it is."""
        return ",".join("%s" if name == "state" else "%.9f" for name in self.columns) + "\r\n"


def _near(icr: np.ndarray, steps: list) -> list:
    """The ICRs as lists, NaN (empty cells) where one lies more than ICR_AT_INFINITY from the step's base."""
    base = np.array([row.info.chi[:2] for row, _, _ in steps], float)
    with np.errstate(invalid="ignore"):
        far = np.hypot(*(icr - base).T) > ICR_AT_INFINITY
    icr = icr.copy()
    icr[far] = np.nan
    return icr.tolist()


class LogWriter:
    """log.csv of an n-wheeled robot, row by row (swmrctl.run.loop.LogSink). `rows`: the rows on disk; `error`: why
    a write failed (None: none did). `icr`: the ICR in the world of each of a list of steps, NaN where there is
    none (swmrctl.run.loop.icr_world), asked for a second's worth of steps at a time; None: the ICR columns empty."""

    def __init__(self, path: Path, n: int, icr: Callable[[list[StepRow]], np.ndarray] | None = None):
        self.path, self.n, self.icr = path, n, icr
        self._steps: list[tuple[StepRow, float, float]] = []  # the rows not yet formatted (flush)
        self._file = open(path, "wb", buffering=0)  # unbuffered: every write, and every error, is this class's
        self._buffer = io.StringIO()
        self._csv = csv.writer(self._buffer)
        self._pending = 0  # rows in the buffer
        self._size = 0  # bytes on disk, whole rows only
        self._cells: _RowCells | None = None  # the rows' cells, with the true pose's or not (known from the first row)
        self._format = ""  # of a row (_RowCells.format)
        self._header = 0  # characters of the buffer that are the header, not rows
        self._flushed_at = time.monotonic()
        self.rows = 0
        self.error: str | None = None

    def write(self, row: StepRow, e_p: float, e_theta: float) -> None:
        if self._cells is None:
            self._cells = _RowCells(self.n, truth=row.true_pose is not None)
            self._csv.writerow(self._cells.columns)
            self._format = self._cells.format()
            self._header = self._buffer.tell()  # the rows after it are tidied when written
        self._steps.append((row, e_p, e_theta))
        self._pending += 1
        if len(self._steps) >= FORMAT_BATCH:
            self._format_steps()
        if time.monotonic() - self._flushed_at >= FLUSH_INTERVAL:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows; raises LogWriteFailed (the file cut back to its last whole row)."""
        if self.error is not None:
            raise LogWriteFailed(self.error)
        self._format_steps()
        text = self._buffer.getvalue()
        data = memoryview((text[:self._header] + _tidy(text[self._header:])).encode("utf-8"))
        try:
            while data:
                data = data[self._file.write(data):]
        except OSError as exc:
            self.error = f"cannot write {self.path} ({exc.strerror or exc})"
            try:
                os.ftruncate(self._file.fileno(), self._size)
            except OSError:
                pass
            raise LogWriteFailed(self.error) from exc
        self._size = self._file.tell()
        self.rows += self._pending
        self._pending = 0
        self._buffer.seek(0)
        self._buffer.truncate()
        self._header = 0
        self._flushed_at = time.monotonic()

    def _format_steps(self) -> None:
        """The rows of the steps written since the last flush, into the buffer: their ICRs in one batch, one "%"
        operation a row; the numbers are tidied when the buffer is written (flush), in one pass."""
        steps, self._steps = self._steps, []
        if not steps:
            return
        nan = (math.nan, math.nan)
        icrs = [nan] * len(steps) if self.icr is None else _near(self.icr([row for row, _, _ in steps]), steps)
        fmt, values, write = self._format, self._cells.values, self._buffer.write
        for (row, e_p, e_theta), icr in zip(steps, icrs):
            write(fmt % values(row, e_p, e_theta, icr))

    def close(self) -> None:
        """Write what is buffered and close; never raises (see `rows` and `error`)."""
        try:
            if self.error is None:
                self.flush()
        except LogWriteFailed:
            pass
        finally:
            self._file.close()


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


class RunFolder:
    """One run's folder. `check` before anything moves (BadInput: a file, an existing folder without `replace`, a
    folder that cannot be written); `start` when the run starts (an existing run folder replaced whole, the input
    copies, the log); `finish` with the summary; `abandon` when the run never started."""

    def __init__(self, path: Path, *, replace: bool = False, what: str | None = None):
        self.path = Path(path)
        self.replace = replace
        self.what = what or f"run folder {self.path}"  # for messages: `--out DIR`, or the folder
        self._created: list[Path] = []  # folders that `check` made (abandon removes them again)
        self.log: LogWriter | None = None

    def check(self) -> None:
        path, what = self.path, self.what
        if any(ord(c) < 32 or ord(c) == 127 for c in str(path)):
            raise BadInput(f"{what} has a control character (a newline?) in its name: give a folder name without one")
        try:
            path.exists()
        except OSError as exc:  # a name longer than the file system takes (ENAMETOOLONG), ...
            raise BadInput(f"{what} cannot be written: {exc.strerror or exc}") from None
        if path.exists() and not path.is_dir():
            raise BadInput(f"{what} is a file, not a folder: give a folder for the run")
        if path.is_dir() and any(path.iterdir()):
            if not self.replace:
                raise BadInput(f"{what} already exists and is not empty: give a new folder, or add --force to "
                               "replace it whole")
            if not any((path / name).exists() for name in RUN_FOLDER_FILES):
                raise BadInput(f"{what} is not a run folder (it has none of {', '.join(RUN_FOLDER_FILES)}): "
                               "--force replaces only a run folder")
        try:
            missing = [p for p in (path, *path.parents) if not p.exists()]
            for folder in reversed(missing):
                folder.mkdir()
                self._created.append(folder)
            with tempfile.TemporaryFile(dir=path):  # a probe: the folder takes files
                pass
        except OSError as exc:
            self.abandon()
            raise BadInput(f"{what} cannot be written: {exc.strerror or exc}") from None

    def start(self, inputs: dict[str, Path], n: int,
              icr: Callable[[list[StepRow]], np.ndarray] | None = None) -> LogWriter:
        """Empty the folder (`replace`), copy the inputs (name in the folder -> file) and open the log (`icr`: as
        LogWriter's)."""
        try:
            if self.replace and any(self.path.iterdir()):
                shutil.rmtree(self.path)
                self.path.mkdir()
            for name, src in inputs.items():
                shutil.copyfile(src, self.path / name)
            self.log = LogWriter(self.path / LOG_FILE, n, icr)
        except OSError as exc:
            raise BadInput(f"{self.what} could not be prepared: {exc}; nothing was commanded") from None
        return self.log

    def finish(self, summary: dict) -> None:
        """summary.json, written whole or not at all; raises RunFailed when it cannot be written."""
        summary = {**summary, "robot_file": ROBOT_COPY, "trajectory_file": TRAJECTORY_COPY}
        text = json.dumps(_json_safe(summary), indent=2) + "\n"
        partial = self.path / f".{SUMMARY_FILE}.partial"
        try:
            partial.write_text(text, encoding="utf-8")
            os.replace(partial, self.path / SUMMARY_FILE)
        except OSError as exc:
            partial.unlink(missing_ok=True)
            raise RunFailed(f"cannot write {self.path / SUMMARY_FILE} ({exc.strerror or exc}); the robot is at "
                            f"rest, and {self.path / LOG_FILE} holds {self.log.rows if self.log else 0} steps") from None

    def abandon(self) -> None:
        """Remove the folders `check` made, if they are still empty (the run never started)."""
        for folder in reversed(self._created):
            try:
                folder.rmdir()
            except OSError:
                break
        self._created = []


def safe_name(name: str) -> str:
    """`name` as a part of a folder's name: letters, digits, `.`, `_`, `+`, `-` (anything else, `/` and control
    characters among them, becomes `_`), at most NAME_PART characters."""
    return re.sub(r"[^\w.+-]", "_", name)[:NAME_PART] or "_"


def new_run_dir(root: Path, robot: str, trajectory: str, solver: str, target: str) -> Path:
    """A folder under `root` that does not exist yet, `<time>-<robot>-<trajectory>-<solver>-<target>` (the names
    made safe: a name never leads out of `root`)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = root / "-".join([stamp, *map(safe_name, (robot, trajectory, solver, target))])
    path, k = base, 1
    while path.exists():
        k += 1
        path = Path(f"{base}-{k}")
    return path

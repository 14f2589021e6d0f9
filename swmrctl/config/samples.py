"""The samples CSV of a `samples` path (a header naming its columns, then one row a sample), read when the reference
is built. Its errors name the CSV file and the line, and the trajectory file that asked for it.

Columns: `x` and `y` always; `t` (or `time`) and `theta` (or `yaw`) optional, in any order. Without times the
rows are a geometric path (a planner's): the trajectory file's `timing` times it. Without a heading the
trajectory file's `orientation` gives it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import SAMPLES_FILE, ConfigError, show
from .trajectory import SamplesPath, TrajectoryConfig
from .values import COORDINATE, DURATION, Range
from .yaml_nodes import read_text

MAX_BYTES = 10_000_000
MAX_ROWS = 100_000  # 1000 s at 100 Hz; the reference's spline needs far fewer: down-sample a longer recording
MAX_FIELD = 1000  # characters of one field: a number needs fewer than 30
TIME = Range(-1e10, 1e10, "s")  # Unix times included
THETA = Range(-1e4, 1e4, "rad")  # unwrapped headings of about 1600 turns
# The header's names of each column, and the range of its values.
COLUMNS = {"t": ("t", "time"), "x": ("x",), "y": ("y",), "theta": ("theta", "yaw")}
RULES = {"t": TIME, "x": COORDINATE, "y": COORDINATE, "theta": THETA}
HEADER_HELP = "x and y, optionally t (or time) and theta (or yaw), e.g. t,x,y,theta or x,y"


@dataclass(frozen=True)
class Samples:
    """The rows of a samples CSV: times (None without a t column), positions (rows, 2), headings (None without a
    theta column), and each row's line in the file."""

    t: np.ndarray | None
    xy: np.ndarray
    theta: np.ndarray | None
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)


def read_samples(trajectory: TrajectoryConfig) -> Samples:
    """The samples of a trajectory with a `samples` path, as in the file.

    Raises ConfigError if the file is missing (naming the trajectory file's `path.file`) or is not a valid
    samples CSV (naming the CSV file and its line), or if it lacks a column the trajectory file does not make up
    for (times without `timing`, naming `timing`).
    """
    samples = trajectory.path
    assert isinstance(samples, SamplesPath)
    path = Path(samples.file)
    if not path.exists() or path.is_dir():
        raise trajectory.error("path.file", f"no such file: {path}")
    table = _parse(path, trajectory.source, retimed=trajectory.timing is not None)
    if table.t is None and trajectory.timing is None:
        raise trajectory.error("timing", f"is required: the samples file {path} has no t column (a geometric "
                                         "path), so its timing must come from the trajectory file")
    return table


def _header(cells: list[str]) -> dict[str, int] | None:
    """The column of each name the header gives, or None when it is not a valid header."""
    names = [c.strip().lower() for c in cells]
    index: dict[str, int] = {}
    for column, aliases in COLUMNS.items():
        found = [k for k, name in enumerate(names) if name in aliases]
        if len(found) > 1:
            return None
        if found:
            index[column] = found[0]
    if "x" not in index or "y" not in index or len(index) != len(names):
        return None
    return index


def _parse(path: Path, trajectory: str, retimed: bool) -> Samples:
    def fail(message: str, line: int | None = None) -> ConfigError:
        return ConfigError(
            path, f"{message} (read for `path.file` of trajectory file {trajectory})", line=line, kind=SAMPLES_FILE
        )

    try:
        text = read_text(path, MAX_BYTES, SAMPLES_FILE)
    except OSError as err:
        raise fail(f"cannot be read: {err}") from None
    except ConfigError as err:
        raise fail(err.message, err.line) from None
    text = text.removeprefix("\ufeff")  # a byte order mark, as spreadsheets write
    rows = []
    for n, line_text in enumerate(text.splitlines(), 1):
        try:
            row = next(csv.reader([line_text]), [])
        except csv.Error as err:  # such as a field beyond the csv module's limit (131 072 characters)
            raise fail(f"cannot be read as CSV: {err}", n) from None
        if any(len(c) > MAX_FIELD for c in row):
            raise fail(f"has a field of {max(map(len, row))} characters, more than {MAX_FIELD}: not a number", n)
        if any(c.strip() for c in row):
            rows.append((n, row))
    index = _header(rows[0][1]) if rows else None
    if index is None:
        got = show(",".join(rows[0][1])) if rows else "an empty file"
        raise fail(f"the first line must be the header: {HEADER_HELP}; got {got}", rows[0][0] if rows else 1)
    width = len(rows[0][1])
    names = sorted(index, key=index.get)
    if len(rows) - 1 > MAX_ROWS:
        raise fail(f"has {len(rows) - 1} rows of samples, more than {MAX_ROWS}", rows[MAX_ROWS + 1][0])
    last_line = rows[-1][0]
    values, lines = [], []
    for number, (line, row) in enumerate(rows[1:], 1):
        try:
            row_values = [float(c) for c in row]
        except ValueError:
            raise fail(f"row {number}: values must be numbers, got {show(','.join(row))}", line) from None
        if len(row_values) != width:
            raise fail(f"row {number}: needs {width} values {','.join(names)}, got {len(row_values)}", line)
        if not all(math.isfinite(v) for v in row_values):
            raise fail(f"row {number}: values must be finite, got {show(','.join(row))}", line)
        for name in names:
            value, rule = row_values[index[name]], RULES[name]
            if value not in rule:
                raise fail(f"row {number}: {name} must be in {rule}, got {value:g}", line)
        values.append(row_values)
        lines.append(line)
    if len(values) < 4:
        raise fail(f"needs at least 4 rows of samples, got {len(values)}", last_line)
    table = np.array(values)
    t = table[:, index["t"]] if "t" in index else None
    theta = table[:, index["theta"]] if "theta" in index else None
    xy = table[:, [index["x"], index["y"]]]
    if t is not None:
        stalls = np.flatnonzero(np.diff(t) <= 0)
        if stalls.size:
            k = int(stalls[0]) + 1
            raise fail(f"row {k + 1}: t must increase strictly, got {t[k]:g} after {t[k - 1]:g}", lines[k])
    pose = xy if theta is None else np.column_stack([xy, theta])
    if np.all(pose == pose[0]):
        raise fail("every row has the same pose: there is no motion to track", last_line)
    if t is not None and not retimed and t[-1] - t[0] not in DURATION:  # the times are the reference's
        span = t[-1] - t[0]
        raise fail(f"spans {span:g} s from the first row to the last, not in {DURATION} (or give `timing`)", last_line)
    return Samples(t, xy, theta, np.array(lines))

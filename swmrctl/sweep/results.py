"""DIR/results.csv and DIR/results.parquet: one row per run, written as runs finish (the CSV a line at a time,
the Parquet file rewritten whole at most every PARQUET_EVERY seconds and at the end), and read back to resume."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

CSV_FILE, PARQUET_FILE = "results.csv", "results.parquet"
PARQUET_EVERY = 5.0  # s
FLOATS = ("duration_ref", "final_e_p", "final_e_theta", "final_true_e_p", "final_true_e_theta", "e_p_avg", "e_p_max",
          "e_theta_avg", "e_theta_max", "e_p_avg_true", "e_theta_avg_true", "min_joint_speed", "slip_max",
          "step_p50_ms", "step_p99_ms", "realtime_factor", "loop_wall_s", "duration_s", "wall_s")
INTS = ("seed", "violations", "flips", "final_approaches", "solver_failures")
BOOLS = ("ok", "feasible")
TEXTS = ("reasons", "failure_class", "failure_classes", "moving_ended_by", "error", "worker", "run_dir", "command")
RESULT_COLUMNS = ("feasible", "duration_ref", "ok", "reasons", "failure_class", "failure_classes", "final_e_p",
                  "final_e_theta", "final_true_e_p", "final_true_e_theta", "e_p_avg", "e_p_max", "e_theta_avg",
                  "e_theta_max", "e_p_avg_true", "e_theta_avg_true", "violations", "flips", "min_joint_speed",
                  "slip_max", "final_approaches", "moving_ended_by", "solver_failures", "step_p50_ms", "step_p99_ms",
                  "realtime_factor", "loop_wall_s", "duration_s", "wall_s", "worker", "run_dir", "error", "command")


def columns_for(override_keys) -> list[str]:
    from .plan import AXES

    return ["run_id", *AXES, *override_keys, *RESULT_COLUMNS]


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


def _typed(column: str, text: str, overrides: set[str]):
    if text == "":
        return None
    if column in FLOATS:
        return float(text)
    if column in INTS:
        return int(float(text))
    if column in BOOLS:
        return text == "True"
    if column in overrides:
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    return text


def read_rows(out: Path) -> list[dict]:
    """The rows of DIR/results.csv, typed."""
    path = Path(out) / CSV_FILE
    if not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        known = set(columns_for(()))
        overrides = {c for c in (reader.fieldnames or []) if c not in known}
        return [{k: _typed(k, v or "", overrides) for k, v in row.items()} for row in reader]


def _parquet_cell(value):
    return json.dumps(value) if isinstance(value, (list, dict)) else value


class Results:
    """The results of a sweep, appended as runs finish."""

    def __init__(self, out: Path, columns: list[str], rows: list[dict]):
        self.out = Path(out)
        self.columns = columns
        self.rows = list(rows)
        self._written = 0.0
        path = self.out / CSV_FILE
        new = not path.is_file() or path.stat().st_size == 0
        if not new:  # resumed: its header must be ours (another spec's columns: written anew)
            with open(path, newline="", encoding="utf-8") as fh:
                header = next(csv.reader(fh), [])
            if header != columns:
                self._rewrite()
                new = False
        self._fh = open(path, "a", newline="", encoding="utf-8")
        self._csv = csv.writer(self._fh)
        if new:
            self._csv.writerow(columns)
            self._fh.flush()

    def _rewrite(self) -> None:
        with open(self.out / CSV_FILE, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(self.columns)
            for row in self.rows:
                writer.writerow([_cell(row.get(c)) for c in self.columns])

    def add(self, row: dict) -> None:
        self.rows.append(row)
        self._csv.writerow([_cell(row.get(c)) for c in self.columns])
        self._fh.flush()
        if time.monotonic() - self._written > PARQUET_EVERY:
            self.write_parquet()

    def write_parquet(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist([{c: _parquet_cell(row.get(c)) for c in self.columns} for row in self.rows])
        partial = self.out / f".{PARQUET_FILE}.partial"
        pq.write_table(table, partial)
        partial.replace(self.out / PARQUET_FILE)
        self._written = time.monotonic()

    def close(self) -> None:
        self.write_parquet()
        self._fh.close()

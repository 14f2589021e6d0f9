"""The log.csv schema: what the writer's header holds is what the reader accepts."""

import csv

import numpy as np
import pytest

from swmrctl.interfaces import State
from swmrctl.run.log_schema import REQUIRED_COLUMNS, LogError, log_columns, read_log


def write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def row(header, t, state):
    return [state if name == "state" else ("" if name == "icr_x" else str(t)) for name in header]


@pytest.mark.parametrize("n", [2, 4])
def test_the_writer_header_is_read_back(tmp_path, n):
    header = log_columns(n)
    assert len(header) == len(set(header))
    assert set(REQUIRED_COLUMNS) <= set(header)
    assert [c for c in header if c.startswith("beta_")] == [f"beta_{i}" for i in range(1, n + 1)]
    path = write(tmp_path / "log.csv", header, [row(header, 0.0, State.READY.value), row(header, 0.5, "Moving")])
    state, columns = read_log(path, n)
    assert state.tolist() == ["Ready", "Moving"]
    assert set(columns) == set(header) - {"state"}
    np.testing.assert_array_equal(columns["t"], [0.0, 0.5])
    assert np.isnan(columns["icr_x"]).all()  # an empty cell is NaN


def test_the_reader_names_what_is_wrong(tmp_path):
    header = log_columns(2)
    with pytest.raises(LogError, match="is missing"):
        read_log(tmp_path / "none.csv", 2)
    with pytest.raises(LogError, match="'Flying' is not one of NoICR, Ready, Starting, Moving, Stopping"):
        read_log(write(tmp_path / "a.csv", header, [row(header, 0.0, "Flying")]), 2)
    with pytest.raises(LogError, match="lacks column\\(s\\) beta_3"):
        read_log(write(tmp_path / "b.csv", header, [row(header, 0.0, "Ready")]), 3)
    with pytest.raises(LogError, match="has column\\(s\\) beta_2"):
        read_log(write(tmp_path / "c.csv", header, [row(header, 0.0, "Ready")]), 1)


def test_the_true_pose_comes_as_three_columns_at_every_step(tmp_path):
    header = log_columns(2, true_pose=True)
    assert header[-3:] == ["x_true", "y_true", "theta_true"] and header[:-3] == log_columns(2)
    _, columns = read_log(write(tmp_path / "log.csv", header, [row(header, 0.0, "Ready")]), 2)
    assert columns["theta_true"].tolist() == [0.0]
    partial = header[:-1]
    with pytest.raises(LogError, match="lacks theta_true"):
        read_log(write(tmp_path / "partial.csv", partial, [row(partial, 0.0, "Ready")]), 2)
    gap = row(header, 0.0, "Ready")
    gap[header.index("y_true")] = ""
    with pytest.raises(LogError, match="column 'y_true'"):
        read_log(write(tmp_path / "gap.csv", header, [gap]), 2)

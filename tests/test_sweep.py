"""`swmrctl sweep` on real Dask clusters: a local one, a `dask scheduler` + `dask worker` started here on
127.0.0.1, an interrupted and resumed sweep, and a small randomized campaign. Short random trajectories and two
workers at most, so that the file takes a few minutes on a busy 2-core machine."""

from __future__ import annotations

import csv
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, invoke, shipped_text, write_file

SWMRCTL = [sys.executable, "-m", "swmrctl"]
SMALL = "{random: {count: 2, seed: 3, size: [0.2, 0.4], infeasible: 0}}"


def rows_of(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def spec(folder: Path, text: str) -> Path:
    return write_file(folder, "spec.yaml", text)


def test_spec_errors_name_file_key_and_line(tmp_path):
    """Bad specs: exit 2, one message naming the spec, the dotted key and the line; nothing runs."""
    cases = [
        ("robots: [tri3]\ntrajectories: [line]\nseeds: [1, x]\n", "key `seeds[1]` (line 3)"),
        ("robots: [tri3]\ntrajectories: [line]\nconditions: {lag: {steer_lagg: 0.1}}\n",
         "key `conditions.lag.steer_lagg` (line 3)"),
        ("robots: [tri3]\ntrajectories: [line]\nsolvers: [nope]\n", "key `solvers[0]` (line 3)"),
        ("robots: [tri3, {random: {count: 0}}]\ntrajectories: [line]\n", "key `robots[1].random.count` (line 1)"),
        ("robots: [tri3]\ntrajectories: [line]\noverrides: {nmpc.horizon: [5, 1000]}\n",
         "key `overrides.nmpc.horizon` (line 3)"),
        ("robots: [tri3]\ntrajectories: [line]\ntargets: [moon]\n", "key `targets[0]` (line 3)"),
        ("robots: [tri3]\ntrajectory: [line]\n", "key `trajectory` (line 2)"),
        ("robots: [nothere.yaml]\ntrajectories: [line]\n", "robot file nothere.yaml"),
    ]
    for i, (text, where) in enumerate(cases):
        result = invoke("sweep", str(write_file(tmp_path, f"s{i}.yaml", text)), "--out", str(tmp_path / f"o{i}"))
        assert result.exit_code == 2, (text, result.output)
        assert where in result.output.replace("\n", " "), (text, result.output)
        assert "Traceback" not in result.output
        assert not (tmp_path / f"o{i}" / "results.csv").exists()


def test_sweep_on_a_local_cluster(tmp_path, monkeypatch):
    """Robots x random trajectories x conditions x overrides on a local cluster of two worker processes: one row
    per run with the axes and the summary's scalars, in CSV and Parquet; the random files written; a failed run's
    folder keeps its log; each row's command repeats its run alone, to the same result."""
    import pyarrow.parquet as pq

    monkeypatch.setenv("SWMRCTL_SWEEP_TEST", "inherited")
    path = spec(tmp_path, f"robots: [tri3]\ntrajectories: [{SMALL}]\n"
                          "conditions: {ideal: {}, laggy: {steer_lag: 0.05, latency: 1, noise_steering: 0.002}}\n"
                          "seeds: [4]\noverrides: {control.kp: [[4, 4, 2], [6, 6, 3]]}\n")
    out = tmp_path / "out"
    result = invoke("sweep", str(path), "--out", str(out), "--workers", "2", "--logs", "failed")
    assert result.exit_code == 0, result.output
    rows = rows_of(out)
    assert len(rows) == 1 * 2 * 2 * 2
    assert len({r["run_id"] for r in rows}) == len(rows)
    for axis in ("robot", "trajectory", "solver", "controller", "target", "condition", "seed", "control.kp"):
        assert all(r[axis] != "" for r in rows), axis
    assert {r["control.kp"] for r in rows} == {"[4, 4, 2]", "[6, 6, 3]"}
    assert len({r["worker"] for r in rows}) == 2  # both worker processes ran runs
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == len(rows) and "final_e_p" in table.column_names
    assert sorted(os.listdir(out / "trajectories")) == ["random3-0--tri3.yaml", "random3-1--tri3.yaml"]
    for r in rows:
        assert r["error"] == ""
        folder = out / r["run_dir"]
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["result"]["ok"] == (r["ok"] == "True")
        assert (folder / "log.csv").exists() == (r["ok"] != "True")
        assert float(r["final_e_p"]) == pytest.approx(summary["final"]["e_p"])
        if r["ok"] != "True":
            assert r["reasons"] and r["failure_class"]
    # the lag slows the response: the laggy condition tracks worse on average than the ideal one
    mean = lambda cond: sum(float(r["e_p_avg"]) for r in rows if r["condition"] == cond) / 4  # noqa: E731
    assert mean("laggy") > mean("ideal")
    # one row's command, run alone: the same summary (the simulator is deterministic for a seed)
    row = next(r for r in rows if r["condition"] == "laggy")
    words = shlex.split(row["command"])
    assert words[:2] == ["swmrctl", "track"]
    repeat = subprocess.run([*SWMRCTL, *words[1:], "--out", str(tmp_path / "again"), "--quiet"],
                            capture_output=True, text=True, cwd=tmp_path)
    assert repeat.returncode == (0 if row["ok"] == "True" else 1), repeat.stderr
    again = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert again["final"]["e_p"] == pytest.approx(float(row["final_e_p"]), abs=1e-12)
    assert again["tracking"]["e_p_avg"] == pytest.approx(float(row["e_p_avg"]), abs=1e-12)
    report = (out / "report.md").read_text()
    assert "## By trajectory" in report and (out / "figures" / "ok_rate_robot_trajectory.png").is_file()
    again = invoke("sweep", str(path), "--out", str(out))  # results there already: refused without --resume
    assert again.exit_code == 2 and "--resume" in again.output
    (out / "report.md").unlink()
    report = invoke("sweep", "report", str(out))
    assert report.exit_code == 0, report.output
    assert "## Failed runs" in (out / "report.md").read_text()
    assert invoke("sweep", "report", str(tmp_path)).exit_code == 2  # no results there


def test_a_run_beyond_its_timeout_is_an_error_row_and_the_sweep_goes_on(tmp_path):
    """--run-timeout: a run still going after it (counted from its loop's start) is a row with its error, its
    worker restarted; the next run is made by the restarted worker."""
    # a slow line (10 min of robot time, several seconds of loop at any machine speed): still going after 1 s
    (tmp_path / "slow-line.yaml").write_text("name: slow-line\npath: {type: line, from: [0, 0], to: [20, 0]}\n"
                                             "orientation: {mode: fixed}\ntiming: {duration: 600, profile: smooth}\n")
    path = spec(tmp_path, f"robots: [tri3]\ntrajectories: [{tmp_path / 'slow-line.yaml'}]\nseeds: [1, 2]\n")
    out = tmp_path / "out"
    done = subprocess.run([*SWMRCTL, "sweep", str(path), "--out", str(out), "--workers", "1", "--run-timeout", "1",
                           "-q"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    rows = rows_of(out)
    assert len(rows) == 2
    for r in rows:
        assert r["error"].startswith("timed out after 1 s (--run-timeout)") and r["ok"] == "False", r


def test_local_workers_inherit_swmrctl_variables_and_listen_on_loopback_only(monkeypatch):
    """The local cluster's workers see the SWMRCTL_* variables; every socket it listens on (scheduler, its HTTP
    server, nannies, workers) is bound to 127.0.0.1."""
    import psutil

    from swmrctl.sweep.engine import EngineOptions, dask_client

    monkeypatch.setenv("SWMRCTL_SWEEP_TEST", "inherited")
    with dask_client(EngineOptions(workers=1, progress=False)) as client:
        seen = client.run(lambda: os.environ.get("SWMRCTL_SWEEP_TEST"))
        assert list(seen.values()) == ["inherited"]
        me = psutil.Process()
        listening = [(p.pid, c.laddr) for p in (me, *me.children(recursive=True))
                     for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
        assert len(listening) >= 3  # scheduler, its HTTP server, a worker (and its nanny)
        assert all(address.ip == "127.0.0.1" for _, address in listening), listening


def _start(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(args, stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True)


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def test_sweep_on_a_dask_scheduler_and_worker(tmp_path):
    """The same sweep against a `dask scheduler` and a `dask worker` started here on 127.0.0.1 (--scheduler): the
    rows are made by that worker, not by a local cluster."""
    bindir = Path(sys.executable).parent
    scheduler_file = tmp_path / "scheduler.json"
    scheduler = _start([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                        "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(scheduler_file)],
                       tmp_path / "scheduler.log")
    worker = None
    try:
        deadline = time.monotonic() + 90
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.5)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = _start([str(bindir / "dask"), "worker", "--scheduler-file", str(scheduler_file), "--host",
                         "127.0.0.1", "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--name", "outside"],
                        tmp_path / "worker.log")
        path = spec(tmp_path, "robots: [duo2]\ntrajectories: [{random: {count: 2, seed: 5, size: [0.2, 0.4], "
                              "infeasible: 0}}]\nseeds: [1]\n")
        out = tmp_path / "out"
        done = subprocess.run([*SWMRCTL, "sweep", str(path), "--out", str(out), "--scheduler", address, "-q"],
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stdout + done.stderr
        rows = rows_of(out)
        assert len(rows) == 2 and all(r["error"] == "" and r["ok"] in ("True", "False") for r in rows)
        worker_pids = {r["worker"].split(":")[-1] for r in rows}
        assert len(worker_pids) == 1 and worker_pids != {str(os.getpid())}
    finally:
        for process in (worker, scheduler):
            if process is not None:
                _stop(process)


def test_interrupted_sweep_resumes_without_running_a_run_twice(tmp_path):
    """Ctrl-C (SIGINT) part-way: exit 130 with the finished rows written; --resume runs only the runs without a
    row: every run has exactly one row, and the rows of the first part are kept as they were."""
    path = spec(tmp_path, "robots: [tri3]\ntrajectories: [{random: {count: 3, seed: 9, size: [0.2, 0.4], "
                          "infeasible: 0}}]\nconditions: {ideal: {}, laggy: {steer_lag: 0.05}}\nseeds: [1]\n")
    out = tmp_path / "out"
    first = subprocess.Popen([*SWMRCTL, "sweep", str(path), "--out", str(out), "--workers", "1", "-q"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 400
    while time.monotonic() < deadline and first.poll() is None:
        if (out / "results.csv").exists() and len(rows_of(out)) >= 1:
            break
        time.sleep(0.2)
    first.send_signal(signal.SIGINT)
    _, err = first.communicate(timeout=120)
    assert first.returncode == 130, err
    assert "--resume" in err
    before = rows_of(out)
    assert 1 <= len(before) < 6
    second = subprocess.run([*SWMRCTL, "sweep", str(path), "--out", str(out), "--workers", "1", "--resume", "-q"],
                            capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    assert f"{len(before)} with a row already: running {6 - len(before)}" in second.stdout
    after = rows_of(out)
    assert len(after) == 6 and len({r["run_id"] for r in after}) == 6
    assert after[:len(before)] == before


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> list[dict]:
    """A small randomized campaign, 60 runs: shipped and random robots, random feasible trajectories of every path
    type and orientation mode, ideal and realistic; its rows."""
    folder = tmp_path_factory.mktemp("campaign")
    path = spec(folder, "robots: [tri3, mpo700, duo2, {random: {count: 2, wheels: [2, 6], seed: 21}}]\n"
                        "trajectories: [{random: {count: 6, seed: 22, size: [0.2, 0.5], infeasible: 0}}]\n"
                        "conditions: {ideal: {}, realistic: {steer_lag: 0.05, latency: 1, noise_steering: 0.002, "
                        "noise_drive: 0.005}}\nseeds: [1]\n")
    out = folder / "out"
    done = subprocess.run([*SWMRCTL, "sweep", str(path), "--out", str(out), "--workers", "2", "--logs", "none",
                           "-q"], capture_output=True, text=True, timeout=3000)
    assert done.returncode == 0, done.stderr
    return rows_of(out)


def test_small_campaign_no_crash_and_every_failure_named(campaign):
    """Every run of the campaign has its row, none raised, timed out or lost its worker, and every one tracked its
    trajectory or failed with a named reason."""
    assert len(campaign) == 60 and len({r["run_id"] for r in campaign}) == 60
    assert not [(r["robot"], r["trajectory"], r["error"]) for r in campaign if r["error"]]
    for r in campaign:
        assert r["ok"] == "True" or (r["reasons"] and r["failure_class"]), r


def test_small_campaign_no_violation_no_flip(campaign):
    """No command of the campaign beyond the wheel limits, no steering flip."""
    problems = [(r["robot"], r["trajectory"], r["condition"], r["reasons"], r["command"])
                for r in campaign if int(r["violations"] or 0) or int(r["flips"] or 0)]
    assert not problems, problems

"""Exit status and run folders that tell the truth (issue 16 §5): exit 0 only for a tracked trajectory, a failed
run's folder written and marked failed, `--out` and `--force`, a full disk mid-run, names that are no paths."""

from __future__ import annotations

import errno
import json
import os
import re
import signal
import time

import numpy as np
import pytest
import yaml

from swmrctl.run import folder as run_folder
from swmrctl.run.folder import LogWriter, safe_name
from swmrctl.run.log_schema import read_log
from swmrctl.tracker import Tracker

from conftest import FULL_RUN, edited, invoke, run_in_sim, shipped_data, shipped_text, write_file, write_yaml
from test_nmpc import FailingBackend


def track(*args: str):
    return invoke("track", "-q", *args)


def summary_of(folder) -> dict:
    return json.loads((folder / "summary.json").read_text())


def assert_failed_with_folder(result, folder, *needles: str) -> dict:
    """Exit 1 with one message naming the run folder, no traceback; the folder holds the log and a summary of
    as many steps, marked failed."""
    assert result.exit_code == 1, result.output
    text = " ".join(result.output.split())
    assert "Traceback" not in result.output and f"the run folder is {folder}" in text, result.output
    summary = summary_of(folder)
    assert summary["result"]["ok"] is False and summary["result"]["reasons"]
    for needle in needles:
        assert needle in text and any(needle in why for why in summary["result"]["reasons"]), (needle, summary["result"])
    _, columns = read_log(folder / "log.csv", len(summary["geometry"]["wheels"]))
    assert len(columns["t"]) == summary["steps"]
    return summary


# ------------------------------------------------------------------------------- exit 0 means tracked


def test_a_start_141_m_off_the_reference_exits_1_saying_why(tmp_path):
    """Issue 16: exit 0 with 127.9 m final error and 1097 clamps. The NMPC asks a wheel for several times its drive
    limit: a fault (issue 25), the wheels brought to rest, nothing clamped and sent."""
    trajectory = write_file(tmp_path, "far.yaml", shipped_text("trajectory", "line") + "start_pose: [100.0, 100.0, 0.0]\n")
    out = tmp_path / "run"
    result = track("--robot", "duo2", "--trajectory", str(trajectory), "--out", str(out))
    summary = assert_failed_with_folder(result, out, "m from the final pose (more than control.goal_distance 0.05 m)",
                                        "more than 3 times its limit")
    assert "error: the run did not track the trajectory: a fault: wheel" in " ".join(result.output.split())
    assert summary["bounds"]["violations"] == 0 and summary["moving_ended_by"] == "fault"
    assert summary["final"]["e_p"] > 100 and summary["result"]["completed"] is True


def test_a_robot_that_cannot_drive_exits_1(tmp_path):
    """Issue 16: a robot with `drive_velocity: 1e-6` exited 0."""
    robot = write_file(tmp_path, "slow.yaml", edited(shipped_text("robot", "duo2"),
                                                     ("drive_velocity: 0.9", "drive_velocity: 1.0e-6")))
    out = tmp_path / "run"
    summary = assert_failed_with_folder(track("--robot", str(robot), "--trajectory", "line", "--out", str(out)), out,
                                        "from the final pose", "the wheels cannot produce it")
    assert summary["fsm_states"][-1] == "Ready"


def test_the_infeasible_circle_names_both_final_errors(tmp_path):
    """circle-fast is faster than tri3's wheels; with an overrun of 0.3 s the base has not caught up when Moving
    ends: 11 cm and 0.18 rad off at the end (no flip, no clamp)."""
    robot = write_file(tmp_path, "tri3-short.yaml", edited(shipped_text("robot", "tri3"),
                                                           ("\ncontrol:\n", "\ncontrol:\n  overrun: 0.3\n")))
    out = tmp_path / "run"
    summary = assert_failed_with_folder(
        track("--robot", str(robot), "--trajectory", "circle-fast", "--out", str(out)), out,
        "(more than control.goal_distance 0.05 m)", "(more than control.goal_angle 0.05 rad)")
    assert len(summary["result"]["reasons"]) == 2


def test_a_flip_or_a_clamp_alone_fails_a_run_that_ended_on_the_pose():
    """The rule of the summary: a tracked run's summary with steering flips or clamped commands put in is failed,
    each criterion named with its count; the two final errors, within goal_distance / goal_angle, are not."""
    from swmrctl.run.summary import result

    scenario, log, summary = run_in_sim("mpo700", "line")
    assert summary["result"] == {"ok": True, "reasons": [], "completed": True}
    summary["singularity"]["steering_flips"] = 2
    assert result(summary, scenario.tracker, log)["reasons"] == [
        "2 steering flips (a wheel commanded more than 0.5 rad from where the previous command put it)"]
    summary["singularity"]["steering_flips"] = 0
    summary["bounds"]["violations"] = 1
    verdict = result(summary, scenario.tracker, log)
    assert verdict == {"ok": False, "reasons": ["1 command beyond the wheel limits (clamped)"], "completed": True}


def test_a_solver_failure_at_the_hand_over_fails_the_run():
    """Issue 16: runs that stopped at once on a solver failure at hand-over, 2.2 m off, exited 0. The NMPC
    solves Moving's first step only; its plan runs out and Stopping ends the run far from the end."""
    _, _, summary = run_in_sim("mpo700", "circle-tangent", wrap_backend=lambda b: FailingBackend(b, fail_from=1))
    assert summary["fsm_states"] == FULL_RUN and summary["moving_ended_by"] == "no_plan"
    reasons = summary["result"]["reasons"]
    assert summary["result"]["ok"] is False
    assert any("the NMPC's plan ran out after" in why and "(Moving ended by no_plan)" in why for why in reasons)
    # a lost plan is a fault: the wheels ramped down from what they do (issue 25), at rest well within v/a + 1 s
    times = {e["event"]: e["t"] for e in summary["events"]}
    assert summary["fault"] == "the NMPC had no plan left"
    assert times["at rest"] - times["no plan left"] <= 0.9 / 0.5 + 1.0


def test_isolated_solver_failures_do_not_fail_a_tracked_run():
    """The previous plan carries the tracker over a few failed solves (test_nmpc): tracked, exit 0."""
    _, _, summary = run_in_sim("mpo700", "circle-tangent",
                               wrap_backend=lambda b: FailingBackend(b, fail={200, 201, 202, 500}))
    assert summary["solver_failures"] == 4 and summary["result"] == {"ok": True, "reasons": [], "completed": True}


def test_the_goal_tolerances_are_robot_file_keys(tmp_path):
    robot = write_file(tmp_path, "strict.yaml", shipped_text("robot", "duo2").replace(
        "control:", "control:\n  goal_distance: 0.0000001", 1))
    out = tmp_path / "run"
    summary = assert_failed_with_folder(track("--robot", str(robot), "--trajectory", "line", "--out", str(out)), out,
                                        "(more than control.goal_distance 1e-07 m)")
    assert 1e-7 < summary["final"]["e_p"] < 0.002  # the shipped line ends 0.9 micrometres off
    bad = write_file(tmp_path, "bad.yaml", shipped_text("robot", "duo2").replace("control:", "control:\n  goal_angle: 0", 1))
    result = track("--robot", str(bad), "--trajectory", "line", "--out", str(tmp_path / "never"))
    assert result.exit_code == 2 and "control.goal_angle" in result.output and "(0, 3.14159] rad" in result.output


# --------------------------------------------------------------------------- a failed run keeps its folder


def raise_(error):
    def fault():
        raise error
    return fault


def send(signum):
    return lambda: os.kill(os.getpid(), signum)


@pytest.fixture
def default_stop_signals():
    """SIGTERM and SIGHUP at their defaults during the test, whatever the test process inherited (under `nohup`
    SIGHUP is ignored, and a run leaves an ignored signal ignored), and as they were afterwards."""
    before = {s: signal.signal(s, signal.SIG_DFL) for s in (signal.SIGTERM, signal.SIGHUP)}
    yield
    for signum, handler in before.items():
        signal.signal(signum, handler)


def failing_at_step_200(monkeypatch, fault) -> None:
    step, calls = Tracker.step, []

    def failing(self, meas):
        calls.append(meas.t)
        if len(calls) == 200:
            fault()
        return step(self, meas)

    monkeypatch.setattr(Tracker, "step", failing)


def test_a_hangup_that_nohup_ignores_does_not_stop_the_run(tmp_path, monkeypatch, default_stop_signals):
    """Under `nohup` (SIGHUP ignored) a hangup does not end the run, and SIGHUP stays ignored after it."""
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    failing_at_step_200(monkeypatch, send(signal.SIGHUP))
    out = tmp_path / "run"
    result = track("--robot", "duo2", "--trajectory", "line", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert summary_of(out)["result"]["ok"] and signal.getsignal(signal.SIGHUP) is signal.SIG_IGN


@pytest.mark.parametrize("fault, message", [
    (raise_(FloatingPointError("injected")), "FloatingPointError during the run: injected; the robot was brought to rest"),
    (raise_(KeyboardInterrupt()), "interrupted; the robot was brought to rest"),
    (send(signal.SIGTERM), "interrupted; the robot was brought to rest"),
    (send(signal.SIGHUP), "interrupted; the robot was brought to rest"),
], ids=["exception", "ctrl-c", "sigterm", "sighup"])
def test_a_run_that_fails_while_moving_keeps_its_folder_marked_failed(tmp_path, monkeypatch, default_stop_signals,
                                                                     fault, message):
    failing_at_step_200(monkeypatch, fault)
    out = tmp_path / "run"
    summary = assert_failed_with_folder(track("--robot", "duo2", "--trajectory", "line", "--out", str(out)), out,
                                        message)
    assert summary["steps"] > 199 and summary["result"]["completed"] is False
    # the stop after the failure is in log.csv: every wheel ramped from what it did to zero within its deceleration
    # bound, the steering held, at rest at the end (issue 25)
    states, log = read_log(out / "log.csv", 2)
    assert len(states) == summary["steps"]
    drives = np.column_stack([log[f"drive_velocity_{i}"][199:] for i in (1, 2)])
    bound = 0.98 * 0.5  # duo2's drive_acceleration, less the bound margin
    assert np.all(np.abs(np.diff(np.abs(drives), axis=0)) <= bound / 75 + 1e-9)
    assert np.all(drives[-1] == 0) and states[-1] == "Ready"
    assert np.all(np.abs(np.diff(np.column_stack([log[f"beta_{i}"][199:] for i in (1, 2)]), axis=0)) < 1e-12)
    assert log["t"][-1] - log["t"][199] <= 0.9 / 0.5 + 1.0
    assert {"robot.yaml", "trajectory.yaml"} <= {p.name for p in out.iterdir()}
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL and signal.getsignal(signal.SIGHUP) is signal.SIG_DFL


# ----------------------------------------------------------------------------------------- --out, --force


def stale_run_folder(folder):
    """A run folder as an earlier run left it, with a report and a samples CSV."""
    folder.mkdir()
    for name in ("summary.json", "log.csv", "robot.yaml", "old-samples.csv"):
        write_file(folder, name, "stale")
    (folder / "report").mkdir()
    write_file(folder / "report", "path.png", "stale")


@pytest.fixture
def no_target(monkeypatch):
    """Fails the test if a target is made: the run folder's problems are found before anything could move."""
    def refuse(*args, **kwargs):
        raise AssertionError("a target was made")

    monkeypatch.setattr("swmrctl.scenario.make_target", refuse)


def test_an_existing_run_folder_is_refused_before_anything_moves(tmp_path, no_target):
    out = tmp_path / "run"
    stale_run_folder(out)
    result = track("--robot", "duo2", "--trajectory", "line", "--out", str(out))
    assert result.exit_code == 2, result.output
    assert "already exists and is not empty" in result.output and "--force" in result.output
    assert (out / "summary.json").read_text() == "stale" and (out / "report" / "path.png").exists()


def test_force_replaces_an_existing_run_folder_whole(tmp_path):
    out = tmp_path / "run"
    stale_run_folder(out)
    result = track("--robot", "duo2", "--trajectory", "line", "--out", str(out), "--force")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["log.csv", "robot.yaml", "summary.json", "trajectory.yaml"]
    assert summary_of(out)["result"]["ok"] is True


def test_a_failed_run_into_a_replaced_folder_leaves_no_summary_of_the_earlier_run(tmp_path, monkeypatch):
    out = tmp_path / "run"
    stale_run_folder(out)
    monkeypatch.setattr(Tracker, "step", lambda self, meas: (_ for _ in ()).throw(FloatingPointError("at once")))
    result = track("--robot", "duo2", "--trajectory", "line", "--out", str(out), "--force")
    assert result.exit_code == 1 and "FloatingPointError during the run: at once" in result.output
    summary = summary_of(out)
    assert summary["steps"] == 0 and summary["result"]["ok"] is False and summary["robot"] == "duo2"
    assert not (out / "report").exists() and not (out / "old-samples.csv").exists()
    assert (out / "log.csv").read_text() == ""


def a_file(tmp_path):
    return write_file(tmp_path, "run", "a file")


def under_a_file(tmp_path):
    return write_file(tmp_path, "a-file", "a file") / "run"


def a_folder_of_mine(tmp_path):
    (tmp_path / "run").mkdir()
    write_file(tmp_path / "run", "notes.txt", "mine")
    return tmp_path / "run"


@pytest.mark.parametrize("make, needle", [(a_file, "is a file, not a folder"), (under_a_file, "cannot be written"),
                                          (a_folder_of_mine, "already exists and is not empty")])
def test_an_out_that_cannot_be_a_run_folder_exits_2_before_anything_moves(tmp_path, no_target, make, needle):
    out = make(tmp_path)
    before = {str(p): p.read_bytes() if p.is_file() else None for p in tmp_path.rglob("*")}
    result = track("--robot", "duo2", "--trajectory", "line", "--out", str(out))
    assert result.exit_code == 2, result.output
    assert needle in result.output and f"--out {out}" in " ".join(result.output.split())
    assert "Traceback" not in result.output
    assert {str(p): p.read_bytes() if p.is_file() else None for p in tmp_path.rglob("*")} == before


def test_force_replaces_only_a_run_folder(tmp_path, no_target):
    out = tmp_path / "mine"
    out.mkdir()
    write_file(out, "thesis.tex", "years of work")
    result = track("--robot", "duo2", "--trajectory", "line", "--out", str(out), "--force")
    assert result.exit_code == 2 and "is not a run folder" in result.output
    assert (out / "thesis.tex").read_text() == "years of work"
    assert track("--force").exit_code == 2


def test_an_empty_existing_folder_is_used_as_it_is(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    assert track("--robot", "duo2", "--trajectory", "line", "--out", str(out)).exit_code == 0
    assert summary_of(out)["result"]["ok"] is True


# ------------------------------------------------------------------------------------- a full disk mid-run


class FullDisk:
    """A log file on a disk that fills after `room` bytes: a write takes what fits, then raises ENOSPC."""

    def __init__(self, file, room: int):
        self.file, self.room = file, room

    def write(self, data) -> int:
        if self.room <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        taken = self.file.write(data[:self.room])
        self.room -= taken
        return taken

    def __getattr__(self, name):
        return getattr(self.file, name)


def test_a_full_disk_mid_run_stops_the_robot_and_the_summary_claims_only_the_logged_steps(tmp_path, monkeypatch):
    """Issue 16: a full disk cut log.csv at 173 rows with a traceback while summary.json claimed 2046 steps."""
    real_open = open
    monkeypatch.setattr(run_folder, "open", lambda path, *a, **kw: FullDisk(real_open(path, *a, **kw), 60_000),
                        raising=False)
    monkeypatch.setattr(run_folder, "FLUSH_INTERVAL", 0.0)  # every row written at once: a deterministic cut
    rested = []
    from hw.sim import Simulator

    bring_to_rest = Simulator.bring_to_rest
    monkeypatch.setattr(Simulator, "bring_to_rest", lambda self, beta: (rested.append(beta), bring_to_rest(self, beta)))
    out = tmp_path / "run"
    summary = assert_failed_with_folder(track("--robot", "duo2", "--trajectory", "line", "--out", str(out)), out,
                                        "(No space left on device); the robot was brought to rest")
    # every row is written as it comes here: the step whose row did not fit is the last the run took
    # (the rest ramp after the failure ran on, unlogged: the run took more steps than log.csv holds)
    assert any(re.fullmatch(f"log.csv holds the first {summary['steps']} of the run's [0-9]+ control steps \\(cannot "
                            f"write {re.escape(str(out / 'log.csv'))} \\(No space left on device\\)\\): the summary "
                            "covers those", why) for why in summary["result"]["reasons"])
    assert rested, "the robot was not brought to rest"
    assert 50 < summary["steps"] < 927  # the run has 927 steps; the disk took the first rows only
    assert (out / "log.csv").stat().st_size <= 60_000
    assert (out / "log.csv").read_text().endswith("\n")  # no row cut in half
    assert summary["result"]["completed"] is False


def test_the_log_goes_to_disk_about_once_a_second(tmp_path, monkeypatch):
    _, log, _ = run_in_sim("duo2", "line")
    clock = [100.0]
    monkeypatch.setattr(run_folder.time, "monotonic", lambda: clock[0])
    writer = LogWriter(tmp_path / "log.csv", 2)
    lines = lambda: len((tmp_path / "log.csv").read_text().splitlines())  # noqa: E731
    for row in log.rows[:50]:
        writer.write(row, 0.0, 0.0)
    assert lines() == 0 and writer.rows == 0  # buffered
    clock[0] += 1.01
    writer.write(log.rows[50], 0.0, 0.0)
    assert lines() == 52 and writer.rows == 51  # the header and every row so far
    writer.write(log.rows[51], 0.0, 0.0)
    writer.close()
    assert lines() == 53 and writer.rows == 52 and writer.error is None


def test_a_run_keeps_no_step_objects_unless_asked(tmp_path):
    from swmrctl.scenario import build_scenario, execute, make_target

    scenario = build_scenario("duo2", "line", "clarabel-rti")
    log, summary = execute(scenario, make_target("sim", scenario), "clarabel-rti", "sim")
    assert log.rows == [] and len(log) == summary["steps"] > 500
    scenario = build_scenario("duo2", "line", "clarabel-rti")
    kept, again = execute(scenario, make_target("sim", scenario), "clarabel-rti", "sim", keep_rows=True)
    assert len(kept.rows) == len(kept) == summary["steps"] and again["final"] == summary["final"]


# ---------------------------------------------------------------------------- names that are no paths


@pytest.mark.parametrize("name", ["../../escaped", "a/b", "/etc/cron.d/x", "..", "x y\\z"])
def test_a_name_never_leads_the_run_folder_out_of_runs(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    robot = shipped_data("robot", "duo2")
    robot["name"] = name
    path = write_yaml(tmp_path / "work", "robot.yaml", robot)
    assert track("--robot", str(path), "--trajectory", "line").exit_code == 0
    runs = list((tmp_path / "work" / "runs").iterdir())
    assert len(runs) == 1 and runs[0].parent == tmp_path / "work" / "runs" and "/" not in runs[0].name
    assert summary_of(runs[0])["robot"] == name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]
    assert sorted(p.name for p in (tmp_path / "work").iterdir()) == ["robot.yaml", "runs"]


@pytest.mark.parametrize("kind, key", [("robot", "name"), ("trajectory", "name")])
@pytest.mark.parametrize("text", ['"duo\\0two"', '"line\\x07"', '"a\\nb"'])
def test_a_name_with_control_characters_exits_2_naming_file_and_key(tmp_path, kind, key, text):
    data = yaml.safe_dump(shipped_data(kind, "duo2" if kind == "robot" else "line"), sort_keys=False)
    data = "\n".join(f"name: {text}" if line.startswith("name:") else line for line in data.splitlines()) + "\n"
    path = write_file(tmp_path, f"{kind}.yaml", data)
    args = ["--robot", str(path), "--trajectory", "line"] if kind == "robot" else ["--robot", "duo2", "--trajectory", str(path)]
    result = track(*args, "--out", str(tmp_path / "run"))
    assert result.exit_code == 2, result.output
    assert path.name in result.output and f"`{key}`" in result.output and "control character" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "run").exists()


def test_safe_name_keeps_letters_digits_and_dots_only():
    assert safe_name("../a/b") == ".._a_b" and safe_name("mpo700") == "mpo700" and safe_name("") == "_"
    assert safe_name("x" * 500) == "x" * 64 and safe_name("é-1.2+") == "é-1.2+"


def test_runs_folder_names_keep_the_time_first(tmp_path):
    path = run_folder.new_run_dir(tmp_path, "../r", "t", "s", "sim")
    assert path.parent == tmp_path and path.name.endswith("-.._r-t-s-sim") and path.name[:8] == time.strftime("%Y%m%d")


@pytest.mark.parametrize("where", ["swmrctl.scenario.build_scenario", "swmrctl.scenario.make_target"])
def test_ctrl_c_outside_a_run_exits_130_and_leaves_no_folder(tmp_path, monkeypatch, where):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(where, interrupted)
    out = tmp_path / "new" / "run"
    result = track("--robot", "duo2", "--trajectory", "line", "--out", str(out))
    assert result.exit_code == 130
    assert "interrupted while no run was under way (nothing was moving)" in result.output
    assert not (tmp_path / "new").exists()  # the folder made for the run is gone again


def test_a_comparison_row_says_when_its_run_did_not_track(tmp_path):
    from swmrctl.compare import CONTROLLER_TABLE, _cells

    robot = write_file(tmp_path, "tri3-short.yaml", edited(shipped_text("robot", "tri3"),
                                                           ("\ncontrol:\n", "\ncontrol:\n  overrun: 0.3\n")))
    _, _, summary = run_in_sim(str(robot), "circle-fast")  # the catch-up cut short by the overrun: 11 cm off
    markdown = _cells(CONTROLLER_TABLE, ["nmpc", "clarabel-rti"], summary, "", markdown=True)[2]
    assert markdown.startswith("not tracked: it ended 0.1") and markdown.endswith("(and 1 more)")
    csv_cell = _cells(CONTROLLER_TABLE, ["nmpc", "clarabel-rti"], summary, "", markdown=False)[2]
    assert csv_cell == "not tracked: " + "; ".join(summary["result"]["reasons"])


def test_an_interrupt_stops_a_comparison_not_just_its_run(tmp_path, monkeypatch):
    step, calls = Tracker.step, []

    def interrupted(self, meas):
        calls.append(meas.t)
        if len(calls) == 100:
            raise KeyboardInterrupt
        return step(self, meas)

    monkeypatch.setattr(Tracker, "step", interrupted)
    out = tmp_path / "cmp"
    result = invoke("compare", "--solvers", "clarabel-rti,daqp-rti", "--robot", "duo2", "--trajectory", "line",
                    "--out", str(out), "--no-report")
    assert result.exit_code == 1 and "interrupted; the robot was brought to rest" in result.output, result.output
    assert summary_of(out / "clarabel-rti")["result"]["completed"] is False
    assert not (out / "daqp-rti").exists() and not (out / "comparison.md").exists()


def test_the_logged_icr_is_where_the_commanded_wheels_axes_meet(tmp_path):
    """log.csv's icr_x, icr_y (computed a second's worth of steps at a time): on circle-tangent, whose centre
    is the reference's ICR, they are the centre in Moving, within the tracking error; empty in NoICR."""
    out = tmp_path / "run"
    assert invoke("track", "--quiet", "--trajectory", "circle-tangent", "--out", str(out)).exit_code == 0
    states, columns = read_log(out / "log.csv", 4)
    moving = states == "Moving"
    ref_x, ref_y, ref_theta = (columns[k][moving] for k in ("x_ref", "y_ref", "theta_ref"))
    # the centre of the reference's circle, from three of its poses
    (x1, y1), (x2, y2), (x3, y3) = [(ref_x[i], ref_y[i]) for i in (0, len(ref_x) // 3, 2 * len(ref_x) // 3)]
    d = 2 * (x1 * (y2 - y3) + x2 * (y3 - y1) + x3 * (y1 - y2))
    cx = ((x1**2 + y1**2) * (y2 - y3) + (x2**2 + y2**2) * (y3 - y1) + (x3**2 + y3**2) * (y1 - y2)) / d
    cy = ((x1**2 + y1**2) * (x3 - x2) + (x2**2 + y2**2) * (x1 - x3) + (x3**2 + y3**2) * (x2 - x1)) / d
    distance = np.hypot(columns["icr_x"][moving] - cx, columns["icr_y"][moving] - cy)
    assert np.isfinite(distance).all()
    assert np.percentile(distance, 90) < 0.02, np.percentile(distance, [50, 90, 100])
    assert np.isnan(columns["icr_x"][states == "NoICR"]).all()


def test_a_straight_run_logs_no_icr_and_warns_of_nothing(tmp_path):
    """A line with the constant profile: Starting translates (omega exactly 0, the ICR at infinity). log.csv
    leaves the ICR empty there, and numpy's invalid-value warning (0 * inf) no longer reaches the user."""
    import warnings

    trajectory = write_file(tmp_path, "straight.yaml", "name: straight\npath: {type: line, from: [0, 0], to: [2, 0]}\n"
                            "timing: {duration: 10.0, profile: constant}\n")
    out = tmp_path / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = invoke("track", "--quiet", "--trajectory", str(trajectory), "--out", str(out))
    assert result.exit_code == 0, result.output
    states, columns = read_log(out / "log.csv", 4)
    # the run's Starting (a final approach's, a rotation when the base stops short, has a finite ICR)
    starting = (states == "Starting") & (np.cumsum(states == "Moving") == 0)
    assert starting.any() and np.isnan(columns["icr_x"][starting]).all() and np.isnan(columns["icr_y"][starting]).all()

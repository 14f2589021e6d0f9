"""`swmrctl tune` on Optuna: a study whose best robot file beats the starting one on its objective, two tune
processes sharing one SQLite storage, and a bad tune spec."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

from conftest import edited, invoke, shipped_text, write_file

SWMRCTL = [sys.executable, "-m", "swmrctl"]
CIRCLE = """name: small-circle
path: {type: circle, center: [0.0, 0.3], radius: 0.3, start_angle_deg: -90}
orientation: {mode: tangent}
timing: {duration: 6.0, profile: smooth, ramp: 1.5}
"""


def scenario(folder: Path, storage_line: str = "") -> Path:
    """A tri3 with the gains far too low, on a small circle with lag, latency and noise: its tune spec."""
    write_file(folder, "start.yaml", edited(shipped_text("robot", "tri3"), ("kp: [4.0, 4.0, 2.0]", "kp: [0.5, 0.5, 0.25]")))
    write_file(folder, "circle.yaml", CIRCLE)
    return write_file(folder, "tune.yaml", "robot: start.yaml\nparameters:\n"
                      "  control.kp: {low: [0.5, 0.5, 0.25], high: [10, 10, 5]}\n"
                      "trajectories: [circle.yaml]\n"
                      "conditions: {realistic: {steer_lag: 0.05, latency: 1, noise_steering: 0.002}}\n"
                      "seeds: [1]\nobjective: [e_p_avg]\n")


def trials_of(out: Path) -> list[dict]:
    with open(out / "trials.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_tune_finds_a_robot_file_that_beats_the_starting_one(tmp_path):
    from swmrctl.config import load_robot

    spec = scenario(tmp_path)
    out = tmp_path / "study"
    result = invoke("tune", str(spec), "--trials", "3", "--out", str(out), "--workers", "1", "-q")
    assert result.exit_code == 0, result.output
    trials = trials_of(out)
    assert [t["state"] for t in trials] == ["COMPLETE"] * 3
    assert [float(trials[0][f"control.kp[{i}]"]) for i in range(3)] == [0.5, 0.5, 0.25]  # the baseline first
    assert all(t["infeasible"] == "0" and t["violations"] == "0" and t["flips"] == "0" for t in trials)
    best = load_robot(out / "best.yaml")  # a complete, valid robot file
    assert best.name == "tri3" and tuple(best.control.kp) != (0.5, 0.5, 0.25)
    # evaluated again, alone, beside the starting file: the best beats it on the objective
    write_file(tmp_path, "check.yaml", f"robots: [start.yaml, {out / 'best.yaml'}]\ntrajectories: [circle.yaml]\n"
               "conditions: {realistic: {steer_lag: 0.05, latency: 1, noise_steering: 0.002}}\nseeds: [1]\n")
    check = invoke("sweep", str(tmp_path / "check.yaml"), "--out", str(tmp_path / "check"), "--workers", "1", "-q")
    assert check.exit_code == 0, check.output
    with open(tmp_path / "check" / "results.csv", newline="") as fh:
        e_p = {row["robot"]: float(row["e_p_avg"]) for row in csv.DictReader(fh)}
    assert e_p["best"] < e_p["start"]
    assert e_p["start"] == float(trials[0]["e_p_avg"])  # the same runs as the study's baseline
    assert min(float(t["e_p_avg"]) for t in trials) == e_p["best"]


def test_two_tune_processes_share_one_sqlite_study(tmp_path):
    spec = scenario(tmp_path)
    url = f"sqlite:///{tmp_path / 'study.db'}"
    processes = [subprocess.Popen([*SWMRCTL, "tune", str(spec), "--trials", "1", "--out", str(tmp_path / f"p{i}"),
                                   "--storage", url, "--study", "shared", "--workers", "1", "-q"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for process in processes:
        _, err = process.communicate(timeout=900)
        assert process.returncode == 0, err
    import optuna

    study = optuna.load_study(study_name="shared", storage=url)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 2
    assert len({t.user_attrs["process"] for t in complete}) == 2  # one trial from each process
    later = trials_of(tmp_path / "p0") if len(trials_of(tmp_path / "p0")) == 2 else trials_of(tmp_path / "p1")
    assert len(later) == 2  # the process that finished last lists both trials of the shared study


def test_a_bad_tune_spec_names_its_key_and_line(tmp_path):
    scenario(tmp_path)
    cases = [("parameters:\n  control.kpp: {low: 1, high: 2}\n", "key `parameters.control.kpp` (line 3)"),
             ("parameters:\n  control.kp: {low: [1, 1, 1], high: [0.5, 2, 2]}\n", "key `parameters.control.kp` (line 3)"),
             ("parameters:\n  nmpc.horizon: {low: 1, high: 1000}\n", "key `parameters.nmpc.horizon` (line 3)")]
    for i, (params, where) in enumerate(cases):
        spec = write_file(tmp_path, f"t{i}.yaml", f"robot: start.yaml\n{params}trajectories: [circle.yaml]\n"
                          "objective: [e_p_avg]\n")
        result = invoke("tune", str(spec), "--trials", "1", "--out", str(tmp_path / f"o{i}"))
        assert result.exit_code == 2 and where in result.output.replace("\n", " "), result.output
    spec = write_file(tmp_path, "t.yaml", "robot: start.yaml\nparameters: {control.kp: {low: 1, high: 2}}\n"
                      "trajectories: [circle.yaml]\nobjective: [e_q_avg]\n")
    result = invoke("tune", str(spec), "--trials", "1", "--out", str(tmp_path / "o"))
    assert result.exit_code == 2 and "key `objective[0]` (line 4)" in result.output.replace("\n", " ")

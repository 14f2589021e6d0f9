"""swmrctl report: run folders in, figures and Table II out.

The run folders are made here by `write_run`, a kinematically consistent stand-in for `swmrctl track`:
the base drives a circle (tangent orientation) through NoICR, Ready, Starting, Moving, Stopping and Ready,
so the report is tested on what a real run holds without depending on the tracker.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from PIL import Image

from swmrctl.report import RunFolderError, load_run, make_report
from swmrctl.report.figures import (
    ICR_INFINITY_COLOUR, STATE_COLOURS, inputs_errors_figure, path_figure, step_time_figure,
    wheel_colour, wheel_velocities_figure,
)
from swmrctl.report.table2 import PAPER_LABEL, PAPER_TABLE2, table2_rows

MPO700_WHEELS = [[0.24, -0.19], [0.24, 0.19], [-0.24, 0.19], [-0.24, -0.19]]
LIMITS = {"drive_velocity": [-0.9, 0.9], "drive_acceleration": [-0.5, 0.5], "steer_velocity": [-2.0, 2.0]}
STATE_SECONDS = (("NoICR", 0.4), ("Ready", 0.2), ("Starting", 0.6), ("Moving", None), ("Stopping", 1.0),
                 ("Ready", 0.3))  # Moving lasts as long as write_run is told


# --- a stand-in for `swmrctl track --out DIR` -------------------------------------------------------------


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def write_run(folder: Path, *, trajectory: str = "circle-tangent", solver: str = "clarabel-rti", n_wheels: int = 4,
              moving_seconds: float = 5.0, path: str = "circle", rate_hz: float = 75.0, seed: int = 0) -> Path:
    """A run folder of a robot driving a circle of radius 1 m, a slalom or a line, every column consistent:
    wheel angles from the base twist (coordinating functions), drive velocity v_iW = v_iS + d(ω + ω_i),
    κ = ω/v1, the ICR in the world frame, errors against the reference path at the same arc length."""
    rng = np.random.default_rng(seed)
    if n_wheels == 4:
        wheels = np.array(MPO700_WHEELS)
    else:
        angles = np.pi / 4 + 2 * np.pi * np.arange(n_wheels) / n_wheels
        wheels = 0.3 * np.column_stack([np.cos(angles), np.sin(angles)])
    b, a_ = wheels[:, 0], wheels[:, 1]
    d, r, dt = 0.045, 0.09, 1.0 / rate_hz
    state = np.concatenate([[name] * round((moving_seconds if name == "Moving" else s) * rate_hz)
                            for name, s in STATE_SECONDS])
    steps = len(state)
    t = np.arange(steps) * dt
    phase = {name: np.flatnonzero(state == name) for name in ("NoICR", "Starting", "Moving", "Stopping")}

    # Base speed: a_init ramp in Starting, smooth rise and fall in Moving, exponential decay in Stopping.
    speed = np.zeros(steps)
    start, moving, stopping = phase["Starting"], phase["Moving"], phase["Stopping"]
    speed[start] = 0.1 * (t[start] - t[start[0]] + dt)
    s = (t[moving] - t[moving[0]]) / (t[moving[-1]] - t[moving[0]])
    speed[moving] = speed[start[-1]] + 0.35 * np.sin(np.pi * s) ** 2 + 0.03 * (1 - s)
    speed[stopping] = speed[moving[-1]] * np.exp(-2.0 * (t[stopping] - t[stopping[0]] + dt))
    arc = np.concatenate([[0.0], np.cumsum(speed * dt)[:-1]])
    # Path curvature along the arc; the robot's lags the reference's (0 while Starting: ICR at infinity).
    reference_curvature = {"circle": np.ones(steps), "line": np.zeros(steps),
                           "slalom": 2.0 * np.sin(2 * np.pi * arc / 1.5)}[path]
    lag = np.clip((t - t[moving[0]]) / 1.0, 0, 1) if path == "circle" else (t >= t[moving[0]])
    curvature = reference_curvature * lag
    omega = speed * curvature

    def integrate(omega_):
        theta_ = np.concatenate([[0.0], np.cumsum(omega_ * dt)[:-1]])
        return (np.concatenate([[0.0], np.cumsum(speed * np.cos(theta_) * dt)[:-1]]),
                np.concatenate([[0.0], np.cumsum(speed * np.sin(theta_) * dt)[:-1]]), theta_)

    x, y, theta = integrate(omega)
    x_ref, y_ref, theta_ref = integrate(speed * reference_curvature)

    # Steering joints' body velocity (D_i, N_i); wheel angles follow it while the base moves.
    joint_d = speed[:, None] - omega[:, None] * a_[None, :]
    joint_n = omega[:, None] * b[None, :]
    joint_speed = np.hypot(joint_d, joint_n)
    beta = np.unwrap(np.arctan2(joint_n, joint_d), axis=0)
    at_rest = joint_speed[:, 0] < 1e-9
    beta[at_rest & (t < t[start[0]])] = 0.0  # parallel before the start: the ICR at infinity
    last_moving = stopping[-1]
    beta[last_moving + 1:] = beta[last_moving]  # wheels hold their angles once stopped
    noicr = phase["NoICR"]
    start_angles = rng.uniform(-1.0, 1.0, n_wheels)
    beta[noicr] = start_angles * (1 - np.linspace(0, 1, len(noicr)))[:, None]  # NoICR regulates to parallel
    steer_rate = np.gradient(beta, dt, axis=0)
    drive_velocity = joint_speed + d * (omega[:, None] + steer_rate)

    v1 = joint_speed[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(v1 > 1e-9, omega / v1, 0.0)
        icr_body_y = np.where(np.abs(kappa) > 1e-9, speed / omega, np.nan)
    kappa[noicr] = np.nan
    kappa[last_moving + 1:] = kappa[last_moving]  # at rest the ICR is where the wheel axes still meet
    icr_body_y[last_moving + 1:] = icr_body_y[last_moving]
    icr_x = x - np.sin(theta) * icr_body_y
    icr_y = y + np.cos(theta) * icr_body_y
    a = np.gradient(v1, dt)
    a_omega = np.gradient(omega, dt)
    omega1 = steer_rate[:, 0].copy()
    for column in (a, a_omega, omega1):
        column[noicr] = np.nan
    e_p = np.hypot(x - x_ref, y - y_ref)
    e_theta = _wrap(theta - theta_ref)

    step_ms = rng.lognormal(np.log(3.0), 0.3, steps)
    solve_ms = np.where(state == "Moving", rng.lognormal(np.log(1.0), 0.25, steps), np.nan)

    columns = {"t": t, "state": state, "x": x, "y": y, "theta": theta, "x_ref": x_ref, "y_ref": y_ref,
               "theta_ref": theta_ref, "v1": v1, "omega": omega, "a": a, "a_omega": a_omega, "omega1": omega1}
    for prefix, values in (("beta", beta), ("steer_rate", steer_rate), ("drive_velocity", drive_velocity)):
        columns |= {f"{prefix}_{i + 1}": values[:, i] for i in range(n_wheels)}
    columns |= {"step_ms": step_ms, "solve_ms": solve_ms, "kappa": kappa, "icr_x": icr_x, "icr_y": icr_y,
                "slip": np.zeros(steps), "slack": np.zeros(steps), "stg_ms": 0.6 * step_ms, "linearise_ms": 0.2 * step_ms,
                "e_p": e_p, "e_theta": e_theta}

    folder.mkdir(parents=True, exist_ok=True)
    with (folder / "log.csv").open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns)
        for k in range(steps):
            writer.writerow(["" if isinstance(v[k], float) and math.isnan(v[k]) else v[k] for v in columns.values()])

    in_moving = state == "Moving"
    states = [name for k, name in enumerate(state) if k == 0 or name != state[k - 1]]
    summary = {
        "robot": "mpo700" if n_wheels == 4 else f"swerve{n_wheels}", "trajectory": trajectory, "solver": solver,
        "target": "sim", "rate_hz": rate_hz, "steps": steps, "duration_s": float(t[-1]), "fsm_states": states,
        "tracking": {"e_p_avg": float(e_p[in_moving].mean()), "e_p_max": float(e_p[in_moving].max()),
                     "e_theta_avg": float(np.abs(e_theta[in_moving]).mean()),
                     "e_theta_max": float(np.abs(e_theta[in_moving]).max())},
        "final": {"e_p": float(e_p[-1]), "e_theta": float(e_theta[-1])},
        "bounds": {"drive_velocity_max_abs": float(np.abs(drive_velocity).max()),
                   "steer_velocity_max_abs": float(np.abs(steer_rate).max()),
                   "drive_acceleration_max_abs": float(np.nanmax(np.abs(a))), "violations": 0},
        "singularity": {"min_joint_speed": float(joint_speed[in_moving].min()), "steering_flips": 0},
        "timing_ms": {"step_p50": float(np.percentile(step_ms, 50)), "step_p99": float(np.percentile(step_ms, 99)),
                      "step_max": float(step_ms.max()),
                      "solve_p50": float(np.nanpercentile(solve_ms, 50)),
                      "solve_p99": float(np.nanpercentile(solve_ms, 99))},
        "solver_failures": 0,
        "geometry": {"wheels": wheels.tolist(), "caster_offset": d, "wheel_radius": r},
        "limits": LIMITS, "robot_file": "robot.yaml", "trajectory_file": "trajectory.yaml",
        "slack_steps": 0, "fallback_steps": 0, "slip_max": 0.0,
    }
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    return folder


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return write_run(tmp_path_factory.mktemp("runs") / "circle-run")


@pytest.fixture(scope="module")
def run(run_dir):
    return load_run(run_dir)


# --- loading ---------------------------------------------------------------------------------------------


def test_load_run_reads_geometry_limits_and_empty_cells_as_nan(run, run_dir):
    assert run.name == "circle-run"
    assert run.n_wheels == 4
    np.testing.assert_allclose(run.wheels, MPO700_WHEELS)
    assert run.limits["steer_velocity"] == (-2.0, 2.0)
    assert run.per_wheel("beta").shape == (len(run.t), 4)
    assert set(run.state) == {"NoICR", "Ready", "Starting", "Moving", "Stopping"}
    assert np.isnan(run.columns["kappa"][run.state == "NoICR"]).all()
    assert np.isnan(run.columns["solve_ms"][run.state != "Moving"]).all()
    assert run.tracking["e_p_max"] == json.loads((run_dir / "summary.json").read_text())["tracking"]["e_p_max"]


@pytest.mark.parametrize("fault, file", [
    ("missing folder", None),
    ("no summary", "summary.json"),
    ("invalid json", "summary.json"),
    ("summary without geometry", "summary.json"),
    ("empty log", "log.csv"),
    ("header only", "log.csv"),
    ("missing column", "log.csv"),
    ("bad number", "log.csv"),
    ("unknown state", "log.csv"),
    ("empty pose", "log.csv"),
    ("wheel count mismatch", "log.csv"),
])
def test_bad_run_folder_raises_naming_folder_and_file(tmp_path, fault, file):
    folder = tmp_path / "broken-run"
    if fault != "missing folder":
        write_run(folder, moving_seconds=1.0)
    log, summary_file = folder / "log.csv", folder / "summary.json"
    if fault == "no summary":
        summary_file.unlink()
    elif fault == "invalid json":
        summary_file.write_text('{"robot": "mpo700",')
    elif fault == "summary without geometry":
        summary = json.loads(summary_file.read_text())
        del summary["geometry"]
        summary_file.write_text(json.dumps(summary))
    elif fault == "empty log":
        log.write_text("")
    elif fault == "header only":
        log.write_text(log.read_text().splitlines()[0] + "\n")
    elif fault == "missing column":
        rows = list(csv.reader(io.StringIO(log.read_text())))
        drop = rows[0].index("drive_velocity_3")
        log.write_text("\n".join(",".join(c for i, c in enumerate(row) if i != drop) for row in rows) + "\n")
    elif fault == "bad number":
        lines = log.read_text().splitlines()
        cells = lines[5].split(",")
        cells[2] = "abc"  # column x
        lines[5] = ",".join(cells)
        log.write_text("\n".join(lines) + "\n")
    elif fault == "empty pose":
        lines = log.read_text().splitlines()
        cells = lines[3].split(",")
        cells[4] = ""  # column theta
        lines[3] = ",".join(cells)
        log.write_text("\n".join(lines) + "\n")
    elif fault == "unknown state":
        log.write_text(log.read_text().replace(",Moving,", ",Cruising,", 1))
    elif fault == "wheel count mismatch":
        summary = json.loads(summary_file.read_text())
        summary["geometry"]["wheels"].append([0.0, 0.3])
        summary_file.write_text(json.dumps(summary))

    with pytest.raises(RunFolderError) as error:
        load_run(folder)
    message = str(error.value)
    assert str(folder) in message
    assert "\n" not in message
    if file:
        assert file in message
    if fault == "missing column":
        assert "drive_velocity_3" in message
    if fault == "bad number":
        assert "line 6" in message and "'x'" in message


def test_make_report_checks_every_folder_before_writing(tmp_path, run_dir):
    out = tmp_path / "report"
    with pytest.raises(RunFolderError, match="nowhere"):
        make_report([run_dir, tmp_path / "nowhere"], out=out, progress=False)
    assert not out.exists()


# --- figures ---------------------------------------------------------------------------------------------


def _gid_patches(ax, prefix: str):
    return [patch for patch in ax.patches if (patch.get_gid() or "").startswith(prefix)]


def _dashed_levels(ax) -> set[float]:
    return {round(float(line.get_ydata()[0]), 9) for line in ax.lines if line.get_linestyle() == "--"}


def _has_unit(label: str) -> bool:
    return re.search(r"\[[^\]]+\]", label) is not None


def test_wheel_velocities_figure_has_one_line_per_wheel_bounds_and_shading(run):
    figure = wheel_velocities_figure(run)
    ax_drive, ax_steer, strip = figure.axes
    assert "[m/s]" in ax_drive.get_ylabel() and "[rad/s]" in ax_steer.get_ylabel()
    assert ax_steer.get_xlabel() == "time [s]"
    for ax, limit in ((ax_drive, "drive_velocity"), (ax_steer, "steer_velocity")):
        wheels = [line for line in ax.lines if line.get_gid() == "wheel"]
        # The MPO-700's wheels by where the robot file puts them, in its order.
        assert [line.get_label() for line in wheels] == ["front-right", "front-left", "rear-left", "rear-right"]
        assert [to_rgba(line.get_color()) for line in wheels] == [to_rgba(wheel_colour(i)) for i in range(4)]
        assert _dashed_levels(ax) == set(LIMITS[limit])
        assert not _gid_patches(ax, "state:")  # the states are in the strip, not blended with the ICR's blue
        icr = _gid_patches(ax, "icr-infinity")
        assert icr and all(to_rgba(p.get_facecolor())[:3] == to_rgba(ICR_INFINITY_COLOUR)[:3] for p in icr)
    bands = _gid_patches(strip, "state:")
    assert {patch.get_gid().split(":")[1] for patch in bands} == set(STATE_COLOURS)
    assert all(patch.get_alpha() in (None, 1.0) for patch in bands)  # opaque
    colour = {patch.get_gid().split(":")[1]: to_rgba(patch.get_facecolor()) for patch in bands}
    assert colour["Starting"] == colour["Stopping"]  # shaded alike, as the paper's green areas
    assert len(set(colour.values())) == len(colour) - 1
    title = figure.get_suptitle()
    assert "mpo700" in title and "circle-tangent" in title and "clarabel-rti" in title and "target sim" in title
    legend_texts = {text.get_text() for legend in figure.legends for text in legend.get_texts()}
    assert {"front-right", "bound", "Moving", "Starting / Stopping", "Ready"} <= legend_texts
    assert any(text.startswith("ICR at infinity") for text in legend_texts)


def test_a_run_without_stopping_is_titled_as_the_ablation_and_marks_its_safety_stop(tmp_path):
    from swmrctl.report.timeline import SAFETY_STOP

    folder = write_run(tmp_path / "without-stopping")
    summary = json.loads((folder / "summary.json").read_text())
    summary |= {"without": ["stopping"], "moving_ended_by": "overrun_safety_stop",
                "events": [{"t": 0.04, "event": "reference overrun: safety stop"}]}
    (folder / "summary.json").write_text(json.dumps(summary))
    figure = wheel_velocities_figure(load_run(folder))
    assert "without Stopping (ablation)" in figure.get_suptitle()
    ax_drive, ax_steer, strip = figure.axes
    assert all(any(line.get_gid() == "safety-stop" and line.get_xdata()[0] == 0.04 for line in ax.lines)
               for ax in (ax_drive, ax_steer))
    legend_texts = {text.get_text() for legend in figure.legends for text in legend.get_texts()}
    assert "Stopping" not in " ".join(legend_texts) and SAFETY_STOP in legend_texts
    assert any(text.startswith("safety stop (t = 0.04 s)") for text in legend_texts)


def test_icr_highlight_covers_the_straight_start_and_only_where_kappa_is_near_zero(run):
    ax = wheel_velocities_figure(run).axes[0]
    spans = [(p.get_x(), p.get_x() + p.get_width()) for p in _gid_patches(ax, "icr-infinity")]
    starting = run.t[run.state == "Starting"]
    assert any(low <= starting[0] and starting[-1] <= high for low, high in spans)
    circling = run.t[(run.state == "Moving") & (np.abs(run.columns["kappa"]) > 0.5)]
    assert not any(low <= t_ < high for t_ in circling for low, high in spans)


def test_no_icr_highlight_when_the_icr_never_goes_far(tmp_path):
    folder = write_run(tmp_path / "run", moving_seconds=1.0)
    rows = list(csv.DictReader((folder / "log.csv").open()))
    for row in rows:
        if row["kappa"] and abs(float(row["kappa"])) < 0.02:
            row["kappa"] = "1.0"
    with (folder / "log.csv").open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    figure = wheel_velocities_figure(load_run(folder))
    assert not _gid_patches(figure.axes[0], "icr-infinity")
    legend_texts = {text.get_text() for legend in figure.legends for text in legend.get_texts()}
    assert not any(text.startswith("ICR at infinity") for text in legend_texts)


@pytest.mark.parametrize("n_wheels", [2, 3, 6])
def test_wheel_velocities_figure_follows_the_number_of_wheels(tmp_path, n_wheels):
    run = load_run(write_run(tmp_path / "run", n_wheels=n_wheels, moving_seconds=1.0))
    for ax in wheel_velocities_figure(run).axes:
        if ax.get_gid() != "fsm-strip":
            assert len([line for line in ax.lines if line.get_gid() == "wheel"]) == n_wheels


def test_inputs_errors_figure_shows_inputs_and_errors_with_units(run):
    figure = inputs_errors_figure([run])
    *data, strip = figure.axes
    assert strip.get_gid() == "fsm-strip" and _gid_patches(strip, "state:")
    labels = [ax.get_ylabel() for ax in data]
    assert len(labels) == 5
    for symbol in ("$a$", r"$a_\omega$", r"$\omega_1$", "$e_p$", r"$e_\theta$"):
        assert any(symbol in label for label in labels), symbol
    assert all(_has_unit(label) for label in labels)
    assert {ax.get_xlabel() for ax in (figure.axes[2], figure.axes[4])} == {"time [s]"}
    for ax in data:
        assert _gid_patches(ax, "icr-infinity") and not _gid_patches(ax, "state:")
    ax_a = figure.axes[0]
    assert _dashed_levels(ax_a) == set(LIMITS["drive_acceleration"])
    np.testing.assert_allclose(figure.axes[3].lines[0].get_ydata(), run.columns["e_p"])


def test_inputs_errors_overlay_draws_one_line_per_run_without_shading(tmp_path, run):
    other = load_run(write_run(tmp_path / "other-run", solver="osqp-rti", seed=1))
    figure = inputs_errors_figure([run, other])
    for ax in figure.axes:
        assert not _gid_patches(ax, "state:")
        named = [line for line in ax.lines if line.get_label() in ("circle-run", "other-run")]
        assert len(named) == 2
        assert named[0].get_color() != named[1].get_color()
    assert "clarabel-rti, osqp-rti" in figure.get_suptitle()


def test_path_figure_draws_paths_snapshots_wheels_and_icr(run):
    figure = path_figure([run])
    (ax,) = figure.axes
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert ax.get_aspect() == 1.0
    assert [line.get_gid() for line in ax.lines].count("reference") == 1
    assert [line.get_gid() for line in ax.lines].count("actual") == 1
    footprints = [p for p in ax.patches if p.get_gid() == "footprint" and not p.get_fill()]
    wheels = [line for line in ax.lines if line.get_gid() == "wheel"]
    assert 6 <= len(footprints) <= 8
    assert len(wheels) == 4 * len(footprints)
    # Each wheel sits one caster offset from its joint and is one wheel diameter long.
    lengths = [np.hypot(*np.diff(np.transpose(line.get_xydata()), axis=1).ravel()) for line in wheels]
    np.testing.assert_allclose(lengths, 2 * run.wheel_radius)
    icrs = [line for line in ax.lines if line.get_gid() == "icr"]
    assert icrs  # the circle's centre, once the NMPC has moved the ICR there
    centre = np.array([0.0, 1.0])
    assert min(np.hypot(*(line.get_xydata()[0] - centre)) for line in icrs) < 0.2
    assert len([line for line in ax.lines if line.get_gid() == "icr-ray"]) == 4 * len(icrs)
    legend_texts = {text.get_text() for legend in figure.legends for text in legend.get_texts()}
    assert {"reference", "actual", "rear-right"} <= legend_texts


def test_wheel_colours_match_across_figures(run):
    in_time = [line.get_color() for line in wheel_velocities_figure(run).axes[0].lines if line.get_gid() == "wheel"]
    in_plane = [line.get_color() for line in path_figure([run]).axes[0].lines if line.get_gid() == "wheel"][:4]
    assert [to_rgba(c) for c in in_time] == [to_rgba(c) for c in in_plane]


def test_step_time_figure_marks_p50_and_p99(run):
    figure = step_time_figure([run])
    ax_step, ax_solve, series = figure.axes
    assert ax_step.get_xlabel() == "control step time [ms]" and ax_solve.get_xlabel() == "solve time [ms]"
    for ax, column in ((ax_step, "step_ms"), (ax_solve, "solve_ms")):
        values = run.columns[column][np.isfinite(run.columns[column])]
        (p50,) = [line for line in ax.lines if line.get_gid() == "p50"]
        (p99,) = [line for line in ax.lines if line.get_gid() == "p99"]
        assert p50.get_xdata()[0] == pytest.approx(np.percentile(values, 50))
        assert p99.get_xdata()[0] == pytest.approx(np.percentile(values, 99))
        assert ax.patches  # the histogram
    assert "13.3 ms" in ax_step.get_title()
    # The control period on the histogram and on the series of every step, the steps beyond it counted.
    (period,) = [line for line in ax_step.lines if line.get_gid() == "period"]
    assert period.get_xdata()[0] == pytest.approx(1000 / 75)
    beyond = int(np.sum(run.columns["step_ms"] > 1000 / 75))
    assert f"{beyond} steps beyond" in period.get_label()
    (steps,) = [line for line in series.lines if line.get_gid() == "step-series"]
    np.testing.assert_array_equal(steps.get_ydata(), run.columns["step_ms"])
    assert [line.get_ydata()[0] for line in series.lines if line.get_gid() == "period"] == [pytest.approx(1000 / 75)]


# --- Table II --------------------------------------------------------------------------------------------


def _table_files(folder: Path):
    csv_rows = list(csv.DictReader((folder / "table2.csv").open()))
    md_rows = [line for line in (folder / "table2.md").read_text().splitlines()
               if line.startswith("|") and not line.startswith("|---")][1:]
    tex = (folder / "table2.tex").read_text()
    return csv_rows, md_rows, tex


def _tex_rows(tex: str) -> list[list[str]]:
    body = tex.split(r"\midrule")[1].split(r"\bottomrule")[0]
    return [[cell.strip() for cell in row.split("&")] for row in body.split(r"\\") if row.strip()]


def test_table2_files_hold_the_summary_numbers_and_the_paper_row(tmp_path, run_dir):
    folder = make_report([run_dir], out=tmp_path / "report", progress=False)
    tracking = json.loads((run_dir / "summary.json").read_text())["tracking"]
    csv_rows, md_rows, tex = _table_files(folder)

    assert [row["run"] for row in csv_rows] == ["circle-run", PAPER_LABEL]
    ours, paper = csv_rows
    assert (ours["robot"], ours["trajectory"], ours["solver"]) == ("mpo700", "circle-tangent", "clarabel-rti")
    assert (ours["pose"], paper["pose"]) == ("fed back", "odometry")  # this folder has no true pose
    for column, key in (("e_p_avg_m", "e_p_avg"), ("e_p_max_m", "e_p_max"), ("e_theta_avg_rad", "e_theta_avg"),
                        ("e_theta_max_rad", "e_theta_max")):
        assert float(ours[column]) == tracking[key]
    assert [float(paper[c]) for c in ("e_p_avg_m", "e_p_max_m", "e_theta_avg_rad", "e_theta_max_rad")] == [
        0.021, 0.053, 0.001, 0.047]

    assert len(md_rows) == 2
    md_cells = [cell.strip() for cell in md_rows[0].strip("|").split("|")]
    assert md_cells[0] == "circle-run"
    assert float(md_cells[6]) == pytest.approx(tracking["e_p_avg"], abs=5e-5)
    assert float(md_cells[9]) == pytest.approx(tracking["e_theta_max"], abs=5e-5)
    assert PAPER_LABEL in md_rows[1] and "0.053" in md_rows[1]

    assert tex.count(r"\begin{tabular}{llllllrrrr}") == 1 and tex.count(r"\end{tabular}") == 1
    tex_rows = _tex_rows(tex)
    assert len(tex_rows) == 2 and all(len(row) == 10 for row in tex_rows)
    assert float(tex_rows[0][7]) == pytest.approx(tracking["e_p_max"], abs=5e-5)
    assert PAPER_LABEL in tex_rows[1][0] and tex_rows[1][6:] == ["0.021", "0.053", "0.001", "0.047"]
    assert (ours["target"], paper["target"]) == (json.loads((run_dir / "summary.json").read_text()).get("target", ""),
                                                 "hardware")

    report = (folder / "report.md").read_text()
    assert "| circle-run |" in report and PAPER_LABEL in report
    for figure in ("wheel_velocities", "inputs_errors", "path", "step_time"):
        assert f"]({figure}.png)" in report and (folder / f"{figure}.png").stat().st_size > 0


def with_true_pose(run_dir: Path, folder: Path, drift: float) -> Path:
    """A copy of run_dir whose target knew the true pose: the fed-back pose drifts from it by `drift` m per s in
    y, and summary.json holds the true pose's errors."""
    shutil.copytree(run_dir, folder)
    with (run_dir / "log.csv").open(newline="") as file:
        rows = list(csv.reader(file))
    header = rows[0]
    at = {name: header.index(name) for name in ("t", "x", "y", "theta", "x_ref", "y_ref", "state")}
    e_p = []
    with (folder / "log.csv").open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(header + ["x_true", "y_true", "theta_true"])
        for row in rows[1:]:
            x, y_true = float(row[at["x"]]), float(row[at["y"]]) + drift * float(row[at["t"]])
            writer.writerow(row + [row[at["x"]], repr(y_true), row[at["theta"]]])
            if row[at["state"]] == "Moving":
                e_p.append(math.hypot(x - float(row[at["x_ref"]]), y_true - float(row[at["y_ref"]])))
    summary = json.loads((folder / "summary.json").read_text())
    summary["tracking_true"] = {**summary["tracking"], "e_p_avg": float(np.mean(e_p)), "e_p_max": float(max(e_p))}
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_table2_uses_the_true_pose_and_the_figures_draw_it_where_it_differs(tmp_path, run_dir):
    drifted = load_run(with_true_pose(run_dir, tmp_path / "drifted", drift=0.01))
    assert drifted.truth_differs
    truth = drifted.summary["tracking_true"]
    folder = make_report([drifted.folder], out=tmp_path / "report", progress=False)
    csv_rows, _, tex = _table_files(folder)
    assert csv_rows[0]["pose"] == "true" and float(csv_rows[0]["e_p_avg_m"]) == truth["e_p_avg"]
    assert float(csv_rows[0]["e_p_avg_m"]) != drifted.summary["tracking"]["e_p_avg"]
    assert "true pose: e_p avg / max [m]" in (folder / "report.md").read_text()

    path = path_figure([drifted])
    (true_line,) = [line for line in path.axes[0].lines if line.get_gid() == "true"]
    np.testing.assert_allclose(true_line.get_ydata(), drifted.columns["y_true"])
    errors = inputs_errors_figure([drifted])
    true_errors = [line for ax in errors.axes for line in ax.lines if line.get_gid() == "true-error"]
    assert len(true_errors) == 2
    moving = drifted.state == "Moving"
    assert np.mean(true_errors[0].get_ydata()[moving]) == pytest.approx(truth["e_p_avg"])

    # A truth equal to the pose fed back (the ideal simulator) draws nothing twice; Table II still says "true".
    same = load_run(with_true_pose(run_dir, tmp_path / "same", drift=0.0))
    assert not same.truth_differs
    assert not [line for line in path_figure([same]).axes[0].lines if line.get_gid() == "true"]
    assert not [line for ax in inputs_errors_figure([same]).axes for line in ax.lines
                if line.get_gid() == "true-error"]
    assert table2_rows([same])[0].pose == "true"


def test_table2_has_one_row_per_run_and_no_paper_row_for_other_trajectories(tmp_path, run_dir):
    lemniscate = write_run(tmp_path / "lemniscate_run", trajectory="lemniscate", moving_seconds=1.0)
    slalom = write_run(tmp_path / "slalom-run", trajectory="slalom", moving_seconds=1.0)
    folder = make_report([run_dir, lemniscate, slalom], out=tmp_path / "report", progress=False)
    csv_rows, md_rows, tex = _table_files(folder)
    assert [row["run"] for row in csv_rows] == ["circle-run", PAPER_LABEL, "lemniscate_run", "slalom-run",
                                                PAPER_LABEL]
    assert [float(csv_rows[-1][c]) for c in ("e_p_avg_m", "e_p_max_m")] == list(PAPER_TABLE2["slalom"][:2])
    assert len(md_rows) == 5 and len(_tex_rows(tex)) == 5
    assert r"lemniscate\_run" in tex  # LaTeX-escaped
    # Without overlay, each run has its own folder of figures.
    for name in ("circle-run", "lemniscate_run", "slalom-run"):
        assert (folder / name / "wheel_velocities.png").is_file() and (folder / name / "path.png").is_file()


def test_table2_runs_of_one_paper_trajectory_on_several_targets_share_one_paper_row(tmp_path, run_dir):
    other = tmp_path / "circle-run-mujoco"
    shutil.copytree(run_dir, other)
    summary = json.loads((other / "summary.json").read_text())
    (other / "summary.json").write_text(json.dumps({**summary, "target": "mujoco"}))
    slalom = write_run(tmp_path / "slalom-run", trajectory="slalom", moving_seconds=1.0)
    rows = table2_rows([load_run(run_dir), load_run(other), load_run(slalom), load_run(run_dir)])
    assert [(row.run, row.target) for row in rows] == [
        ("circle-run", summary.get("target", "")), ("circle-run-mujoco", "mujoco"), (PAPER_LABEL, "hardware"),
        ("slalom-run", summary.get("target", "")), (PAPER_LABEL, "hardware"),
        ("circle-run", summary.get("target", "")), (PAPER_LABEL, "hardware")]
    assert [row.trajectory for row in rows if row.from_paper] == ["circle-tangent", "slalom", "circle-tangent"]


def test_runs_with_the_same_folder_name_get_distinct_rows(tmp_path):
    first = write_run(tmp_path / "a" / "run", moving_seconds=1.0)
    second = write_run(tmp_path / "b" / "run", trajectory="line", moving_seconds=1.0, path="line")
    folder = make_report([first, second], out=tmp_path / "report", progress=False)
    csv_rows, _, _ = _table_files(folder)
    assert [row["run"] for row in csv_rows if row["run"] != PAPER_LABEL] == ["run", "run-2"]
    assert (folder / "run-2" / "path.png").is_file()


# --- make_report -----------------------------------------------------------------------------------------


def test_default_report_folder(tmp_path, monkeypatch):
    one = write_run(tmp_path / "one", moving_seconds=1.0)
    assert make_report([one], progress=False) == one / "report"
    monkeypatch.chdir(tmp_path)
    two = write_run(tmp_path / "two", moving_seconds=1.0)
    folder = make_report([one, two], progress=False)
    assert folder.parent.resolve() == tmp_path.resolve() and folder.name.startswith("report-")
    assert (folder / "table2.csv").is_file()


def test_overlay_shares_the_time_and_plane_figures(tmp_path, run_dir):
    other = write_run(tmp_path / "other-run", solver="osqp-rti", moving_seconds=4.0, seed=2)
    folder = make_report([run_dir, other], out=tmp_path / "compare", overlay=True, progress=False)
    for name in ("inputs_errors", "path", "step_time"):
        assert (folder / f"{name}.png").is_file()
    for run_name in ("circle-run", "other-run"):
        assert (folder / run_name / "wheel_velocities.png").is_file()
        assert not (folder / run_name / "path.png").exists()


@pytest.mark.parametrize("fmt, magic", [("svg", b"<?xml"), ("pdf", b"%PDF")])
def test_vector_formats(tmp_path, fmt, magic):
    folder = make_report([write_run(tmp_path / "run", moving_seconds=1.0)], out=tmp_path / "report", fmt=fmt,
                         progress=False)
    for name in ("wheel_velocities", "inputs_errors", "path", "step_time"):
        assert (folder / f"{name}.{fmt}").read_bytes().startswith(magic)
    if fmt == "pdf":
        assert "[Path in the plane (run)](path.pdf)" in (folder / "report.md").read_text()


def test_unknown_format_is_a_value_error(run_dir, tmp_path):
    with pytest.raises(ValueError, match="jpg"):
        make_report([run_dir], out=tmp_path / "report", fmt="jpg", progress=False)


def test_animation_writes_a_gif_with_several_frames(tmp_path):
    run_dir = write_run(tmp_path / "run", moving_seconds=1.0)
    folder = make_report([run_dir], out=tmp_path / "report", animate=True, progress=False)
    with Image.open(folder / "animation.gif") as gif:
        assert 1 < gif.n_frames <= 200
    assert "](animation.gif)" in (folder / "report.md").read_text()

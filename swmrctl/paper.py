"""`swmrctl paper --out DIR`: the paper's figures and Table II, its ablations and the baselines, in one command.

It runs every scenario the page needs on the simulator into DIR/runs/<name>/ (run folders as `swmrctl track`
writes them), draws DIR/figures/*.png from them with the report's figures, and writes DIR/index.md: each figure
beside a sentence on what the paper shows in it, Table II beside the paper's hardware numbers, the two
ablations of Sect. IV and the baseline comparison. A run whose folder holds a summary of the same scenario
is reused unless `force`.

The scenarios are named by role (`Scenarios`): a test or a user may put shorter trajectories in each role.
Table II is measured on every target of TABLE2_TARGETS that is installed: the ideal simulator, and MuJoCo
(`--target mujoco`, its default options: the pose fed back from wheel odometry, as on the paper's hardware)
when the package `mujoco` is importable; the page says so when it is not. Those runs are `<role>-nmpc-<target>`
(the simulator's are `<role>-nmpc`), their rows in Table II grouped by trajectory, one row per target, with
the errors of the true pose, and the paper's hardware row after them: the rows `swmrctl report` gives of the
same folders in the same order.
"""

from __future__ import annotations

import csv
import importlib.util
import json
from dataclasses import dataclass
from pathlib import Path

import solvers as registry
from hw.targets import TARGETS

from .baselines import CONTROLLERS
from .errors import BadInput
from .interfaces import install_hint
from .run.log_schema import SUMMARY_FILE

TABLE2_TARGETS = ("sim", "mujoco")  # the targets Table II is measured on, those installed (module docstring)
# The package a target needs beyond the core's, from the targets' registry.
TARGET_PACKAGES = {name: info.package for name, info in TARGETS.items() if info.package is not None}
FIGURE_FORMAT = "png"


@dataclass(frozen=True, kw_only=True)
class Scenarios:
    """The trajectory of each role (a shipped name or a file) and the robot and backend of every run."""

    quick_slalom: str = "quick-slalom"  # Figs. 5, 6, 7, the ablations, the feasible baseline comparison
    circle_tangent: str = "circle-tangent"  # Table II, Fig. 8a
    circle_inward: str = "circle-inward"  # Table II, Figs. 8b and 9
    slalom: str = "slalom"  # Table II, Fig. 8c
    infeasible: str = "circle-fast"  # the baseline comparison on a trajectory too fast for the wheels
    robot: str = "mpo700"
    solver: str = registry.DEFAULT

    def trajectory(self, role: str) -> str:
        return getattr(self, role.replace("-", "_"))


TABLE2_ROLES = ("circle-tangent", "circle-inward", "slalom")  # the paper's Table II, in its order
BASELINE_ROLES = ("quick-slalom", "slalom", "circle-tangent", "circle-inward", "infeasible")


@dataclass(frozen=True)
class PaperRun:
    role: str  # which trajectory of Scenarios
    controller: str = "nmpc"
    without: tuple[str, ...] = ()
    target: str = "sim"

    @property
    def name(self) -> str:
        parts = [self.role, self.controller, *(f"without-{state}" for state in self.without)]
        return "-".join(parts + ([self.target] if self.target != "sim" else []))


@dataclass(frozen=True)
class PaperFigure:
    stem: str  # file name in DIR/figures, without the format's suffix
    paper: str  # the paper's figure
    kind: str  # which report figure: wheel_velocities, inputs_errors or path
    runs: tuple[PaperRun, ...]
    says: str  # what the paper shows in it


QUICK = PaperRun("quick-slalom")
WITHOUT_STOPPING = PaperRun("quick-slalom", without=("stopping",))
WITHOUT_STARTING = PaperRun("quick-slalom", without=("starting",))

FIGURES = (
    PaperFigure("fig5_quick_slalom_wheels", "Fig. 5", "wheel_velocities", (QUICK,),
                "The wheels' driving and steering velocities on the quick slalom with tangent orientation, with the "
                "FSM state and where the ICR is at infinity (blue): Starting's open loop until the configuration is "
                "singularity-free, then the NMPC, whose driving velocities reach their bound because the reference is "
                "too quick for the base, then Stopping."),
    PaperFigure("fig6_quick_slalom_inputs_errors", "Fig. 6", "inputs_errors", (QUICK,),
                "The NMPC's inputs and the tracking errors on the quick slalom: the error grows while the drives are "
                "saturated, and shrinks again as the NMPC keeps their velocities high."),
    PaperFigure("fig7_quick_slalom_without_stopping", "Fig. 7", "wheel_velocities", (WITHOUT_STOPPING,),
                "The same trajectory without Stopping: at the end of the motion the wheels' driving and steering "
                "velocities grow, because the state trajectory asks for large values as v_1S goes to zero under the "
                "NMPC."),
    PaperFigure("fig8a_circle_tangent_path", "Fig. 8a", "path", (PaperRun("circle-tangent"),),
                "Snapshots of the base on the circle with tangent orientation: it starts with the ICR at infinity "
                "(all wheels parallel) and the NMPC moves it to the circle's centre; the front stays tangent."),
    PaperFigure("fig8b_circle_inward_path", "Fig. 8b", "path", (PaperRun("circle-inward"),),
                "Snapshots on the circle with inward orientation: the front always points at the centre."),
    PaperFigure("fig8c_slalom_path", "Fig. 8c", "path", (PaperRun("slalom"),),
                "Snapshots on the slalom with tangent orientation, where the ICR must pass through infinity."),
    PaperFigure("fig9_circle_inward_wheels", "Fig. 9", "wheel_velocities", (PaperRun("circle-inward"),),
                "The wheels' driving and steering velocities on the circle with inward orientation: once the NMPC is "
                "active the ICR moves to the circle's centre and the trajectory is followed."),
    PaperFigure("baselines_quick_slalom_path", "(baselines)", "path",
                tuple(PaperRun("quick-slalom", c) for c in CONTROLLERS),
                "Not in the paper: the three controllers' paths on the quick slalom, overlaid."),
    PaperFigure("baselines_infeasible_path", "(baselines)", "path",
                tuple(PaperRun("infeasible", c) for c in CONTROLLERS),
                "Not in the paper: the three controllers' paths on the infeasibly fast trajectory, overlaid."),
)


def installed_targets() -> tuple[str, ...]:
    """The targets of TABLE2_TARGETS whose package can be imported here."""
    return tuple(target for target in TABLE2_TARGETS
                 if target not in TARGET_PACKAGES or importlib.util.find_spec(TARGET_PACKAGES[target]) is not None)


def table2_runs(targets: tuple[str, ...]) -> list[PaperRun]:
    """Table II's runs in the page's order: by trajectory in the paper's order, each on every target."""
    return [PaperRun(role, target=target) for role in TABLE2_ROLES for target in targets]


def paper_runs(targets: tuple[str, ...] | None = None) -> list[PaperRun]:
    """Every run the page needs, each once, in the order they are made (Table II's on `targets`, by default
    those installed)."""
    wanted = [QUICK, WITHOUT_STOPPING, WITHOUT_STARTING]
    wanted += table2_runs(installed_targets() if targets is None else targets)
    wanted += [PaperRun(role, controller) for role in BASELINE_ROLES for controller in CONTROLLERS]
    for figure in FIGURES:
        wanted += figure.runs
    return list(dict.fromkeys(wanted))


def _finished(folder: Path, run: PaperRun) -> bool:
    """The folder holds the summary of this very scenario (controller, ablations, target), run to its end."""
    path = folder / SUMMARY_FILE
    if not path.is_file():
        return False
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return False
    return (summary.get("controller") == run.controller and summary.get("without") == sorted(run.without)
            and summary.get("target") == run.target and summary.get("result", {}).get("completed", True))


def paper(out: Path, *, scenarios: Scenarios = Scenarios(), force: bool = False, progress: bool = True,
          engine=None) -> Path:
    """Make (or reuse) every run on the sweep's engine (`engine` None: here, one after another), draw every
    figure, write out/index.md; returns its path.

    Raises BadInput for a robot, trajectory or backend that cannot be used (before any run is made).
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from .config import ConfigError, load_robot, load_trajectory

    try:
        registry.get(scenarios.solver)
        load_robot(scenarios.robot)
        for role in BASELINE_ROLES:
            load_trajectory(scenarios.trajectory(role))
    except (ConfigError, registry.BackendUnavailable) as exc:
        raise BadInput(str(exc)) from exc
    from dataclasses import replace

    from .compare import run_all
    from .sweep.engine import EngineOptions
    from .sweep.plan import single_run

    targets = installed_targets()
    runs = paper_runs(targets)
    folders = {run: out / "runs" / run.name for run in runs}
    make = [run for run in runs if force or not _finished(folders[run], run)]
    try:
        specs = {run.name: single_run(scenarios.robot, scenarios.trajectory(run.role), scenarios.solver,
                                      controller=run.controller, target=run.target, without=run.without)
                 for run in make}
    except ConfigError as exc:
        raise BadInput(str(exc)) from exc
    engine = replace(engine or EngineOptions(workers=0), progress=progress, label="paper: runs")
    outcome = run_all(specs, {run.name: folders[run] for run in make}, engine)
    failures: dict[PaperRun, str] = {run: outcome[run.name][1] for run in make if outcome[run.name][1]}
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[run]}"), TimeElapsedColumn(), console=Console(stderr=True),
                  disable=not progress, transient=True) as bar:
        task = bar.add_task("paper: figures", total=len(FIGURES), run="")
        loaded = _load(folders, failures)
        figures_dir = out / "figures"
        figures_dir.mkdir(parents=True, exist_ok=True)
        for figure in FIGURES:
            runs_of = [loaded[r] for r in figure.runs if r in loaded]
            if runs_of:
                _draw(figure, runs_of).savefig(figures_dir / f"{figure.stem}.{FIGURE_FORMAT}", format=FIGURE_FORMAT,
                                               dpi=150)
            bar.advance(task)
    index = out / "index.md"
    index.write_text(_index_markdown(scenarios, loaded, failures, targets), encoding="utf-8")
    _write_baselines_csv(out / "baselines.csv", loaded, failures)
    return index


def _load(folders: dict[PaperRun, Path], failures: dict[PaperRun, str]) -> dict:
    from .report import load_run

    return {run: load_run(folder) for run, folder in folders.items() if run not in failures}


def _draw(figure: PaperFigure, runs: list):
    from .report.figures import inputs_errors_figure, path_figure, wheel_velocities_figure

    if figure.kind == "wheel_velocities":
        return wheel_velocities_figure(runs[0])
    if figure.kind == "inputs_errors":
        return inputs_errors_figure(runs)
    return path_figure(runs)


# --- index.md ----------------------------------------------------------------------------------------------------


def _value(summary: dict, dotted: str):
    for part in dotted.split("."):
        summary = summary.get(part) if isinstance(summary, dict) else None
    return summary


def _number(value, pattern: str = "{:.3f}") -> str:
    return "—" if value is None or value != value else pattern.format(value)


def _ablation_markdown(loaded: dict, failures: dict) -> list[str]:
    from .run.summary import never_tracked

    lines = ["## The ablations of Sect. IV", ""]
    full, without_stopping = loaded.get(QUICK), loaded.get(WITHOUT_STOPPING)
    if full is not None and without_stopping is not None:
        key = "end_of_run.steer_velocity_max_abs"
        a, b = _value(full.summary, key), _value(without_stopping.summary, key)
        ratio = f" ({b / a:.1f} times)" if a and b is not None else ""
        lines += [
            f"**Without Stopping** (`swmrctl track --trajectory {full.trajectory} --without stopping`), the NMPC stays "
            f"in charge until the reference has ended plus the overrun; the largest steering rate asked for over the "
            f"reference's last {_value(full.summary, 'end_of_run.window_s'):g} s and after is "
            f"{_number(b)} rad/s, against {_number(a)} rad/s with Stopping{ratio}; the largest driving velocity "
            f"there {_number(_value(without_stopping.summary, 'end_of_run.drive_velocity_max_abs'))} m/s against "
            f"{_number(_value(full.summary, 'end_of_run.drive_velocity_max_abs'))} m/s. Commands beyond a bound: "
            f"{without_stopping.summary['bounds']['violations']} steps (the clamp holds what is sent within the "
            f"bounds). Moving ended by `{without_stopping.summary['moving_ended_by']}`.",
            "",
        ]
    starting = loaded.get(WITHOUT_STARTING)
    if starting is not None:
        why = never_tracked(starting.summary)
        outcome = (f"the run fails (`swmrctl track` exits with status 1): {why}" if why else
                   f"the run ends with Moving ended by `{starting.summary['moving_ended_by']}` after "
                   f"{starting.summary['solver_failures']} solver failures")
        lines += [f"**Without Starting** (`--without starting`), Moving begins from rest: {outcome}. The paper: "
                  "\"removing the Starting state from the FSM would result in a complete failure of the NMPC\".", ""]
    elif WITHOUT_STARTING in failures:
        lines += [f"**Without Starting**: the run failed: {failures[WITHOUT_STARTING]}", ""]
    return lines


def _baseline_rows(role: str, loaded: dict, failures: dict) -> list[tuple[list[str], dict | None, str]]:
    rows = []
    for controller in CONTROLLERS:
        run = PaperRun(role, controller)
        summary = loaded[run].summary if run in loaded else None
        rows.append(([controller, summary["solver"] if summary else ""], summary, failures.get(run, "")))
    return rows


def _write_baselines_csv(path: Path, loaded: dict, failures: dict) -> None:
    from .compare import CONTROLLER_TABLE, _cells, _header

    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["trajectory", *_header(CONTROLLER_TABLE)])
        for role in BASELINE_ROLES:
            for first, summary, failure in _baseline_rows(role, loaded, failures):
                writer.writerow([role, *_cells(CONTROLLER_TABLE, first, summary, failure, markdown=False)])


def _table2_markdown(loaded: dict, failures: dict, targets: tuple[str, ...]) -> list[str]:
    from .report.table2 import table2_markdown, table2_rows

    runs = table2_runs(targets)
    lines = [
        "## Table II: tracking error during Moving",
        "",
        "One row per target (`sim`: the ideal wheel-level simulator, whose pose is exact; `mujoco`: the physics "
        "simulator, the controller fed the pose from wheel odometry as on the paper's hardware), each with the "
        "errors of the true pose (`pose` true); the paper's row (in italics) is the MPO-700's, whose errors are those "
        "of its wheel odometry (the only pose it had), which cannot show the odometry's own drift.",
        "",
    ]
    missing = [target for target in TABLE2_TARGETS if target not in targets]
    if missing:
        lines += [", ".join(f"No `{target}` rows: the package `{TARGET_PACKAGES[target]}` is not installed "
                            f"(`{install_hint(TARGETS[target].extra)}`)." for target in missing), ""]
    lines += [table2_markdown(table2_rows([loaded[run] for run in runs if run in loaded])).rstrip("\n"), ""]
    failed = [f"`{run.name}` failed: {failures[run]}" for run in runs if run in failures]
    if failed:
        lines += ["; ".join(failed) + ".", ""]
    folders = " ".join(f"runs/{run.name}" for run in runs)
    lines += [f"The same rows: `swmrctl report {folders}`.", ""]
    return lines


def _index_markdown(scenarios: Scenarios, loaded: dict, failures: dict, targets: tuple[str, ...]) -> str:
    from .compare import CONTROLLER_TABLE, markdown_table

    others = [target for target in targets if target != "sim"]
    also = f" (Table II also on: {', '.join(others)})" if others else ""
    lines = [
        "# The paper, reproduced",
        "",
        f"Every run on the ideal simulator{also}, with robot `{scenarios.robot}` and backend "
        f"`{scenarios.solver}`; run folders under [runs/](runs/) (each readable by `swmrctl report`).",
        "",
        "## Figures",
        "",
    ]
    for figure in FIGURES:
        file = f"figures/{figure.stem}.{FIGURE_FORMAT}"
        missing = [r.name for r in figure.runs if r not in loaded]
        lines += [f"### {figure.paper}: {figure.stem}", "", figure.says, ""]
        lines += [f"![{figure.paper}]({file})" if len(missing) < len(figure.runs) else
                  f"(not drawn: run(s) {', '.join(missing)} failed)", ""]
    lines += _table2_markdown(loaded, failures, targets)
    lines += _ablation_markdown(loaded, failures)
    lines += ["## Baselines", "", CONTROLLER_TABLE.note, "",
              "`kinematic` is a ROS-style twist follower (reference twist plus K_P pose feedback, wheel angles and "
              "speeds from the twist, flip to the nearest angle, hold at low speed, common desaturation, angles as "
              "position targets); `dfl` is Algorithm 1's first input applied without the NMPC. All of them in "
              "[baselines.csv](baselines.csv).", ""]
    for role in BASELINE_ROLES:
        lines += [f"### {role} (`{scenarios.trajectory(role)}`)", "",
                  *markdown_table(CONTROLLER_TABLE, _baseline_rows(role, loaded, failures)), ""]
    return "\n".join(lines)

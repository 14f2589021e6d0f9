"""make_report: figures, Table II and report.md for one or more run folders."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

from matplotlib.figure import Figure
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

from .animation import write_animation
from .figures import inputs_errors_figure, path_figure, step_time_figure, wheel_velocities_figure
from .run import Run, load_run
from .table2 import table2_markdown, table2_rows, write_table2

FORMATS = ("png", "svg", "pdf")
PNG_DPI = 150
ANIMATION_FILE = "animation.gif"


@dataclasses.dataclass(frozen=True)
class PlannedFigure:
    stem: str  # path inside the report folder, without the format's suffix
    caption: str
    build: Callable[[], Figure]


def make_report(run_dirs: list[Path], out: Path | None = None, fmt: str = "png", animate: bool = False,
                overlay: bool = False, progress: bool = True) -> Path:
    """Writes the report and returns its folder (default: <first run>/report when one run, else
    ./report-<timestamp>). fmt in {png, svg, pdf} (ValueError otherwise). overlay=True (`swmrctl report` of
    several runs, `swmrctl compare`) overlays the runs in shared figures where that reads better (errors over time, path in the plane, step
    times), one colour per run; each run's wheel velocities stay a figure of their own. Raises RunFolderError for a bad run folder before
    writing anything."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown figure format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if not run_dirs:
        raise ValueError("no run folders given")
    runs = _distinct_names([load_run(Path(run_dir)) for run_dir in run_dirs])
    if out is None:
        out = runs[0].folder / "report" if len(runs) == 1 else Path(f"report-{datetime.now():%Y%m%d-%H%M%S}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)

    figures = _plan_figures(runs, overlay)
    animations = [_run_folder(runs, run) + ANIMATION_FILE for run in runs] if animate else []
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  console=Console(stderr=True), disable=not progress) as bar:
        task = bar.add_task("figures", total=len(figures))
        for planned in figures:
            path = folder / f"{planned.stem}.{fmt}"
            path.parent.mkdir(parents=True, exist_ok=True)
            planned.build().savefig(path, format=fmt, dpi=PNG_DPI)
            bar.advance(task)
        for run, name in zip(runs, animations):
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            write_animation(run, folder / name, bar)

    write_table2(runs, folder)
    (folder / "report.md").write_text(_report_markdown(runs, figures, animations, fmt), encoding="utf-8")
    return folder


def _distinct_names(runs: list[Run]) -> list[Run]:
    """Runs named by their folder; a repeated name gets -2, -3, … so rows and subfolders stay apart."""
    seen: dict[str, int] = {}
    named = []
    for run in runs:
        seen[run.name] = seen.get(run.name, 0) + 1
        named.append(run if seen[run.name] == 1 else dataclasses.replace(run, name=f"{run.name}-{seen[run.name]}"))
    return named


def _run_folder(runs: list[Run], run: Run) -> str:
    """Prefix of a run's own files: the report's top level for one run, a subfolder per run otherwise."""
    return "" if len(runs) == 1 else f"{run.name}/"


def _plan_figures(runs: list[Run], overlay: bool) -> list[PlannedFigure]:
    shared = overlay and len(runs) > 1
    planned = []
    if shared:
        planned += [
            PlannedFigure("inputs_errors", "NMPC inputs and tracking errors, runs overlaid",
                          lambda: inputs_errors_figure(runs)),
            PlannedFigure("path", "Path in the plane, runs overlaid", lambda: path_figure(runs)),
            PlannedFigure("step_time", "Control step time, runs overlaid", lambda: step_time_figure(runs)),
        ]
    for run in runs:
        prefix = _run_folder(runs, run)
        planned.append(PlannedFigure(f"{prefix}wheel_velocities", f"Wheel velocities ({run.name})",
                                     lambda run=run: wheel_velocities_figure(run)))
        if not shared:
            planned += [
                PlannedFigure(f"{prefix}inputs_errors", f"NMPC inputs and tracking errors ({run.name})",
                              lambda run=run: inputs_errors_figure([run])),
                PlannedFigure(f"{prefix}path", f"Path in the plane ({run.name})", lambda run=run: path_figure([run])),
                PlannedFigure(f"{prefix}step_time", f"Control step time ({run.name})",
                              lambda run=run: step_time_figure([run])),
            ]
    return planned


# --- report.md -------------------------------------------------------------------------------------------

# (row label, summary key path, format); the summary keys beyond Table II's are optional.
_FACTS = (
    ("control rate [Hz]", "rate_hz", "{:g}"),
    ("steps", "steps", "{}"),
    ("duration [s]", "duration_s", "{:.2f}"),
    ("FSM states", "fsm_states", "{}"),
    ("max \\|v_iW\\| [m/s]", "bounds.drive_velocity_max_abs", "{:.3f}"),
    ("max \\|ω_i\\| [rad/s]", "bounds.steer_velocity_max_abs", "{:.3f}"),
    ("max \\|a\\| [m/s²]", "bounds.drive_acceleration_max_abs", "{:.3f}"),
    ("bound violations [steps]", "bounds.violations", "{}"),
    ("min joint speed in Moving [m/s]", "singularity.min_joint_speed", "{:.4f}"),
    ("steering flips", "singularity.steering_flips", "{}"),
    ("final e_p [m] / e_θ [rad]", ("final.e_p", "final.e_theta"), "{:.4f} / {:.4f}"),
    ("true pose: e_p avg / max [m]", ("tracking_true.e_p_avg", "tracking_true.e_p_max"), "{:.4f} / {:.4f}"),
    ("true pose: final e_p [m] / e_θ [rad]", ("final_true.e_p", "final_true.e_theta"), "{:.4f} / {:.4f}"),
    ("step p50 / p99 / max [ms]", ("timing_ms.step_p50", "timing_ms.step_p99", "timing_ms.step_max"),
     "{:.2f} / {:.2f} / {:.2f}"),
    ("steps beyond the control period", "timing.deadline_misses", "{}"),
    ("solve p50 / p99 [ms]", ("timing_ms.solve_p50", "timing_ms.solve_p99"), "{:.2f} / {:.2f}"),
    ("solver failures", "solver_failures", "{}"),
    ("slack steps", "slack_steps", "{}"),
    ("fallback steps", "fallback_steps", "{}"),
    ("max slip", "slip_max", "{:.4f}"),
)


def _summary_value(summary: dict, dotted: str):
    from ..run.log_schema import dotted_value

    return dotted_value(summary, dotted)


def _fact(summary: dict, keys, pattern: str) -> str:
    values = [_summary_value(summary, key) for key in ((keys,) if isinstance(keys, str) else keys)]
    if any(value is None or (isinstance(value, float) and math.isnan(value)) for value in values):
        return "—"
    if isinstance(values[0], list):
        values = [" → ".join(map(str, values[0]))]
    try:
        return pattern.format(*values).replace("|", r"\|")
    except (ValueError, TypeError):  # a key of an unexpected type: show it as written
        return " / ".join(map(str, values))


def _facts_table(runs: list[Run]) -> str:
    lines = ["| | " + " | ".join(run.name for run in runs) + " |", "|---|" + "---|" * len(runs)]
    lines.append("| target | " + " | ".join(run.setting.replace("|", r"\|") for run in runs) + " |")
    lines.append("| robot / trajectory / solver | "
                 + " | ".join(f"{run.robot} / {run.trajectory} / {run.solver}" for run in runs) + " |")
    lines.append("| limits v / a / ω | " + " | ".join(
        " / ".join(f"[{low:g}, {high:g}]" for low, high in run.limits.values()) for run in runs) + " |")
    for label, keys, pattern in _FACTS:
        lines.append(f"| {label} | " + " | ".join(_fact(run.summary, keys, pattern) for run in runs) + " |")
    return "\n".join(lines) + "\n"


def _figure_markdown(caption: str, file: str) -> str:
    # Markdown viewers show png, svg and gif inline; a pdf can only be linked.
    return f"[{caption}]({file})" if file.endswith(".pdf") else f"![{caption}]({file})"


def _report_markdown(runs: list[Run], figures: list[PlannedFigure], animations: list[str], fmt: str) -> str:
    parts = [
        "# swmrctl report\n",
        "## Runs\n",
        _facts_table(runs),
        "## Table II: tracking error during Moving\n",
        "e_p is the position error norm, e_θ the wrapped heading error, against the reference at the same time "
        "(paper Table II), of the true pose where the run knows it (`pose` true: a simulator), else of the pose the "
        "controller was fed. Rows in italics are the paper's hardware results (pose from wheel odometry).\n",
        table2_markdown(table2_rows(runs)),
        "Also as [table2.csv](table2.csv) and [table2.tex](table2.tex).\n",
        "## Figures\n",
        "Above each time plot of one run, a strip shows the FSM state (Starting and Stopping green, as in the "
        "paper); blue marks the steps where the ICR is at infinity (|κ| < 0.02 1/m, as the paper's blue area). "
        "Bounds are dashed; the step-time figures draw the control period. Several runs are overlaid, one colour "
        "each.\n",
    ]
    for planned in figures:
        parts.append(f"### {planned.caption}\n\n{_figure_markdown(planned.caption, f'{planned.stem}.{fmt}')}\n")
    for run, name in zip(runs, animations):
        parts.append(f"### Animation ({run.name})\n\n![Animation ({run.name})]({name})\n")
    return "\n".join(parts)

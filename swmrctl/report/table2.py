"""Table II: tracking error during Moving, one row per run, the paper's row under the runs of a paper trajectory
(once after each group of consecutive runs of that trajectory, so that the same trajectory on several targets
shares one paper row). The column `target` says what each run drove; the paper's row says "hardware".

A run's errors are those of its true pose when the run folder has them (summary.json's tracking_true: a simulator
knows the truth), else those of the pose the controller was fed; the column `pose` says which."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

from ..run.log_schema import TRACKING_KEYS
from .run import Run

PAPER_LABEL = "paper (hardware, odometry)"
# Paper Table II: MPO-700 hardware, pose from wheel odometry only; (e_p avg, e_p max, e_θ avg, e_θ max).
PAPER_TABLE2 = {
    "circle-tangent": (0.021, 0.053, 0.001, 0.047),
    "circle-inward": (0.014, 0.048, 0.001, 0.031),
    "slalom": (0.004, 0.022, 0.001, 0.005),
}
PAPER_ROBOT = "MPO-700"
PAPER_SOLVER = "acados (RTI)"
PAPER_TARGET = "hardware"
# What each row's errors are measured on: the true pose, the pose fed back to the controller, the paper's odometry.
POSE_TRUE, POSE_FED_BACK, PAPER_POSE = "true", "fed back", "odometry"

CSV_COLUMNS = ("run", "target", "robot", "trajectory", "solver", "pose", "e_p_avg_m", "e_p_max_m", "e_theta_avg_rad", "e_theta_max_rad")
MARKDOWN_HEADER = ("run", "target", "robot", "trajectory", "solver", "pose", "e_p avg [m]", "e_p max [m]", "e_θ avg [rad]",
                   "e_θ max [rad]")


@dataclass(frozen=True)
class Table2Row:
    run: str
    target: str
    robot: str
    trajectory: str
    solver: str
    pose: str  # POSE_TRUE, POSE_FED_BACK or PAPER_POSE
    errors: tuple[float, float, float, float]  # e_p avg, e_p max [m], e_θ avg, e_θ max [rad]
    from_paper: bool = False

    def formatted_errors(self, missing: str) -> list[str]:
        # The paper prints three decimals; ours get four, since simulated errors are often below 1 mm.
        digits = 3 if self.from_paper else 4
        return [missing if math.isnan(value) else f"{value:.{digits}f}" for value in self.errors]


def table2_rows(runs: list[Run]) -> list[Table2Row]:
    rows = []
    for at, run in enumerate(runs):
        truth = run.tracking_true
        pose, errors = (POSE_FED_BACK, run.tracking) if truth is None else (POSE_TRUE, truth)
        rows.append(Table2Row(run.name, run.setting, run.robot, run.trajectory, run.solver, pose,
                              tuple(errors[key] for key in TRACKING_KEYS)))
        last_of_group = at + 1 == len(runs) or runs[at + 1].trajectory != run.trajectory
        if run.trajectory in PAPER_TABLE2 and last_of_group:
            rows.append(Table2Row(PAPER_LABEL, PAPER_TARGET, PAPER_ROBOT, run.trajectory, PAPER_SOLVER, PAPER_POSE,
                                  PAPER_TABLE2[run.trajectory], from_paper=True))
    return rows


def table2_csv(rows: list[Table2Row]) -> str:
    """Full precision; an undefined error (the run never reached Moving) is an empty cell, as in log.csv."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in rows:
        errors = ["" if math.isnan(value) else repr(value) for value in row.errors]
        writer.writerow([row.run, row.target, row.robot, row.trajectory, row.solver, row.pose, *errors])
    return buffer.getvalue()


def table2_markdown(rows: list[Table2Row]) -> str:
    def cell(text: str) -> str:
        return text.replace("|", r"\|")

    lines = ["| " + " | ".join(MARKDOWN_HEADER) + " |", "|---|---|---|---|---|---|---:|---:|---:|---:|"]
    for row in rows:
        name = f"*{row.run}*" if row.from_paper else cell(row.run)
        cells = [name, cell(row.target), cell(row.robot), cell(row.trajectory), cell(row.solver), cell(row.pose),
                 *row.formatted_errors("—")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(char, char) for char in text)


def table2_latex(rows: list[Table2Row]) -> str:
    """A booktabs tabular laid out like the paper's Table II, ready for \\input."""
    lines = [
        "% Table II (swmrctl report): tracking error during Moving. Needs \\usepackage{booktabs}.",
        r"\begin{tabular}{llllllrrrr}",
        r"\toprule",
        r" & & & & & & \multicolumn{2}{c}{$e_p$ [m]} & \multicolumn{2}{c}{$e_\theta$ [rad]} \\",
        r"\cmidrule(lr){7-8} \cmidrule(lr){9-10}",
        r"Run & Target & Robot & Trajectory & Solver & Pose & Avg & Max & Avg & Max \\",
        r"\midrule",
    ]
    for row in rows:
        name = rf"\textit{{{latex_escape(row.run)}}}" if row.from_paper else latex_escape(row.run)
        cells = [name, latex_escape(row.target), latex_escape(row.robot), latex_escape(row.trajectory), latex_escape(row.solver),
                 latex_escape(row.pose), *row.formatted_errors("--")]
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def write_table2(runs: list[Run], folder: Path) -> dict[str, Path]:
    """table2.md, table2.csv and table2.tex in folder, by format name."""
    rows = table2_rows(runs)
    paths = {}
    for fmt, render in (("md", table2_markdown), ("csv", table2_csv), ("tex", table2_latex)):
        paths[fmt] = folder / f"table2.{fmt}"
        paths[fmt].write_text(render(rows), encoding="utf-8")
    return paths

"""`swmrctl compare`: one scenario, every chosen backend (`--solvers`) or controller (`--controllers`), side by side.

Each runs the same robot and trajectory on the simulator, into its own run folder DIR/<solver>/ or
DIR/<controller>/ (the same folder `swmrctl track` writes, so `swmrctl report` reads it); then
DIR/comparison.md and DIR/comparison.csv put their summaries in one table.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import solvers as registry

from .errors import BadInput, Interrupted, RunFailed

# (column, unit, how to read it from a summary, Markdown format)
COLUMNS = [
    ("e_p avg", "m", lambda s: s["tracking"]["e_p_avg"], "{:.4f}"),
    ("e_p max", "m", lambda s: s["tracking"]["e_p_max"], "{:.4f}"),
    ("e_theta avg", "rad", lambda s: s["tracking"]["e_theta_avg"], "{:.4f}"),
    ("e_theta max", "rad", lambda s: s["tracking"]["e_theta_max"], "{:.4f}"),
    ("final e_p", "m", lambda s: s["final"]["e_p"], "{:.4f}"),
    ("max |v_iW|", "m/s", lambda s: s["bounds"]["drive_velocity_max_abs"], "{:.3f}"),
    ("max |omega_i|", "rad/s", lambda s: s["bounds"]["steer_velocity_max_abs"], "{:.3f}"),
    ("max |a|", "m/s^2", lambda s: s["bounds"]["drive_acceleration_max_abs"], "{:.3f}"),
    ("violations", "", lambda s: s["bounds"]["violations"], "{}"),
    ("steering flips", "", lambda s: s["singularity"]["steering_flips"], "{}"),
    ("slack steps", "", lambda s: s["slack_steps"], "{}"),
    ("step p50", "ms", lambda s: s["timing_ms"]["step_p50"], "{:.2f}"),
    ("step p99", "ms", lambda s: s["timing_ms"]["step_p99"], "{:.2f}"),
    ("solve p50", "ms", lambda s: s["timing_ms"]["solve_p50"], "{:.2f}"),
    ("solve p99", "ms", lambda s: s["timing_ms"]["solve_p99"], "{:.2f}"),
    ("solver failures", "", lambda s: s["solver_failures"], "{}"),
]
_BY_NAME = {column[0]: column for column in COLUMNS}
# What sets the controllers apart: how well each tracks, and what it asks of the wheels that they cannot do.
CONTROLLER_COLUMNS = [
    *(_BY_NAME[name] for name in ("e_p avg", "e_p max", "e_theta avg", "e_theta max", "final e_p", "violations",
                                  "steering flips")),
    ("max slip", "m/s", lambda s: s["slip_max"], "{:.4f}"),
    ("min joint speed", "m/s", lambda s: s["singularity"]["min_joint_speed"], "{:.4f}"),
    *(_BY_NAME[name] for name in ("max |v_iW|", "max |omega_i|")),
    ("end max |omega_i|", "rad/s", lambda s: s["end_of_run"]["steer_velocity_max_abs"], "{:.3f}"),
    _BY_NAME["solver failures"],
]


def resolve_solvers(spec: str) -> list[str]:
    """'all' (every installed backend) or 'a,b,...'; raises BadInput naming the extra of one not installed."""
    if spec.strip() == "all":
        return [name for name, info in registry.BACKENDS.items() if info.installed()]
    names = [name.strip() for name in spec.split(",") if name.strip()]
    if not names:
        raise BadInput(f"no solver given; available: {', '.join(registry.BACKENDS)}")
    _check_installed(names)
    return names


def _check_installed(names: list[str]) -> None:
    for name in names:
        try:
            registry.get(name)
        except registry.BackendUnavailable as exc:
            raise BadInput(str(exc)) from exc


def resolve_controllers(spec: str) -> list[str]:
    """'a,b,...' of baselines.CONTROLLERS (or 'all'); raises BadInput for an unknown one."""
    from .scenario import check_controller
    from .baselines import CONTROLLERS

    names = list(CONTROLLERS) if spec.strip() == "all" else [name.strip() for name in spec.split(",") if name.strip()]
    if not names:
        raise BadInput(f"no controller given; choose from: {', '.join(CONTROLLERS)}")
    for name in names:
        check_controller(name)
    return names


def _run_one(robot: str, trajectory: str, solver: str, folder: Path, controller: str = "nmpc") -> tuple[dict | None, str]:
    """Track once with `solver` and `controller` into `folder` (an earlier run folder there replaced whole);
    (summary, '') or (None, why the run failed)."""
    from .scenario import build_scenario, make_target, run_into
    from .run.folder import RunFolder

    try:
        scenario = build_scenario(robot, trajectory, solver, controller=controller)
    except registry.BackendUnavailable as exc:  # installed (checked before) but it could not be built here
        return None, str(exc)
    run_folder = RunFolder(folder, replace=True)
    run_folder.check()
    target = make_target("sim", scenario)
    try:
        _, summary = run_into(run_folder, scenario, target, solver, "sim")
    except Interrupted:
        raise  # the whole command stops
    except RunFailed as exc:
        return None, str(exc)
    finally:
        target.close()
    return summary, ""


@dataclass(frozen=True)
class Table:
    """What one comparison table shows: its first columns (what each row is), the columns read from summaries."""

    kind: str  # what is compared, in the title: "Backend" or "Controller"
    first: tuple[str, ...]  # the header of the columns before "run"
    columns: list  # (column, unit, how to read it from a summary, Markdown format)
    note: str  # the paragraph under the title


BACKEND_TABLE = Table("Backend", ("solver", "kind"), COLUMNS,
                      "Tracking errors over Moving; bound maxima over the whole run (what was commanded to the wheels); "
                      "violations: steps with a command outside its limit; slack steps: Moving steps with a softened "
                      "constraint active; timing: wall time of the control step and of its solve phase (the backend's "
                      "solve).")
CONTROLLER_TABLE = Table(
    "Controller", ("controller", "solver"), CONTROLLER_COLUMNS,
    "Tracking errors over Moving; violations: steps whose command the safety clamp had to change (a steering rate "
    "or drive velocity beyond its bound, or an acceleration beyond its bound); steering flips: wheel commands that "
    "jump by more than 0.5 rad in one period; max slip: the largest wheel velocity no rigid motion explains; min "
    "joint speed: the slowest steering joint in Moving (0: a wheel whose angle the twist does not define); max "
    "\\|v_iW\\|, \\|omega_i\\|: what was asked of the wheels, before the clamp; end max \\|omega_i\\|: the same over "
    "the reference's last 2 s and after (paper Fig. 7).")


def _header(table: Table) -> list[str]:
    return [*table.first, "run"] + [f"{name} [{unit}]" if unit else name for name, unit, _, _ in table.columns]


def _cells(table: Table, first: list[str], summary: dict | None, failure: str, markdown: bool) -> list[str]:
    if markdown:
        failure = failure.splitlines()[0] if failure else failure
    first = [*first, "failed: " + failure if summary is None else _outcome(summary, markdown)]
    if summary is None:
        return first + [""] * len(table.columns)
    values = [read(summary) for _, _, read, _ in table.columns]
    if markdown:
        return first + ["-" if v is None else fmt.format(v) for v, (_, _, _, fmt) in zip(values, table.columns)]
    return first + ["" if v is None else repr(v) for v in values]


def _outcome(summary: dict, markdown: bool) -> str:
    """`ok`, or `not tracked: ` and why (the first reason in Markdown)."""
    reasons = summary.get("result", {}).get("reasons", [])
    if not reasons:
        return "ok"
    return "not tracked: " + (reasons[0] + (f" (and {len(reasons) - 1} more)" if len(reasons) > 1 else "")
                              if markdown else "; ".join(reasons))


def _markdown_row(cells: list[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"  # |v_iW| must not split a cell


def markdown_table(table: Table, rows: list[tuple[list[str], dict | None, str]]) -> list[str]:
    """The table's Markdown lines; rows: (first cells, summary or None, why the run failed)."""
    header = _header(table)
    lines = [_markdown_row(header), "|" + "|".join("---" if i <= len(table.first) else "---:" for i in range(len(header))) + "|"]
    return lines + [_markdown_row(_cells(table, first, summary, failure, markdown=True)) for first, summary, failure in rows]


def write_tables(out: Path, robot: str, trajectory: str, rows: list[tuple[list[str], dict | None, str]],
                 table: Table = BACKEND_TABLE) -> Path:
    """comparison.csv and comparison.md in `out`; returns comparison.md."""
    with open(out / "comparison.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(_header(table))
        for first, summary, failure in rows:
            writer.writerow(_cells(table, first, summary, failure, markdown=False))
    lines = [f"# {table.kind} comparison: {robot} / {trajectory} on the simulator", "", table.note, "",
             *markdown_table(table, rows)]
    path = out / "comparison.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def compare(solvers: list[str], robot: str, trajectory: str, out: Path) -> Path:
    """Run the scenario with each backend (one run folder each under `out`); returns comparison.md.

    Raises BadInput before anything runs (a backend not installed) or before anything is written (a bad
    robot or trajectory file); a run that fails is a row of the table, not an error.
    """
    from .config import ConfigError

    _check_installed(solvers)
    try:
        rows = [([name, registry.BACKENDS[name].kind], *_run_one(robot, trajectory, name, out / name)) for name in solvers]
    except ConfigError as exc:
        raise BadInput(str(exc)) from exc
    out.mkdir(parents=True, exist_ok=True)
    return write_tables(out, robot, trajectory, rows)


def compare_controllers(controllers: list[str], solver: str, robot: str, trajectory: str, out: Path) -> Path:
    """Run the scenario with each controller (one run folder each under `out`, the NMPC's backend `solver`);
    returns comparison.md. Raises BadInput as `compare` does."""
    from .config import ConfigError

    _check_installed([solver])
    try:
        rows = [([name, solver if name == "nmpc" else "none"], *_run_one(robot, trajectory, solver, out / name,
                                                                          controller=name))
                for name in controllers]
    except ConfigError as exc:
        raise BadInput(str(exc)) from exc
    out.mkdir(parents=True, exist_ok=True)
    return write_tables(out, robot, trajectory, rows, CONTROLLER_TABLE)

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

from .errors import BadInput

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


def run_all(runs: dict[str, object], folders: dict[str, Path], engine=None) -> dict[str, tuple[dict | None, str]]:
    """Make every run (name -> sweep.plan.RunSpec) on the sweep's engine (engine None: in this process, one after
    another), each into its run folder folders[name] (an earlier run folder there replaced whole); name ->
    (summary, '') or (None, why the run failed). Raises Interrupted (Ctrl-C in this process: the command stops)."""
    import json

    from .sweep.command import keep_files
    from .sweep.engine import EngineOptions, run_specs

    engine = engine or EngineOptions(workers=0, progress=False)
    by_id = {id(spec): name for name, spec in runs.items()}  # two runs may be the same run in other folders
    outcome: dict[str, tuple[dict | None, str]] = {}

    def on_result(spec, result) -> None:
        name = by_id[id(spec)]
        folder = folders[name]
        if result["files"]:
            keep_files(folder, result["files"])
        failure = result["failure"] or result["row"].get("error") or ""
        summary = folder / "summary.json"
        outcome[name] = (None, failure) if failure or not summary.is_file() else (json.loads(summary.read_text()), "")

    run_specs(list(runs.values()), engine, on_result, folder_of=lambda spec: folders[by_id[id(spec)]])
    return outcome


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


def _specs(robot: str, trajectory: str, pairs: list[tuple[str, str, str]]) -> dict:
    """name -> RunSpec of (name, solver, controller) on the simulator; BadInput for a bad robot or trajectory."""
    from .config import ConfigError
    from .sweep.plan import single_run

    try:
        return {name: single_run(robot, trajectory, solver, controller=controller) for name, solver, controller in pairs}
    except ConfigError as exc:
        raise BadInput(str(exc)) from exc


def compare(solvers: list[str], robot: str, trajectory: str, out: Path, engine=None) -> Path:
    """Run the scenario with each backend (one run folder each under `out`) on the sweep's engine (`engine`
    None: here, one after another); returns comparison.md.

    Raises BadInput before anything runs (a backend not installed) or before anything is written (a bad
    robot or trajectory file); a run that fails is a row of the table, not an error.
    """
    _check_installed(solvers)
    specs = _specs(robot, trajectory, [(name, name, "nmpc") for name in solvers])
    outcome = run_all(specs, {name: out / name for name in solvers}, engine)
    rows = [([name, registry.BACKENDS[name].kind], *outcome[name]) for name in solvers]
    out.mkdir(parents=True, exist_ok=True)
    return write_tables(out, robot, trajectory, rows)


def compare_controllers(controllers: list[str], solver: str, robot: str, trajectory: str, out: Path,
                        engine=None) -> Path:
    """Run the scenario with each controller (one run folder each under `out`, the NMPC's backend `solver`) on the
    sweep's engine; returns comparison.md. Raises BadInput as `compare` does."""
    _check_installed([solver])
    specs = _specs(robot, trajectory, [(name, solver, name) for name in controllers])
    outcome = run_all(specs, {name: out / name for name in controllers}, engine)
    rows = [([name, solver if name == "nmpc" else "none"], *outcome[name]) for name in controllers]
    out.mkdir(parents=True, exist_ok=True)
    return write_tables(out, robot, trajectory, rows, CONTROLLER_TABLE)


# What the terminal table shows (the Markdown file has every column): it fits 100 columns.
TERMINAL_COLUMNS = ("e_p avg", "e_p max", "final e_p", "violations", "steering flips", "step p50", "step p99")


def print_table(table_file: Path, width: int = 100) -> None:
    """The comparison's main columns from its CSV beside `table_file`, as a terminal table of at most `width`."""
    from rich.console import Console
    from rich.table import Table as RichTable

    with open(table_file.with_suffix(".csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    first = [c for c in rows[0] if c not in ("run",) and not any(c.startswith(n) for n in (
        *(column[0] for column in COLUMNS), *(column[0] for column in CONTROLLER_COLUMNS)))]
    shown = [c for c in rows[0] if any(c == n or c.startswith(n + " [") for n in TERMINAL_COLUMNS)]
    table = RichTable(title=table_file.read_text().splitlines()[0].lstrip("# "), title_justify="left")
    for c in [*first[:1], "run", *shown]:
        table.add_column(c.replace("steering flips", "flips").replace(" [", "\n["), overflow="fold",
                         justify="left" if c in (first[:1] + ["run"]) else "right")
    for row in rows:
        cells = [row[first[0]], row["run"][:24]]
        for c in shown:
            try:
                value = float(row[c])
                cells.append(f"{value:.0f}" if value.is_integer() and "[" not in c else f"{value:.4g}")
            except ValueError:
                cells.append(row[c])
        table.add_row(*cells)
    Console(width=width).print(table)

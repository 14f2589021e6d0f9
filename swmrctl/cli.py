"""Command line: `swmrctl track | solvers | report | bench`.

Heavy packages (CasADi, Clarabel, matplotlib) are imported inside the commands so that
`swmrctl --help` stays fast. Exit status: 0 success, 2 bad input (one paragraph, no traceback),
1 failure during a run (the robot is brought to rest first).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Singularity-free trajectory tracking for steerable-wheeled mobile robots (FSM + NMPC).",
)


def _fail(message: str, code: int) -> None:
    from rich.console import Console

    Console(stderr=True).print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


@app.command()
def track(
    robot: str = typer.Option("mpo700", help="Robot file (YAML path) or the name of a shipped robot: mpo700, tri3, duo2."),
    trajectory: str = typer.Option(
        "quick-slalom", help="Trajectory file (YAML path) or a shipped name: quick-slalom, slalom, circle-tangent, "
        "circle-inward, lemniscate, line."
    ),
    solver: str = typer.Option("clarabel-rti", help="NMPC backend (see `swmrctl solvers`)."),
    target: str = typer.Option("sim", help="What to drive: `sim` (wheel-level kinematic simulator) or `mpo700`."),
    out: Optional[Path] = typer.Option(None, help="Run folder to write (default: a new folder under runs/)."),
    report: bool = typer.Option(False, "--report", help="Write the figures and error table into OUT/report afterwards."),
    steer_lag: float = typer.Option(0.0, help="sim: time constant of the steering drives [s] (0: ideal)."),
    drive_lag: float = typer.Option(0.0, help="sim: time constant of the driving motors [s] (0: ideal)."),
    latency: int = typer.Option(0, help="sim: command latency in control periods."),
    noise_position: float = typer.Option(0.0, help="sim: std. dev. of measured x, y [m]."),
    noise_heading: float = typer.Option(0.0, help="sim: std. dev. of measured heading [rad]."),
    noise_steering: float = typer.Option(0.0, help="sim: std. dev. of measured steering angles [rad]."),
    seed: int = typer.Option(0, help="sim: seed of the measurement noise."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no table; the run folder is still written."),
) -> None:
    """Track a trajectory with FSM + NMPC and write the run folder (summary.json, log.csv)."""
    from .app import TrackOptions, track_command

    track_command(
        TrackOptions(robot, trajectory, solver, target, out, report, steer_lag, drive_lag, latency,
                     noise_position, noise_heading, noise_steering, seed, quiet),
        fail=_fail,
    )


@app.command("solvers")
def solvers_command() -> None:
    """List the NMPC backends, their kind, whether each is installed, and the extra that installs it."""
    from rich.console import Console
    from rich.table import Table

    import solvers as registry

    table = Table(title="NMPC backends")
    for col in ("name", "kind", "installed", "version", "install with", "description"):
        table.add_column(col)
    for info in registry.BACKENDS.values():
        ok = info.installed()
        table.add_row(
            info.name, info.kind, "yes" if ok else "no", (info.version() or "-") if ok else "-",
            f"pip install 'swmrctl[{info.extra}]'" if info.extra else "(always)", info.description,
        )
    Console().print(table)


@app.command("report")
def report_command(
    runs: list[Path] = typer.Argument(..., help="One or more run folders written by `swmrctl track`."),
    out: Optional[Path] = typer.Option(None, help="Report folder (default: RUN/report for one run, else ./report-<time>)."),
    fmt: str = typer.Option("png", "--format", help="Figure format: png, svg or pdf."),
    animate: bool = typer.Option(False, "--animate", help="Also write animation.gif of the robot following the reference."),
) -> None:
    """Write the paper's kind of figures and Table II from run folders."""
    from .report import RunFolderError, make_report

    if fmt not in ("png", "svg", "pdf"):
        _fail(f"--format must be png, svg or pdf, got '{fmt}'", 2)
    try:
        folder = make_report(list(runs), out=out, fmt=fmt, animate=animate)
    except RunFolderError as exc:
        _fail(str(exc), 2)
    typer.echo(f"report written to {folder}")


@app.command("bench")
def bench_command(
    robot: str = typer.Option("mpo700", help="Robot file or shipped name."),
    trajectory: str = typer.Option("quick-slalom", help="Trajectory file or shipped name."),
    solver: list[str] = typer.Option(["clarabel-rti"], help="Backends to time (repeat the option for several)."),
) -> None:
    """Time the control step (p50/p99) split into state trajectory generation, linearisation, QP and the rest."""
    from .bench import bench

    bench(robot, trajectory, solver, fail=_fail)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:  # outside a run (inside one, the run loop stops the robot first)
        sys.exit(1)


if __name__ == "__main__":
    main()

"""Command line: `swmrctl track | check | serve | solvers | compare | paper | report | bench | sweep | tune`.

Heavy packages (CasADi, Clarabel, matplotlib) are imported inside the commands so that
`swmrctl --help` stays fast. Exit status (README, "Exit status"): 0 success (for `track`: the trajectory was
tracked), 2 bad input (one paragraph, no traceback; nothing moved), 1 a run that failed or did not track the
trajectory (the robot is brought to rest first; the run folder is written, marked failed), 130 Ctrl-C while no run
was under way.
"""

from __future__ import annotations

import functools
import inspect
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Optional

import typer

from hw.targets import DEFAULT as DEFAULT_TARGET, TARGET_OPTIONS, TARGETS

from . import __version__
from .defaults import ROBOT, SOLVER, TRAJECTORY
from .errors import BadInput, RunFailed

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="Singularity-free trajectory tracking for steerable-wheeled mobile robots (FSM + NMPC).",
)


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"swmrctl {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_show_version, is_eager=True,
                                       help="Print swmrctl's version and exit.")) -> None:
    """Singularity-free trajectory tracking for steerable-wheeled mobile robots (FSM + NMPC)."""


def with_target_options(command):
    """`command` with the targets' options (hw.targets.TARGET_OPTIONS) added to its own; it receives their values
    as one dict, `target_values` (option name -> value)."""
    own = inspect.signature(command)
    params = [p for p in own.parameters.values() if p.name != "target_values"]
    for option in TARGET_OPTIONS:
        decls = (option.flag,) if option.type is bool else ()
        params.append(inspect.Parameter(option.name, inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                        default=typer.Option(option.default, *decls, help=option.help),
                                        annotation=option.type))

    @functools.wraps(command)
    def wrapper(**kwargs):
        values = {option.name: kwargs.pop(option.name) for option in TARGET_OPTIONS}
        return command(**kwargs, target_values=values)

    del wrapper.__wrapped__  # Typer reads the signature below, not the command's own
    wrapper.__signature__ = own.replace(parameters=params)
    wrapper.__annotations__ = {**{k: v for k, v in command.__annotations__.items() if k != "target_values"},
                               **{option.name: option.type for option in TARGET_OPTIONS}}
    return wrapper


_TARGET_HELP = "What to drive: " + ", ".join(f"`{info.name}` ({info.description})" for info in TARGETS.values()) + "."


def _exit(message: str, code: int) -> None:
    from rich.console import Console
    from rich.markup import escape

    # Escaped: a message's own brackets (pip install 'swmrctl[mpo700]') are text, not markup.
    Console(stderr=True).print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


@contextmanager
def _exit_status() -> Iterator[None]:
    """The one place where a failure becomes an exit status: BadInput 2, RunFailed 1, with its message; Ctrl-C
    outside a run 130 (inside one, the run loop brings the robot to rest and fails the run: RunFailed)."""
    try:
        yield
    except BadInput as exc:
        _exit(str(exc), 2)
    except RunFailed as exc:
        _exit(str(exc), 1)
    except KeyboardInterrupt:
        _exit("interrupted while no run was under way (nothing was moving)", 130)


@app.command()
@with_target_options
def track(
    robot: str = typer.Option(ROBOT, help="Robot file (YAML path) or the name of a shipped robot: mpo700, tri3, duo2, swerve3."),
    trajectory: str = typer.Option(
        TRAJECTORY, help="Trajectory file (YAML path) or a shipped name: quick-slalom, slalom, circle-tangent, "
        "circle-inward, lemniscate, line, circle-fast."
    ),
    solver: str = typer.Option(SOLVER, help="NMPC backend (see `swmrctl solvers`; `auto` picks the fastest for the horizon)."),
    target: str = typer.Option(DEFAULT_TARGET, help=_TARGET_HELP),
    out: Optional[Path] = typer.Option(None, help="Run folder to write (default: a new folder under runs/); it must "
                                       "not exist, or be empty (see --force)."),
    force: bool = typer.Option(False, "--force", help="With --out: replace an existing run folder whole."),
    report: bool = typer.Option(False, "--report", help="Write the figures and error table into OUT/report afterwards."),
    record: bool = typer.Option(False, "--record", help="Also write OUT/run.mcap: the run as a rosbag2 MCAP file (pip install -e '.[record]')."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no table; the run folder is still written."),
    controller: str = typer.Option("nmpc", help="Who is in charge in Moving: nmpc (the paper's method), kinematic "
                                   "(a ROS-style twist follower) or dfl (Algorithm 1 without the NMPC)."),
    without: Optional[list[str]] = typer.Option(None, help="Ablation: remove an FSM state, starting or stopping "
                                                "(repeat the option for both); nmpc and dfl only."),
    strict: bool = typer.Option(False, "--strict", help="Refuse (exit 2) a reference that `swmrctl check` finds "
                                "beyond the wheel limits, instead of warning."),
    target_values: dict = None,
) -> None:
    """Track a trajectory with FSM + NMPC and write the run folder (summary.json, log.csv). Exit status 0: the
    trajectory was tracked; 1: the run failed or did not track it (the summary's result says why); 2: bad input."""
    from .track import TrackOptions, track_command

    with _exit_status():
        track_command(
            TrackOptions(robot=robot, trajectory=trajectory, solver=solver, target=target, out=out, force=force,
                         report=report, quiet=quiet, controller=controller, without=tuple(without or ()),
                         strict=strict, record=record),
            target_values,
        )


@app.command("check")
def check_command(
    robot: str = typer.Option("mpo700", help="Robot file or shipped name."),
    trajectory: str = typer.Option("quick-slalom", help="Trajectory file or shipped name."),
    json_file: Optional[Path] = typer.Option(None, "--json", help="Also write the result to this JSON file."),
    margin: Optional[float] = typer.Option(None, help="Fraction of each limit kept free (default: the robot's "
                                           "nmpc.bound_margin)."),
) -> None:
    """Whether the reference asks any wheel for more than its limits (driving velocity, drive acceleration, steering
    rate), where it passes near a singularity, and the shortest feasible duration of its path and profile. Nothing
    moves. Exit status 0: feasible; 1: infeasible; 2: bad input."""
    from .reference_check import run_check

    with _exit_status():
        text, feasible = run_check(robot, trajectory, json_file, margin)
        typer.echo(text)
    if not feasible:
        raise typer.Exit(1)


@app.command("serve")
def serve(
    robot: str = typer.Option("mpo700", help="Robot file (YAML path) or the name of a shipped robot."),
    target: str = typer.Option("sim", help="What to drive: sim, mujoco, mpo700 or ros2-control (as `track`)."),
    out: Path = typer.Option(Path("runs"), help="Folder under which every followed path gets its run folder."),
    solver: str = typer.Option("clarabel-rti", help="NMPC backend (see `swmrctl solvers`)."),
    controller: str = typer.Option("nmpc", help="Who is in charge in Moving: nmpc, kinematic or dfl."),
    strict: bool = typer.Option(False, "--strict", help="Reject a path that asks a wheel for more than its limits."),
    record: bool = typer.Option(False, "--record", help="Write every run's run.mcap (a rosbag2 MCAP) into its run folder."),
    start_pose: tuple[float, float, float] = typer.Option((0.0, 0.0, 0.0), help="sim, mujoco: where the robot stands "
                                                          "(X Y THETA); a real robot: where its odometry starts."),
    namespace: Optional[str] = typer.Option(None, help="ROS namespace of the robot and of serve's topics (default: the robot file's)."),
    domain_id: Optional[int] = typer.Option(None, help="ROS 2 / DDS domain id (default: $ROS_DOMAIN_ID, else 0)."),
    latency: int = typer.Option(0, help="sim, mujoco: command latency in control periods."),
    steer_lag: float = typer.Option(0.0, help="sim: time constant of the steering drives in s."),
    drive_lag: float = typer.Option(0.0, help="sim: time constant of the driving motors in s."),
    noise_position: float = typer.Option(0.0, help="sim, mujoco: std. dev. of measured x, y (m)."),
    noise_heading: float = typer.Option(0.0, help="sim, mujoco: std. dev. of measured heading (rad)."),
    seed: int = typer.Option(0, help="sim, mujoco: seed of the measurement noise."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No line on stderr for every change of the status."),
) -> None:
    """Hold the robot at rest and follow every nav_msgs/Path sent on swmrctl/path (docs/serve.md), one run folder
    each under --out, until Ctrl-C or SIGTERM. Exit status 0: nothing failed; 1: a path or the robot failed;
    2: bad input."""
    from hw.ros_options import RosOptions
    from hw.sim import SimOptions

    from .serve.command import ServeOptions, serve_command

    with _exit_status():
        serve_command(
            ServeOptions(robot=robot, solver=solver, target=target, out=out, strict=strict, record=record,
                         quiet=quiet, start_pose=tuple(start_pose), controller=controller),
            sim=SimOptions(steer_lag=steer_lag, drive_lag=drive_lag, latency_steps=latency,
                           noise_position=noise_position, noise_heading=noise_heading, seed=seed),
            ros=RosOptions(namespace=namespace, domain_id=domain_id),
        )


@app.command("solvers")
def solvers_command() -> None:
    """List the NMPC backends, their kind, whether each is installed, and the extra that installs it."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    import solvers as registry

    from .interfaces import install_hint

    table = Table(title="NMPC backends")
    for col in ("name", "kind", "installed", "version", "install with", "description"):
        table.add_column(col)
    for info in registry.BACKENDS.values():
        ok = info.installed()
        table.add_row(
            info.name, info.kind, "yes" if ok else "no", (info.version() or "-") if ok else "-",
            escape(install_hint(info.extra, info.setup)) if info.extra else "(always)", info.description,
        )
    table.add_row(registry.AUTO, "RTI", "yes", "-", "(always)",
                  f"daqp-rti up to horizon N = {registry.AUTO_CONDENSED_MAX_HORIZON}, clarabel-rti beyond")
    Console(width=max(120, Console().width)).print(table)


_WORKERS_HELP = "Worker processes of the local Dask cluster (default: one per core)."
_SCHEDULER_HELP = "Run on an existing Dask cluster: its scheduler's address (tcp://HOST:PORT) instead of a local one."


def _engine(workers: Optional[int], scheduler: Optional[str], run_timeout: Optional[float] = None,
            quiet: bool = False, label: str = "sweep"):
    from .sweep.engine import EngineOptions, check_options

    opts = EngineOptions(workers=workers, scheduler=scheduler, run_timeout=run_timeout, progress=not quiet, label=label)
    check_options(opts)
    return opts


@app.command("compare")
def compare_command(
    solvers: Optional[str] = typer.Option(None, help="Backends, comma-separated, or `all` (every installed one; the "
                                          "default). With --controllers: the one backend of the NMPC."),
    controllers: Optional[str] = typer.Option(None, help="Instead of backends: controllers, comma-separated, of nmpc, "
                                              "kinematic, dfl (or `all`), each in charge of Moving in one run."),
    trajectory: str = typer.Option(TRAJECTORY, help="Trajectory file or shipped name."),
    robot: str = typer.Option(ROBOT, help="Robot file or shipped name."),
    out: Path = typer.Option(..., help="Folder for one run folder per backend (or controller), comparison.md / .csv "
                             "and the report."),
    report: bool = typer.Option(True, "--report/--no-report", help="Also write the figures of all runs, overlaid."),
    workers: int = typer.Option(0, help="Worker processes of a local Dask cluster that makes the runs side by side "
                                "(0, the default: one after another in this process)."),
    scheduler: Optional[str] = typer.Option(None, help=_SCHEDULER_HELP),
) -> None:
    """Run one scenario with each backend (or controller) on the simulator; write comparison.md and comparison.csv."""
    import solvers as registry

    from .compare import compare, compare_controllers, print_table, resolve_controllers, resolve_solvers

    with _exit_status():
        engine = _engine(None if scheduler else workers, scheduler, label="compare")
        if controllers is None:
            table = compare(resolve_solvers(solvers or "all"), robot, trajectory, out, engine)
        else:
            backend = solvers or registry.DEFAULT
            if "," in backend or backend == "all":
                raise BadInput(f"with --controllers, --solvers names the one backend of the NMPC, got '{backend}'")
            table = compare_controllers(resolve_controllers(controllers), backend, robot, trajectory, out, engine)
    print_table(table)
    typer.echo(f"written: {table} and {table.with_suffix('.csv')}")
    if report:
        from .report import make_report

        runs = sorted(p.parent for p in out.glob("*/summary.json"))
        typer.echo(f"report written to {make_report(runs, out=out / 'report', overlay=True)}")


@app.command("paper")
def paper_command(
    out: Path = typer.Option(..., help="Folder for the runs, the figures and index.md."),
    force: bool = typer.Option(False, "--force", help="Make every run again, even those whose folder is finished."),
    robot: str = typer.Option(ROBOT, help="Robot file or shipped name."),
    solver: str = typer.Option(SOLVER, help="NMPC backend of every run."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    workers: Optional[int] = typer.Option(None, help=_WORKERS_HELP + " 0: one after another in this process."),
    scheduler: Optional[str] = typer.Option(None, help=_SCHEDULER_HELP),
) -> None:
    """Reproduce the paper's Figs. 5-9, Table II, its ablations and the baselines on the simulator: OUT/index.md."""
    from .paper import Scenarios, paper

    with _exit_status():
        engine = _engine(workers, scheduler, quiet=quiet, label="paper: runs")
        index = paper(out, scenarios=Scenarios(robot=robot, solver=solver), force=force, progress=not quiet,
                      engine=engine)
    typer.echo(f"written: {index}")


@app.command("report")
def report_command(
    runs: list[Path] = typer.Argument(..., help="One or more run folders written by `swmrctl track`."),
    out: Optional[Path] = typer.Option(None, help="Report folder (default: RUN/report for one run, else ./report-<time>)."),
    fmt: str = typer.Option("png", "--format", help="Figure format: png, svg or pdf."),
    animate: bool = typer.Option(False, "--animate", help="Also write animation.gif of the robot following the reference."),
) -> None:
    """Write the paper's kind of figures and Table II from run folders (several: overlaid, one colour each)."""
    from .report import RunFolderError, make_report

    with _exit_status():
        if fmt not in ("png", "svg", "pdf"):
            raise BadInput(f"--format must be png, svg or pdf, got '{fmt}'")
        try:
            folder = make_report(list(runs), out=out, fmt=fmt, animate=animate, overlay=len(runs) > 1)
        except RunFolderError as exc:
            raise BadInput(str(exc)) from exc
    typer.echo(f"report written to {folder}")


@app.command("bench")
def bench_command(
    robot: str = typer.Option(ROBOT, help="Robot file or shipped name."),
    trajectory: str = typer.Option(TRAJECTORY, help="Trajectory file or shipped name."),
    solver: Optional[list[str]] = typer.Option(None, help="Backends to time (repeat the option; default: every installed one)."),
    scaling: bool = typer.Option(False, "--scaling", help="Instead: the RTI backends (acados-rti beside the others) for N = 5..40 on the robot, and 2..6 wheels at N = 5."),
    startup: bool = typer.Option(False, "--startup", help="Instead: time to the first control step, new machine and cached."),
    json_file: Optional[Path] = typer.Option(None, "--json", help="Also write the table to this JSON file (machine, robot, trajectory, a row per backend; with --scaling per wheels and N)."),
    repeat: int = typer.Option(1, "--repeat", min=1, help="Run every backend this many times, in turn, and pool its steps (a shared machine's speed drifts between runs)."),
) -> None:
    """Time the control step (p50/p99) split into its phases: stg, linearise, solve and the rest."""
    from .bench import bench, installed, scaling as scaling_bench, startup as startup_bench

    with _exit_status():
        if scaling:
            scaling_bench(robot, solver, trajectory, json_file=json_file, repeat=repeat)
        elif startup:
            startup_bench(robot, trajectory, installed(solver, ("daqp-rti", "clarabel-rti")))
        else:
            bench(robot, trajectory, solver, json_file=json_file, repeat=repeat)


@app.command("sweep")
def sweep_command(
    spec: str = typer.Argument(..., metavar="SPEC.yaml | report",
                               help="The sweep spec (YAML; docs/sweep.md), or `report` and a sweep's folder."),
    folder: Optional[Path] = typer.Argument(None, metavar="[DIR]", help="With `report`: the sweep's folder."),
    out: Optional[Path] = typer.Option(None, help="Folder of the results, the run folders and the report."),
    workers: Optional[int] = typer.Option(None, help=_WORKERS_HELP),
    scheduler: Optional[str] = typer.Option(None, help=_SCHEDULER_HELP),
    run_timeout: Optional[float] = typer.Option(None, help="s a run may take (default: 10 x its reference's "
                                                "duration + 60 s); a run beyond it is an error row."),
    logs: str = typer.Option("failed", help="Which run folders keep their log.csv: none, failed or all."),
    resume: bool = typer.Option(False, "--resume", help="Run only the runs of the spec that have no row in OUT."),
    shuffle: bool = typer.Option(False, "--shuffle", help="Run in a random (fixed) order: a sweep stopped early "
                                 "is a random sample of the whole."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no tables."),
) -> None:
    """Run the cross product of a sweep spec (robots, trajectories, solvers, controllers, targets, conditions,
    seeds, overrides) on Dask: OUT/results.parquet and OUT/results.csv, one row per run, and OUT/report.md.
    `swmrctl sweep report DIR`: the per-axis tables, figures and failed runs (each with the command that repeats
    it) of a sweep's folder again."""
    from .sweep.command import SweepInterrupted, sweep
    from .sweep.report import make_report

    with _exit_status():
        if spec == "report" and not Path(spec).is_file():
            if folder is None:
                raise BadInput("swmrctl sweep report DIR: give the sweep's folder")
            make_report(folder)
            return
        if folder is not None:
            raise BadInput(f"unexpected argument '{folder}': swmrctl sweep SPEC.yaml --out DIR")
        if out is None:
            raise BadInput("give the folder of the results: swmrctl sweep SPEC.yaml --out DIR")
        try:
            sweep(Path(spec), out, _engine(workers, scheduler, run_timeout, quiet), logs=logs, resume=resume,
                  shuffle=shuffle)
        except SweepInterrupted as exc:
            _exit(str(exc), 130)


@app.command("tune")
def tune_command(
    spec: Path = typer.Argument(..., help="The tune spec (YAML; docs/sweep.md)."),
    trials: int = typer.Option(..., min=1, help="Trials to run (in this process; others may share the study)."),
    out: Path = typer.Option(..., help="Folder of the study: journal storage, trials.csv, best.yaml, trial runs."),
    storage: Optional[str] = typer.Option(None, help="An Optuna RDB URL (sqlite:///..., postgresql://...) instead of "
                                          "the journal file in OUT: several processes share one study."),
    study: Optional[str] = typer.Option(None, help="Study name (default: the spec's file name)."),
    workers: Optional[int] = typer.Option(None, help=_WORKERS_HELP),
    scheduler: Optional[str] = typer.Option(None, help=_SCHEDULER_HELP),
    run_timeout: Optional[float] = typer.Option(None, help="s a run may take (default: 10 x its reference's duration + 60 s)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Tune robot-file keys with Optuna: every trial a small sweep (trajectories x conditions x seeds) on Dask,
    violations and flips as constraints; OUT/best.yaml (a complete robot file) and OUT/trials.csv."""
    from .sweep.command import SweepInterrupted
    from .sweep.tune import tune

    with _exit_status():
        try:
            tune(spec, out, trials, _engine(workers, scheduler, run_timeout, quiet, label="tune"), storage=storage,
                 study_name=study)
        except SweepInterrupted as exc:
            _exit(str(exc), 130)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:  # outside a run (inside one, the run loop stops the robot first)
        sys.exit(130)


if __name__ == "__main__":
    main()

"""What `swmrctl track` does: load and check the inputs, build the scenario (swmrctl.scenario), run, write, show.

Bad input raises BadInput, a failed run RunFailed (swmrctl.errors); the command line maps them to its exit status.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import BadInput, RunFailed

if TYPE_CHECKING:
    from .interfaces import Target
    from .run.folder import RunFolder
    from .run.loop import RunLog
    from .scenario import Scenario


@dataclass(frozen=True, kw_only=True)
class TrackOptions:
    """The run itself: what to track with what, where to write; the target's own options are SimOptions / MujocoOptions /
    RosOptions."""

    robot: str  # robot file or shipped name
    trajectory: str  # trajectory file or shipped name
    solver: str  # NMPC backend, or `auto`
    target: str  # one of hw.targets.TARGETS
    out: Path | None = None  # run folder (None: a new folder under runs/)
    force: bool = False  # replace `out` whole if it is an existing run folder
    report: bool = False  # write the report into OUT/report afterwards
    quiet: bool = False  # no progress bar, no table
    controller: str = "nmpc"  # who is in charge in Moving: one of baselines.CONTROLLERS
    without: tuple[str, ...] = ()  # FSM states removed (ablations): starting, stopping
    strict: bool = False  # refuse (bad input) a reference that `swmrctl check` finds infeasible
    record: bool = False  # write run.mcap, a rosbag2 MCAP of the run (swmrctl.bag)


def track_command(opts: TrackOptions, target_values: dict | None = None) -> None:
    """`swmrctl track`; `target_values`: the targets' command-line options (hw.targets.TARGET_OPTIONS, by name;
    absent: the default). Raises BadInput or RunFailed."""
    from hw import targets

    from .config import ConfigError
    from .scenario import build_scenario, check_controller, make_target, run_into

    import solvers

    target_values = dict(target_values or {})
    try:
        info = targets.get(opts.target)
        options = targets.target_options(opts.target, target_values)
    except (LookupError, ValueError) as exc:
        raise BadInput(str(exc)) from None
    check_controller(opts.controller, opts.without)
    if opts.record:
        import importlib.util

        from .interfaces import install_hint

        if importlib.util.find_spec("rosbags") is None:
            raise BadInput("--record writes a rosbag2 file with the package rosbags; install it with: "
                           f"{install_hint('record')}")
        if info.ros and options.dry_run:
            raise BadInput("--record records a run; a dry run sends nothing and writes no run folder")
    try:
        scenario = build_scenario(opts.robot, opts.trajectory, opts.solver, controller=opts.controller,
                                  without=opts.without)
    except (ConfigError, solvers.BackendUnavailable) as exc:
        raise BadInput(str(exc)) from exc
    from .interfaces import TargetUnavailable

    if info.ros and (scenario.trajectory.start_pose is not None or scenario.trajectory.start_steering is not None):
        _warn("start_pose and start_steering of the trajectory file are ignored on a real robot: "
              "the run starts where the robot stands, with its wheels as they are")
    _check_reference(scenario, opts.strict)
    dry_run = info.ros and options.dry_run  # RosOptions: a ROS target's
    folder = None if dry_run else _run_folder(opts, scenario)  # checked before anything moves
    try:
        target = make_target(opts.target, scenario, options)
    except BaseException as exc:
        if folder is not None:
            folder.abandon()  # nothing ran: no folder of it is left
        if isinstance(exc, TargetUnavailable):
            raise (BadInput if exc.bad_input else RunFailed)(str(exc)) from exc
        raise
    observer = None
    if folder is not None:  # the streams on a ROS target, the bag with --record (swmrctl.serve.track)
        from .serve.track import observe

        observer, target = observe(scenario, target, opts.target, options if info.ros else None, opts.record)
        if observer is not None:
            folder = observer.folder(folder)
    if folder is None:
        try:
            _dry_run(scenario, target)
        except Exception as exc:  # as a run would end, but nothing was sent
            raise RunFailed(f"{type(exc).__name__} during the dry run: {exc}; nothing was sent") from exc
        finally:
            target.close()
        return
    given = {**{key: str(value) if isinstance(value, Path) else value for key, value in vars(opts).items()},
             **target_values}
    try:
        if opts.quiet:
            _, summary = run_into(folder, scenario, target, opts.solver, opts.target, options=given)
        else:
            _, summary = _with_progress(folder, scenario, target, opts, given)
    finally:
        target.close()
        if observer is not None:
            observer.close()
    out = folder.path
    if not opts.quiet:
        _show(summary, out)
    if not summary["result"]["ok"]:
        raise RunFailed(f"the run did not track the trajectory: {'; '.join(summary['result']['reasons'])}; "
                        f"the run folder is {out}")
    if opts.report:
        from .report import make_report

        report = make_report([out], out=out / "report", progress=not opts.quiet)
        if not opts.quiet:
            print(f"report written to {report}")


def _check_reference(scenario: Scenario, strict: bool) -> None:
    """`swmrctl check` before anything moves: a warning when the reference asks the wheels for more than their
    limits or passes near a singularity; with `strict` an infeasible reference is bad input."""
    from .feasibility import Feasibility
    from .scenario import feasibility_of

    found = feasibility_of(scenario)
    if found["feasible"] and not found["near_singular"]:
        return
    text = Feasibility(**{k: v for k, v in found.items() if k != "peak_fraction"},
                       peak=found["peak_fraction"]).describe()
    if strict and not found["feasible"]:
        raise BadInput(f"trajectory {scenario.trajectory.source}: {text} (--strict refuses it)")
    _warn(f"trajectory {scenario.trajectory.source}: {text}")


def _run_folder(opts: TrackOptions, scenario: Scenario) -> RunFolder:
    """The run's folder (`--out`, or a new one under runs/), checked: BadInput if it cannot be used."""
    from .run.folder import RunFolder, new_run_dir

    if opts.force and opts.out is None:
        raise BadInput("--force replaces the run folder that --out names; without --out every run gets a new one")
    if opts.out is None:
        folder = RunFolder(new_run_dir(Path("runs"), scenario.robot.name, scenario.trajectory.name, opts.solver,
                                       opts.target))
    else:
        folder = RunFolder(opts.out, replace=opts.force, what=f"--out {opts.out}")
    folder.check()
    return folder


def _show(summary: dict, out: Path) -> None:
    from .run.table import print_summary

    print_summary(summary, out)
    if "physics" in summary:
        ph = summary["physics"]
        print(f"physics: {ph['speed_factor']:.0f}x real time ({ph['cpu_speed_factor']:.0f}x in processor time; "
              f"{ph['steps_per_period']} steps per control period); the whole run with the controller: "
              f"{ph['run_speed_factor']:.0f}x")


def _warn(message: str) -> None:
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True).print(f"[bold yellow]warning:[/] {escape(message)}", highlight=False, soft_wrap=True)


def _dry_run(scenario: Scenario, target: Target) -> None:
    """One control step on the measured robot, printed instead of sent."""
    from .run.loop import clamp_command

    meas = target.measure()
    raw, info = scenario.tracker.step(meas)
    cmd, _ = clamp_command(raw, info.u, scenario.robot.bounds)
    print(target.describe(meas, cmd, info.state.value))


def _with_progress(folder: RunFolder, scenario: Scenario, target: Target, opts: TrackOptions,
                   given: dict) -> tuple[RunLog, dict]:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .scenario import run_into

    total = scenario.reference.duration
    with Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("t_ref {task.completed:5.1f}/{task.total:.1f} s"),
        TextColumn("{task.fields[state]}"), TimeElapsedColumn(), transient=True,
    ) as bar:
        task = bar.add_task(f"{scenario.robot.name} / {scenario.trajectory.name}", total=total, state="")
        tr = scenario.tracker

        def on_step(t, state):
            bar.update(task, completed=min(total, tr.reference_time(t)), state=state.value)

        return run_into(folder, scenario, target, opts.solver, opts.target, progress=on_step, options=given)

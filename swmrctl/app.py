"""What `swmrctl track` does: load and check the inputs, build, run, write, show.

Bad input raises BadInput, a failed run RunFailed (swmrctl.errors); the command line maps them to its exit status.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import BadInput, Interrupted, RunFailed

if TYPE_CHECKING:
    from hw.mujoco_sim import MujocoOptions
    from hw.ros_options import RosOptions
    from hw.sim import SimOptions

    from .config import RobotConfig, TrajectoryConfig
    from .controller import Controller
    from .interfaces import Target
    from .run.folder import RunFolder
    from .run.loop import LogSink, RunLog
    from .tracker import Tracker
    from .trajectory import Reference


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


@dataclass
class Scenario:
    """Everything a run is made of, validated."""

    robot: RobotConfig
    trajectory: TrajectoryConfig
    reference: Reference
    controller: Controller
    tracker: Tracker
    start_pose: np.ndarray
    start_beta: np.ndarray
    feasibility: dict | None = None  # `swmrctl check` of the reference (Feasibility.as_json), once asked: feasibility_of


def check_controller(controller: str, without=()) -> None:
    """Raises BadInput for an unknown controller or ablation, or an ablation the controller has no state for."""
    from .baselines import CONTROLLERS
    from .tracker.fsm import ABLATIONS

    if controller not in CONTROLLERS:
        raise BadInput(f"unknown controller '{controller}'; choose one of: {', '.join(CONTROLLERS)}")
    for name in without:
        if name not in ABLATIONS:
            raise BadInput(f"--without takes one of: {', '.join(ABLATIONS)}; got '{name}'")
    if without and controller == "kinematic":
        raise BadInput("--without applies to the FSM's Starting and Stopping, which the kinematic controller "
                       "does not use; choose --controller nmpc or dfl")


def build_scenario(robot_ref, trajectory_ref, solver: str, *, controller: str = "nmpc", without=()) -> Scenario:
    """Load, validate and build; raises ConfigError / BackendUnavailable for bad input (check_controller first)."""
    from .config import load_robot, load_trajectory
    from .controller import Controller
    from .tracker import Tracker
    from .trajectory import build_reference

    robot = load_robot(robot_ref)
    traj = load_trajectory(trajectory_ref)
    if traj.start_steering is not None and len(traj.start_steering) != robot.n:
        raise traj.error("start_steering",
                         f"has {len(traj.start_steering)} angles but robot '{robot.name}' has {robot.n} wheels")
    reference = build_reference(traj, robot)
    controller_parts = Controller(robot, solver)
    tracker = Tracker(controller_parts, reference, moving=controller, without=frozenset(without))
    pose = np.asarray(traj.start_pose if traj.start_pose is not None else reference.start_pose(), float)
    if traj.start_steering is not None:
        beta = np.asarray(traj.start_steering, float)
    else:
        beta = tracker.start_configuration(pose, np.zeros(robot.n))
    return Scenario(robot, traj, reference, controller_parts, tracker, pose, beta)


def make_target(name: str, scenario: Scenario, options=None, *, sim: SimOptions | None = None,
                mujoco: MujocoOptions | None = None, ros: RosOptions | None = None) -> Target:
    """The target `name` of hw.targets for the scenario, with `options` (or whichever of sim / mujoco / ros is of
    its options class; none: the defaults). A ROS target starts at the reference's start (the robot is to stand
    there), a simulator at the scenario's start. Raises TargetUnavailable when its package is missing."""
    from hw import targets

    info = targets.get(name)
    cls = info.target_class()
    options_class = info.options_class()
    given = next((o for o in (options, sim, mujoco, ros) if isinstance(o, options_class)), None) or options_class()
    pose = scenario.reference.start_pose() if info.ros else scenario.start_pose
    return cls.for_run(scenario.robot, pose, scenario.start_beta, given)


def execute(scenario: Scenario, target: Target, solver: str, target_name: str, progress=None, *,
            sink: LogSink | None = None, keep_rows: bool = False, options: dict | None = None) -> tuple[RunLog, dict]:
    """Run to rest, every step into `sink` (closed at the end); returns (log, summary), the summary's `result`
    saying whether the run tracked the trajectory. Raises LoopFailed (the robot brought to rest), with the log
    and the summary of the steps so far. keep_rows: keep every step's objects in log.rows. options: the
    command's options, for the summary's `provenance` (swmrctl.provenance)."""
    from .provenance import provenance
    from .run.loop import LoopFailed, run_loop
    from .run.summary import summarize

    started = time.time()

    tr = scenario.tracker
    max_duration = scenario.reference.duration + tr.ctl.overrun + 60.0
    wall = time.perf_counter()
    failed = None
    try:
        log = run_loop(tr, target, max_duration, on_step=progress, realtime=target.realtime, sink=sink,
                       keep_rows=keep_rows)
    except LoopFailed as exc:
        failed, log = exc, exc.log
    wall = time.perf_counter() - wall
    if sink is not None:
        sink.close()
        if sink.rows < len(log):
            log.truncate(sink.rows, f"{sink.path.name} holds the first {sink.rows} of the run's {len(log)} control "
                                    f"steps ({sink.error}): the summary covers those")
    # what `auto` picked, or the backend asked for; none when the NMPC is not in charge of Moving
    used = scenario.controller.backend.name if tr.moving == "nmpc" else "none"
    meta = {"robot": scenario.robot.name, "trajectory": scenario.trajectory.name, "solver": used, "target": target_name,
            **controller_meta(tr), "reference": reference_meta(scenario)}
    if used not in (solver, "none"):
        meta["solver_requested"] = solver
    summary = summarize(log, tr, meta)
    summary["provenance"] = provenance(options, target, scenario.controller.backend.name, started)
    physics = target.physics_summary()
    if physics is not None and len(log):  # a physics simulator: how much faster than real time
        summary["physics"] = {**physics, "run_speed_factor": summary["duration_s"] / wall}
    if failed is not None:
        failed.summary = summary
        raise failed
    return log, summary


def run_into(folder: RunFolder, scenario: Scenario, target: Target, solver: str, target_name: str, progress=None,
             keep_rows: bool = False, options: dict | None = None) -> tuple[RunLog, dict]:
    """`execute` into a checked run folder, which is written whether the run succeeds or fails: the input copies,
    log.csv as the run goes, summary.json. Raises BadInput (the folder cannot be prepared; nothing moved) or
    RunFailed (the robot brought to rest; the folder written)."""
    from .run.folder import ROBOT_COPY, TRAJECTORY_COPY
    from .run.loop import LoopFailed

    inputs = {ROBOT_COPY: Path(scenario.robot.source), TRAJECTORY_COPY: Path(scenario.trajectory.source)}
    samples = getattr(scenario.trajectory.path, "file", None)  # held resolved: where build_reference read it
    if samples is not None:
        inputs[Path(samples).name] = Path(samples)
    from functools import partial

    from .run.loop import icr_world

    sink = folder.start(inputs, scenario.robot.n, icr=partial(icr_world, scenario.tracker))
    try:
        log, summary = execute(scenario, target, solver, target_name, progress, sink=sink, keep_rows=keep_rows,
                               options=options)
    except LoopFailed as exc:
        folder.finish(exc.summary)
        raise (Interrupted if exc.interrupted else RunFailed)(f"{exc}; the run folder is {folder.path}") from None
    folder.finish(summary)
    return log, summary


def feasibility_of(scenario: Scenario) -> dict:
    """`swmrctl check` of the scenario's reference (swmrctl.feasibility), asked once."""
    if scenario.feasibility is None:
        from .feasibility import check

        scenario.feasibility = check(scenario.robot, scenario.reference,
                                     start_steering=scenario.trajectory.start_steering).as_json()
    return scenario.feasibility


def reference_meta(scenario: Scenario) -> dict:
    """The summary's record of the reference: its duration, whether the check found it feasible (the worst point,
    the fastest feasible duration, where it passes near a singularity) and how far a smoothed path is from the
    given points."""
    found = feasibility_of(scenario)
    meta = {key: found[key] for key in ("feasible", "duration_s", "worst", "fastest_duration_s", "near_singular")}
    meta["deviation"] = scenario.reference.deviation
    return meta


def controller_meta(tracker: Tracker) -> dict:
    """The summary's record of who was in charge in Moving and what the FSM was without."""
    from .tracker.fsm import differences

    return {"controller": tracker.moving, "without": sorted(tracker.without), "fsm_rules": differences(tracker.rules)}


def track_command(opts: TrackOptions, target_values: dict | None = None) -> None:
    """`swmrctl track`; `target_values`: the targets' command-line options (hw.targets.TARGET_OPTIONS, by name;
    absent: the default). Raises BadInput or RunFailed."""
    from hw import targets

    from .config import ConfigError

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

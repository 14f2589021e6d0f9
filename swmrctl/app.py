"""What `swmrctl track` does: load and check the inputs, build, run, write, show."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np


@dataclass
class TrackOptions:
    robot: str
    trajectory: str
    solver: str
    target: str
    out: Path | None
    report: bool
    steer_lag: float = 0.0
    drive_lag: float = 0.0
    latency: int = 0
    noise_position: float = 0.0
    noise_heading: float = 0.0
    noise_steering: float = 0.0
    seed: int = 0
    quiet: bool = False


TARGETS = ("sim", "mpo700")


@dataclass
class Scenario:
    """Everything a run is made of, validated."""

    robot: object
    trajectory: object
    reference: object
    controller: object
    tracker: object
    start_pose: np.ndarray
    start_beta: np.ndarray


def build_scenario(robot_ref, trajectory_ref, solver: str) -> Scenario:
    """Load, validate and build; raises ConfigError / BackendUnavailable for bad input."""
    from .config import ConfigError, load_robot, load_trajectory
    from .controller import Controller
    from .tracker import Tracker
    from .trajectory import build_reference

    robot = load_robot(robot_ref)
    traj = load_trajectory(trajectory_ref)
    if traj.start_steering is not None and len(traj.start_steering) != robot.n:
        raise ConfigError(
            traj.source, f"has {len(traj.start_steering)} angles but robot '{robot.name}' has {robot.n} wheels",
            key="start_steering", kind="trajectory file",
        )
    reference = build_reference(traj)
    controller = Controller(robot, solver)
    tracker = Tracker(controller, reference)
    pose = np.asarray(traj.start_pose if traj.start_pose is not None else reference.start_pose(), float)
    if traj.start_steering is not None:
        beta = np.asarray(traj.start_steering, float)
    else:
        beta = tracker.start_configuration(pose, np.zeros(robot.n))
    return Scenario(robot, traj, reference, controller, tracker, pose, beta)


def make_target(name: str, scenario: Scenario, options: TrackOptions):
    from hw.sim import SimOptions, Simulator
    from .odometry import WheelGeometry

    robot = scenario.robot
    if name == "sim":
        sim_options = SimOptions(
            steer_lag=options.steer_lag, drive_lag=options.drive_lag, latency_steps=options.latency,
            noise_position=options.noise_position, noise_heading=options.noise_heading,
            noise_steering=options.noise_steering, seed=options.seed,
        )
        return Simulator(
            WheelGeometry(robot.positions, robot.caster_offset), robot.limits, 1.0 / robot.control.rate_hz,
            scenario.start_pose, scenario.start_beta, sim_options,
        )
    raise LookupError(name)


def execute(scenario: Scenario, target, solver: str, target_name: str, progress=None):
    """Run to rest; returns (log, summary)."""
    from .run import run_loop, summarize

    tr = scenario.tracker
    max_duration = scenario.reference.duration + tr.ctl.overrun + 60.0
    log = run_loop(tr, target, max_duration, on_step=progress)
    meta = {"robot": scenario.robot.name, "trajectory": scenario.trajectory.name, "solver": solver, "target": target_name}
    return log, summarize(log, tr, meta)


def track_command(opts: TrackOptions, fail: Callable[[str, int], None]) -> None:
    from .config import ConfigError

    import solvers

    if opts.target not in TARGETS:
        fail(f"unknown target '{opts.target}'; choose one of: {', '.join(TARGETS)}", 2)
    if opts.target == "mpo700":
        fail("target 'mpo700' needs the MPO-700 ROS 2 driver, which this version of swmrctl does not include yet; "
             "use --target sim", 2)
    for name, value in [("--steer-lag", opts.steer_lag), ("--drive-lag", opts.drive_lag),
                        ("--noise-position", opts.noise_position), ("--noise-heading", opts.noise_heading),
                        ("--noise-steering", opts.noise_steering), ("--latency", opts.latency)]:
        if not np.isfinite(value) or value < 0:
            fail(f"{name} must be a finite number >= 0, got {value}", 2)
    try:
        scenario = build_scenario(opts.robot, opts.trajectory, opts.solver)
    except ConfigError as exc:
        fail(str(exc), 2)
    except solvers.BackendUnavailable as exc:
        fail(str(exc), 2)
    target = make_target(opts.target, scenario, opts)
    from .run import RunFailed, new_run_dir, write_run_folder

    out = opts.out or new_run_dir(Path("runs"), scenario.robot.name, scenario.trajectory.name, opts.solver)
    try:
        if opts.quiet:
            log, summary = execute(scenario, target, opts.solver, opts.target)
        else:
            log, summary = _with_progress(scenario, target, opts)
    except RunFailed as exc:
        fail(str(exc), 1)
    finally:
        target.close()
    extra = {}
    samples = getattr(scenario.trajectory.path, "file", None)
    if samples is not None:
        extra[Path(samples).name] = Path(scenario.trajectory.source).parent / samples
    write_run_folder(out, log, summary, Path(scenario.robot.source), Path(scenario.trajectory.source),
                     scenario.robot.n, extra)
    if not opts.quiet:
        from .summary_table import print_summary

        print_summary(summary, out)
    if opts.report:
        from .report import make_report

        folder = make_report([out], out=out / "report", progress=not opts.quiet)
        if not opts.quiet:
            print(f"report written to {folder}")


def _with_progress(scenario: Scenario, target, opts: TrackOptions):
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

        return execute(scenario, target, opts.solver, opts.target, progress=on_step)

"""What `swmrctl track` does: load and check the inputs, build, run, write, show.

Bad input raises BadInput, a failed run RunFailed (swmrctl.errors); the command line maps them to its exit status.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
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
    from .run import LogSink, RunLog
    from .run_folder import RunFolder
    from .tracker import Tracker
    from .trajectory import Reference


@dataclass(frozen=True, kw_only=True)
class TrackOptions:
    """The run itself: what to track with what, where to write; the target's own options are SimOptions / MujocoOptions /
    RosOptions."""

    robot: str  # robot file or shipped name
    trajectory: str  # trajectory file or shipped name
    solver: str  # NMPC backend, or `auto`
    target: str  # one of TARGETS
    out: Path | None = None  # run folder (None: a new folder under runs/)
    force: bool = False  # replace `out` whole if it is an existing run folder
    report: bool = False  # write the report into OUT/report afterwards
    quiet: bool = False  # no progress bar, no table
    controller: str = "nmpc"  # who is in charge in Moving: one of baselines.CONTROLLERS
    without: tuple[str, ...] = ()  # FSM states removed (ablations): starting, stopping


TARGETS = ("sim", "mujoco", "mpo700", "ros2-control")

# The simulator's options that must be finite and >= 0, by the command line's flag, in the order they are checked.
_SIM_FLAGS = {"steer_lag": "--steer-lag", "drive_lag": "--drive-lag", "noise_position": "--noise-position",
              "noise_heading": "--noise-heading", "noise_steering": "--noise-steering",
              "noise_drive": "--noise-drive", "latency_steps": "--latency"}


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


def build_scenario(robot_ref, trajectory_ref, solver: str, *, controller: str = "nmpc", without=(),
                   parts: Controller | None = None) -> Scenario:
    """Load, validate and build; raises ConfigError / BackendUnavailable for bad input (check_controller first).
    parts: a Controller already built of this very robot file and solver, to reuse (a sweep's worker keeps one)."""
    from .config import load_robot, load_trajectory
    from .controller import Controller
    from .tracker import Tracker
    from .trajectory import build_reference

    robot = load_robot(robot_ref)
    traj = load_trajectory(trajectory_ref)
    if traj.start_steering is not None and len(traj.start_steering) != robot.n:
        raise traj.error("start_steering",
                         f"has {len(traj.start_steering)} angles but robot '{robot.name}' has {robot.n} wheels")
    reference = build_reference(traj)
    controller_parts = parts if parts is not None else Controller(robot, solver)
    tracker = Tracker(controller_parts, reference, moving=controller, without=frozenset(without))
    pose = np.asarray(traj.start_pose if traj.start_pose is not None else reference.start_pose(), float)
    if traj.start_steering is not None:
        beta = np.asarray(traj.start_steering, float)
    else:
        beta = tracker.start_configuration(pose, np.zeros(robot.n))
    return Scenario(robot, traj, reference, controller_parts, tracker, pose, beta)


def make_target(name: str, scenario: Scenario, *, sim: SimOptions | None = None,
                mujoco: MujocoOptions | None = None, ros: RosOptions | None = None) -> Target:
    """The target `name` for the scenario: `sim` takes the simulator's options, `mujoco` the physics simulator's,
    a real robot the ROS ones."""
    from .kinematics import WheelKinematics

    robot = scenario.robot
    if name == "sim":
        from hw.sim import SimOptions, Simulator

        return Simulator(
            WheelKinematics(robot.positions, robot.caster_offset), robot.bounds, 1.0 / robot.control.rate_hz,
            scenario.start_pose, scenario.start_beta, sim or SimOptions(),
        )
    if name == "mujoco":
        from hw.mujoco_sim import MujocoOptions, MujocoSim

        return MujocoSim(robot, 1.0 / robot.control.rate_hz, scenario.start_pose, scenario.start_beta,
                         mujoco or MujocoOptions())
    if name in ("mpo700", "ros2-control"):
        import importlib.util

        from hw.ros_options import RosOptions

        from .interfaces import TargetUnavailable

        if importlib.util.find_spec("cyclonedds") is None:
            raise TargetUnavailable(
                f"target '{name}' needs the package cyclonedds; install it with: pip install 'swmrctl[mpo700]'",
                bad_input=True,
            )
        if name == "mpo700":
            from hw.mpo700 import Mpo700 as RosTarget
        else:
            from hw.ros2_control import Ros2Control as RosTarget

        # Odometry starts at the reference's start: the robot is to stand there.
        return RosTarget(robot, scenario.reference.start_pose(), ros or RosOptions())
    raise LookupError(name)


def execute(scenario: Scenario, target: Target, solver: str, target_name: str, progress=None, *,
            sink: LogSink | None = None, keep_rows: bool = False) -> tuple[RunLog, dict]:
    """Run to rest, every step into `sink` (closed at the end); returns (log, summary), the summary's `result`
    saying whether the run tracked the trajectory. Raises LoopFailed (the robot brought to rest), with the log
    and the summary of the steps so far. keep_rows: keep every step's objects in log.rows."""
    from .run import LoopFailed, run_loop
    from .run_summary import summarize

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
            **controller_meta(tr)}
    if used not in (solver, "none"):
        meta["solver_requested"] = solver
    summary = summarize(log, tr, meta)
    if hasattr(target, "speed_factor") and len(log):  # a physics simulator: how much faster than real time
        summary["physics"] = {"steps_per_period": target.substeps, "speed_factor": target.speed_factor,
                              "cpu_speed_factor": target.cpu_speed_factor,
                              "run_speed_factor": summary["duration_s"] / wall}
    if failed is not None:
        failed.summary = summary
        raise failed
    return log, summary


def run_into(folder: RunFolder, scenario: Scenario, target: Target, solver: str, target_name: str, progress=None,
             keep_rows: bool = False) -> tuple[RunLog, dict]:
    """`execute` into a checked run folder, which is written whether the run succeeds or fails: the input copies,
    log.csv as the run goes, summary.json. Raises BadInput (the folder cannot be prepared; nothing moved) or
    RunFailed (the robot brought to rest; the folder written)."""
    from .run import LoopFailed
    from .run_folder import ROBOT_COPY, TRAJECTORY_COPY

    inputs = {ROBOT_COPY: Path(scenario.robot.source), TRAJECTORY_COPY: Path(scenario.trajectory.source)}
    samples = getattr(scenario.trajectory.path, "file", None)  # held resolved: where build_reference read it
    if samples is not None:
        inputs[Path(samples).name] = Path(samples)
    from functools import partial

    from .run import icr_world

    sink = folder.start(inputs, scenario.robot.n, icr=partial(icr_world, scenario.tracker))
    try:
        log, summary = execute(scenario, target, solver, target_name, progress, sink=sink, keep_rows=keep_rows)
    except LoopFailed as exc:
        folder.finish(exc.summary)
        raise (Interrupted if exc.interrupted else RunFailed)(f"{exc}; the run folder is {folder.path}") from None
    folder.finish(summary)
    return log, summary


def controller_meta(tracker: Tracker) -> dict:
    """The summary's record of who was in charge in Moving and what the FSM was without."""
    from .tracker.fsm import differences

    return {"controller": tracker.moving, "without": sorted(tracker.without), "fsm_rules": differences(tracker.rules)}


def track_command(opts: TrackOptions, *, sim: SimOptions, ros: RosOptions,
                  mujoco: MujocoOptions | None = None) -> None:
    """`swmrctl track`; raises BadInput or RunFailed."""
    from .config import ConfigError

    import solvers

    if opts.target not in TARGETS:
        raise BadInput(f"unknown target '{opts.target}'; choose one of: {', '.join(TARGETS)}")
    for field_name, flag in _SIM_FLAGS.items():
        value = getattr(sim, field_name)
        if not np.isfinite(value) or value < 0:
            raise BadInput(f"{flag} must be a finite number >= 0, got {value}")
    ros = _checked_ros_options(opts.target, ros)
    mujoco = _checked_mujoco_options(opts.target, sim, mujoco)
    check_controller(opts.controller, opts.without)
    try:
        scenario = build_scenario(opts.robot, opts.trajectory, opts.solver, controller=opts.controller,
                                  without=opts.without)
    except (ConfigError, solvers.BackendUnavailable) as exc:
        raise BadInput(str(exc)) from exc
    from .interfaces import TargetUnavailable

    if opts.target in ("mpo700", "ros2-control") and (scenario.trajectory.start_pose is not None
                                 or scenario.trajectory.start_steering is not None):
        _warn("start_pose and start_steering of the trajectory file are ignored on a real robot: "
              "the run starts where the robot stands, with its wheels as they are")
    folder = None if ros.dry_run else _run_folder(opts, scenario)  # checked before anything moves
    try:
        target = make_target(opts.target, scenario, sim=sim, mujoco=mujoco, ros=ros)
    except BaseException as exc:
        if folder is not None:
            folder.abandon()  # nothing ran: no folder of it is left
        if isinstance(exc, TargetUnavailable):
            raise (BadInput if exc.bad_input else RunFailed)(str(exc)) from exc
        raise
    if folder is None:
        try:
            _dry_run(scenario, target)
        except Exception as exc:  # as a run would end, but nothing was sent
            raise RunFailed(f"{type(exc).__name__} during the dry run: {exc}; nothing was sent") from exc
        finally:
            target.close()
        return
    try:
        if opts.quiet:
            _, summary = run_into(folder, scenario, target, opts.solver, opts.target)
        else:
            _, summary = _with_progress(folder, scenario, target, opts)
    finally:
        target.close()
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


def _run_folder(opts: TrackOptions, scenario: Scenario) -> RunFolder:
    """The run's folder (`--out`, or a new one under runs/), checked: BadInput if it cannot be used."""
    from .run_folder import RunFolder, new_run_dir

    if opts.force and opts.out is None:
        raise BadInput("--force replaces the run folder that --out names; without --out every run gets a new one")
    if opts.out is None:
        folder = RunFolder(new_run_dir(Path("runs"), scenario.robot.name, scenario.trajectory.name, opts.solver))
    else:
        folder = RunFolder(opts.out, replace=opts.force, what=f"--out {opts.out}")
    folder.check()
    return folder


def _show(summary: dict, out: Path) -> None:
    from .summary_table import print_summary

    print_summary(summary, out)
    if "physics" in summary:
        ph = summary["physics"]
        print(f"physics: {ph['speed_factor']:.0f}x real time ({ph['cpu_speed_factor']:.0f}x in processor time; "
              f"{ph['steps_per_period']} steps per control period); the whole run with the controller: "
              f"{ph['run_speed_factor']:.0f}x")


def _checked_ros_options(target: str, ros: RosOptions) -> RosOptions:
    """Options of a real robot: only with one, and valid; with the domain id resolved (given, $ROS_DOMAIN_ID, 0)."""
    from .config import ros_name_problem

    if target not in ("mpo700", "ros2-control"):
        for flag, given in [("--namespace", ros.namespace is not None), ("--domain-id", ros.domain_id is not None),
                            ("--dry-run", ros.dry_run)]:
            if given:
                raise BadInput(f"{flag} applies to a real robot (--target mpo700 or ros2-control), not to the simulator")
        return ros
    if ros.namespace is not None and ros_name_problem(ros.namespace, namespace=True):
        raise BadInput(f"--namespace {ros_name_problem(ros.namespace, namespace=True)}")
    if ros.domain_id is None:
        env = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if env and not env.isdigit():
            raise BadInput(f"ROS_DOMAIN_ID must be a whole number, got '{env}'")
        ros = replace(ros, domain_id=int(env) if env else 0)
    if not 0 <= ros.domain_id <= 232:  # the largest domain whose RTPS ports fit in 16 bits
        raise BadInput(f"--domain-id must be in 0..232, got {ros.domain_id}")
    return ros


def _checked_mujoco_options(target: str, sim: SimOptions, mujoco: MujocoOptions | None) -> MujocoOptions | None:
    """Options of the physics simulator: only with it, and valid; with the latency, the measurement noise and the
    seed the command line gives both simulators (SimOptions') filled in. None for another target."""
    from hw.mujoco_sim import POSE_SOURCES, STEERING_MODES, MujocoOptions

    given = mujoco or MujocoOptions()
    if target != "mujoco":
        default = MujocoOptions()
        for flag, key in [("--mujoco-steering", "steering"), ("--mujoco-pose", "pose"),
                          ("--mujoco-friction", "friction"), ("--mujoco-torsion", "torsion"),
                          ("--mujoco-payload", "payload_mass"), ("--mujoco-payload-offset", "payload_offset")]:
            if tuple(np.atleast_1d(getattr(given, key))) != tuple(np.atleast_1d(getattr(default, key))):
                raise BadInput(f"{flag} applies to the physics simulator (--target mujoco)")
        return None
    for flag, value in [("--steer-lag", sim.steer_lag), ("--drive-lag", sim.drive_lag)]:
        if value:
            raise BadInput(f"{flag} applies to --target sim: in --target mujoco the servos have their own dynamics")
    if given.steering not in STEERING_MODES:
        raise BadInput(f"--mujoco-steering must be one of {', '.join(STEERING_MODES)}, got '{given.steering}'")
    if given.pose not in POSE_SOURCES:
        raise BadInput(f"--mujoco-pose must be one of {', '.join(POSE_SOURCES)}, got '{given.pose}'")
    if not (np.isfinite(given.friction) and given.friction > 0):
        raise BadInput(f"--mujoco-friction must be a finite number > 0, got {given.friction}")
    for flag, value in [("--mujoco-torsion", given.torsion), ("--mujoco-payload", given.payload_mass)]:
        if not (np.isfinite(value) and value >= 0):
            raise BadInput(f"{flag} must be a finite number >= 0, got {value}")
    if not all(np.isfinite(given.payload_offset)):
        raise BadInput(f"--mujoco-payload-offset must be three finite numbers, got {given.payload_offset}")
    return replace(given, latency_steps=sim.latency_steps, noise_position=sim.noise_position,
                   noise_heading=sim.noise_heading, noise_steering=sim.noise_steering, noise_drive=sim.noise_drive,
                   seed=sim.seed)


def _warn(message: str) -> None:
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True).print(f"[bold yellow]warning:[/] {escape(message)}", highlight=False, soft_wrap=True)


def _dry_run(scenario: Scenario, target: Target) -> None:
    """One control step on the measured robot, printed instead of sent."""
    from .run import clamp_command

    meas = target.measure()
    raw, info = scenario.tracker.step(meas)
    cmd, _ = clamp_command(raw, info.u, scenario.robot.bounds)
    print(target.describe(meas, cmd, info.state.value))


def _with_progress(folder: RunFolder, scenario: Scenario, target: Target, opts: TrackOptions) -> tuple[RunLog, dict]:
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

        return run_into(folder, scenario, target, opts.solver, opts.target, progress=on_step)

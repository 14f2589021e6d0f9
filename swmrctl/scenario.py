"""A run's scenario and its execution, as every command that runs one calls them (`track`, `bench`, `compare`,
`paper`, `serve`): check the controller, build the scenario from the robot and trajectory files, make the target,
execute it, into a run folder or not.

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
    reference = build_reference(traj, robot)
    controller_parts = parts if parts is not None else Controller(robot, solver)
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

"""`swmrctl serve`: a long-running process that holds the robot at rest and follows each path it is sent.

One control loop, on the period grid of the robot file, for as long as the process runs: between paths it
measures the robot and commands rest (the targets' watchdogs and e-stop handling run as in `track`); a path
(hw/ros_streams.py: `swmrctl/path`) is checked (paths.py), made into a trajectory file and its samples in a
staging folder (in a thread, while the loop holds the robot), and followed by the run loop of `track`
(swmrctl.scenario.run_into) into a run folder of its own under --out. While a path is followed, an empty path stops
it and a new one replaces it (`hardware.serve.new_path`): the tracker is told to stop (stops.py) and comes to
rest by its stop planner, then the new path starts from there if it starts at the robot.

The status (docs/serve.md) goes out on every change and at least every `hardware.serve.status_period`; the
reference, the NMPC's plan and the reference pose with every step (streams.py); with --record every run's
run.mcap (swmrctl.bag).
"""

from __future__ import annotations

import concurrent.futures
import math
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import Interrupted, RunFailed
from ..interfaces import State, WheelCommand
from .paths import CheckedPath, PathInput, PathRejected, check_path, start_problem
from .target import ServedTarget, Settings, compose

# The status's states (docs/serve.md, "What each status means").
IDLE, ACCEPTED, MOVING, STOPPING = "idle", "accepted", "moving", "stopping"
SUCCEEDED, FAILED, REJECTED, CANCELLED = "succeeded", "failed", "rejected", "cancelled"
STATES = (IDLE, ACCEPTED, MOVING, STOPPING, SUCCEEDED, FAILED, REJECTED, CANCELLED)


@dataclass
class Run:
    """The path being followed."""

    path: CheckedPath
    tracker: Any
    folder: Any
    name: str
    fsm: str | None = None
    t: float = 0.0
    stop_reason: str | None = None  # why it was told to stop (cancelled)


@dataclass
class Status:
    state: str = IDLE
    reason: str = ""
    fsm: str | None = None
    path_stamp: float | None = None
    frame: str | None = None
    progress: float | None = None
    duration: float | None = None
    errors: dict | None = None
    run_folder: str | None = None
    pose: list | None = None  # the robot's pose: the one fed to the controller (in the path's frame), else odometry
    paths: dict = field(default_factory=lambda: {s: 0 for s in (ACCEPTED, SUCCEEDED, FAILED, REJECTED, CANCELLED)})

    def as_dict(self) -> dict:
        def finite(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        return {"state": self.state, "reason": self.reason, "fsm": self.fsm, "path_stamp": finite(self.path_stamp),
                "frame": self.frame, "progress": finite(self.progress), "duration": finite(self.duration),
                "errors": self.errors, "run_folder": self.run_folder, "pose": self.pose, "paths": dict(self.paths)}


class Server:
    """The serve loop (see the module's doc). `run` returns whether nothing failed."""

    def __init__(self, *, robot, controller, target: ServedTarget, target_name: str, bus, settings: Settings,
                 out: Path, solver: str, strict: bool = False, recorder=None, moving: str = "nmpc",
                 on_status: Callable[[dict], None] | None = None, stamp: Callable[[float], float]):
        self.robot, self.controller, self.target, self.target_name = robot, controller, target, target_name
        self.bus, self.settings, self.out, self.solver = bus, settings, Path(out), solver
        self.strict, self.recorder, self.moving = strict, recorder, moving
        self.on_status = on_status
        self.stamp = stamp
        from .observed import Streams

        self.streams = Streams(bus, recorder, stamp, robot)
        # What a run imports, imported now: between the robot's last step at rest and its run's first step nothing
        # may take long (a first import took 0.15 s on a loaded machine, and the loop's watchdog trips at 0.1 s).
        from .. import scenario, trajectory  # noqa: F401
        from ..config import samples  # noqa: F401
        from ..run import folder, loop, summary  # noqa: F401
        self.period = 1.0 / robot.control.rate_hz
        lo, hi = robot.bounds.drive_acceleration
        self.acceleration = min(-lo, hi)
        self.status = Status()
        self.run_: Run | None = None
        self.pending: CheckedPath | None = None  # accepted by its checks, to start once the robot is at rest
        self._building: concurrent.futures.Future | None = None
        self._building_path: CheckedPath | None = None
        self._build_cancelled: str | None = None  # why the path being made was cancelled
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="swmrctl-path")
        self._status_at = -math.inf
        self._next_step = time.perf_counter()
        self._measured_at = math.inf  # perf_counter of the last measurement at rest
        hardware = robot.hardware
        self._stamp_gap = math.inf if hardware is None else hardware.joint_state_timeout
        self._beta: np.ndarray | None = None  # the last measured steering (what rest holds)
        self._pose: np.ndarray | None = None  # the last measured pose, odometry frame
        self._t = 0.0  # the last measurement's time
        self._runs = 0
        self.stalls_at_rest = 0
        self.failed = False
        self.fault: str | None = None  # a failure of the robot (the loop cannot go on)
        self.stopped_by: str | None = None  # the signal that ended serve

    # ------------------------------------------------------------------ status
    def publish(self, force: bool = False, **changes) -> None:
        # A change of what it does (not of its progress) goes out at once.
        changed = any(getattr(self.status, k) != v for k, v in changes.items() if k in ("state", "reason", "fsm"))
        for k, v in changes.items():
            setattr(self.status, k, v)
        now = time.monotonic()
        if force or changed or now - self._status_at >= self.settings.serve.status_period:
            self._status_at = now
            status = self.status.as_dict()
            self.bus.status(status)
            if self.recorder is not None:
                self.recorder.status(status)
            if self.on_status is not None:
                self.on_status(status)

    def _count(self, state: str) -> None:
        self.status.paths[state] += 1

    def reject(self, path: PathInput | CheckedPath, reason: str) -> None:
        self._count(REJECTED)
        self.publish(force=True, state=REJECTED, reason=reason, path_stamp=path.stamp, frame=path.frame_id,
                     fsm=None, progress=None, duration=None, errors=None, run_folder=None)

    # ------------------------------------------------------------------ the paths heard
    def take_paths(self) -> None:
        for fields in self.bus.paths():
            path = PathInput(**fields)
            if path.empty:
                self._cancel("an empty path was received")
                continue
            try:
                checked = check_path(path, self.settings.frames, self.settings.serve.speed,
                                     self.settings.serve.angular_speed, self.acceleration)
            except PathRejected as exc:
                self.reject(path, str(exc))
                continue
            if self.run_ is not None or self._building is not None:
                if self.settings.serve.new_path == "reject":
                    self.reject(checked, "a path is being followed (hardware.serve.new_path: reject)")
                    continue
                self._cancel("replaced by a newer path")
            self.pending = checked

    def _cancel(self, why: str) -> None:
        self.pending = None
        if self._building is not None:
            self._building.cancel()
            self._build_cancelled = why  # (a build under way cannot be cancelled: its run is dropped when made)
        if self.run_ is not None:
            self.run_.stop_reason = why
            self.run_.tracker.request_stop(why)
            self.publish(force=True, state=STOPPING, reason=why)
        elif self._building is None:
            self.publish(force=True, state=IDLE, reason=f"{why}: nothing was being followed")

    # ------------------------------------------------------------------ the loop
    def run(self) -> bool:
        """Serve until a stop signal (or a failure of the robot); returns whether nothing failed."""
        try:
            self._hold_step()
            self.publish(force=True, state=IDLE, reason="waiting for a path")
            self.streams.limits(self._t, force=True)  # transient local: heard by whoever subscribes later
            while True:
                self._hold_step()
                if self._building is not None and self._building.done():
                    self._start_built()
                elif self.pending is not None and self._building is None:
                    self._build(self.pending)
        except KeyboardInterrupt as exc:
            self.stopped_by = str(exc) or "SIGINT"
            self._rest()
        except Exception as exc:  # the robot, in the loop between paths: it is brought to rest
            self.fault = f"{type(exc).__name__}: {exc}" if not str(exc) else str(exc)
            self.failed = True
            self._rest()
        finally:
            self._pool.shutdown(wait=False, cancel_futures=True)
        end = (f"serve ended ({self.stopped_by})" if self.fault is None
               else f"serve ended: {self.fault}; the robot was brought to rest")
        self.publish(force=True, state=IDLE, reason=end, fsm=None, progress=None)
        return not self.failed

    def _rest(self) -> None:
        if self._beta is not None:
            try:
                self.target.bring_to_rest(self._beta)
            except Exception:
                pass

    def _hold_step(self, listen: bool = True) -> None:
        """One control period at rest: measure (the watchdogs), command rest, hear the topics, on the grid. A stall
        of serve's own loop (a starved machine) is no danger at rest: the drives have been told to stand, and the
        next command tells them so again; it is counted (stalls_at_rest), the odometry's gap forgiven."""
        from hw.loop_watch import ControlLoopStalled

        late = time.perf_counter() - self._measured_at > self.period + self._stamp_gap
        if late:
            # Late by more than the joint states' stamps may jump (a stall shorter than control_overrun): the robot's
            # joint states kept coming meanwhile, and the reader's queue may have dropped some; at rest nothing moved.
            self.stalls_at_rest += 1
            self.target.forgive_stall()
        try:
            meas = self.target.measure()
            self._measured_at = time.perf_counter()
            self._beta, self._pose, self._t = meas.beta, meas.pose, meas.t
            self.status.pose = [round(float(v), 4) for v in meas.pose]
            # (a stall between the measurement and the command too: 0.234 s at load 5 ended a serve waiting for a
            # path; the rest command goes out at the next step)
            self.target.command(WheelCommand.rest(meas.beta))
        except ControlLoopStalled:
            self.stalls_at_rest += not late
            self.target.forgive_stall()
            self._next_step = time.perf_counter()
            return
        if self.recorder is not None:
            self.recorder.rest_step(meas, self.stamp(meas.t))
        if listen:
            self.take_paths()
            self.publish()
        now = time.perf_counter()
        self._next_step = max(self._next_step + self.period, now - self.period)
        time.sleep(max(0.0, self._next_step - now))

    # ------------------------------------------------------------------ one path
    def _build(self, path: CheckedPath) -> None:
        """Start making the path's tracker (in a thread: the loop holds the robot meanwhile)."""
        self.pending = None
        pose = self._pose
        if path.frame_id == self.settings.map_frame and self.settings.pose_source == "tf":
            transform = self.target.map_pose()
            if transform is None:
                self.reject(path, f"no {self.settings.map_frame} -> {self.settings.odometry.odom_frame} transform "
                                  f"within hardware.tf_timeout {self.settings.tf_timeout:g} s: the path's frame "
                                  "cannot be related to the robot")
                return
            pose = compose(transform, pose)
        problem = start_problem(path.poses[0], pose, self.settings.serve.start_distance,
                                self.settings.serve.start_angle)
        if problem is not None:
            self.reject(path, problem)
            return
        self._runs += 1
        self._building_path = path
        self._build_cancelled = None
        self._building = self._pool.submit(self._make_run, path, self._runs)

    def _make_run(self, path: CheckedPath, k: int) -> tuple | str:
        """The run of a path: its trajectory file and samples, its reference and tracker, `swmrctl check` of the
        reference (--strict refuses a path it finds infeasible; the run's summary reports it, made here and not
        after the run's last step: 0.10-0.17 s at load 5-6 that the loop at rest would wait), its run folder; or why
        it cannot be followed."""
        from ..config import ConfigError, trajectory_from_dict
        from ..feasibility import check
        from ..run.folder import safe_name
        from ..trajectory import build_reference
        from .stops import StoppableTracker

        stamp = time.strftime("%Y%m%d-%H%M%S")
        name = f"path-{k:04d}"
        staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=self.out))
        try:
            _, data = path.write(staging, name)
            import yaml

            trajectory_file = staging / "trajectory.yaml"
            trajectory_file.write_text(yaml.safe_dump(data, sort_keys=False))
            traj = trajectory_from_dict(data, source=str(trajectory_file), base_dir=staging)
            reference = build_reference(traj, self.robot)
            tracker = StoppableTracker(self.controller, reference, moving=self.moving)
            found = check(self.robot, reference, start_steering=traj.start_steering)
            if self.strict and not found.feasible:
                shutil.rmtree(staging, ignore_errors=True)
                return f"{found.describe()} (--strict)"
        except ConfigError as exc:
            shutil.rmtree(staging, ignore_errors=True)
            return f"the path cannot be followed: {exc}"
        from .observed import ObservedFolder

        folder = ObservedFolder(self.out / f"{stamp}-{name}-{safe_name(self.robot.name)}", self)
        folder.check()
        folder.staging = staging
        return Run(path, tracker, folder, name), traj, reference, found.as_json()

    def _start_built(self) -> None:
        future, self._building = self._building, None
        if future.cancelled():
            self._count(CANCELLED)
            self.publish(force=True, state=CANCELLED, reason=f"{self._build_cancelled} before it started",
                         path_stamp=self._building_path.stamp)
            return
        try:
            made = future.result()
        except Exception as exc:  # noqa: BLE001 - a path we could not turn into a run: rejected, serve goes on
            self.reject(self._building_path, f"{type(exc).__name__} while preparing the path: {exc}")
            return
        if isinstance(made, str):
            self.reject(self._building_path, made)
            return
        if self._build_cancelled is not None:  # an empty or newer path came while this one was made
            shutil.rmtree(made[0].folder.staging, ignore_errors=True)
            made[0].folder.abandon()
            self._count(CANCELLED)
            self.publish(force=True, state=CANCELLED, reason=f"{self._build_cancelled} before it started",
                         path_stamp=self._building_path.stamp)
            return
        self._follow(*made)

    def _follow(self, run: Run, traj, reference, feasibility: dict) -> None:
        from ..scenario import Scenario, run_into

        path = run.path
        self.run_ = run
        self.target.in_map = path.frame_id == self.settings.map_frame and self.settings.pose_source == "tf"
        self._count(ACCEPTED)
        self.publish(force=True, state=ACCEPTED, reason="", path_stamp=path.stamp, frame=path.frame_id,
                     fsm=None, progress=0.0, duration=reference.duration, errors=None,
                     run_folder=str(run.folder.path))
        if self.recorder is not None:
            self.recorder.map_frame = self.settings.map_frame
            self.recorder.begin(run.folder.path, reference, path.frame_id)
        self.streams.reference(reference, path.frame_id, self._t, pool=self._pool)  # made and sent beside the loop
        scenario = Scenario(self.robot, traj, reference, self.controller, run.tracker, self._pose, self._beta,
                            feasibility=feasibility)
        state, reason, summary = SUCCEEDED, "", None
        # The run's first step comes a period after one at rest, whatever came before (not recorded: not the run's).
        self.target.recording = False
        try:
            self._hold_step(listen=False)
        finally:
            self.target.recording = True
        try:
            _, summary = run_into(run.folder, scenario, self.target, self.solver, self.target_name,
                                  progress=self._on_step)
        except Interrupted as exc:
            state, reason = CANCELLED, str(exc)
            summary = run.folder.summary
            self.stopped_by = "interrupted"
        except RunFailed as exc:
            state, reason = FAILED, str(exc)
            summary = run.folder.summary
        finally:
            self.target.in_map = False
            self.run_ = None
            # The run's summary and folder are written after its last step, the robot at rest (0.12 s at load 6):
            # the joint states' next stamp may come after that gap.
            self.target.forgive_stall()
            self._measured_at = math.inf
            shutil.rmtree(run.folder.staging, ignore_errors=True)
            try:
                self.streams.reference_done(wait=True)  # (a run shorter than the making of its reference)
            finally:
                if self.recorder is not None:
                    self.recorder.end()
        if state == SUCCEEDED:
            if run.stop_reason is not None:
                state, reason = CANCELLED, run.stop_reason
            elif not summary["result"]["ok"]:
                state, reason = FAILED, "the path was not tracked: " + "; ".join(summary["result"]["reasons"])
        if state == FAILED:
            self.failed = True
        self._count(state)
        self.publish(force=True, state=state, reason=reason, fsm=State.READY.value,
                     errors=None if summary is None else final_errors(summary),
                     progress=self.status.progress)
        if self.stopped_by is not None:
            raise KeyboardInterrupt(self.stopped_by)

    def observe_step(self, row) -> None:
        """Every control step of a run, as log.csv has it: the streams out, into the bag."""
        self.status.pose = [round(float(v), 4) for v in row.info.chi[:3]]
        self.streams.step(row, self.run_.tracker, self.run_.path.frame_id)

    def _on_step(self, t: float, state: State) -> None:
        """After every control step of a run: hear the topics, say what the run does."""

        run = self.run_
        tr = run.tracker
        self.take_paths()
        tau = tr.reference_time(t)
        duration = tr.ref.duration
        progress = min(1.0, max(0.0, tau / duration)) if duration > 0 else None
        what = STOPPING if (state == State.STOPPING or run.stop_reason is not None) else MOVING
        if state in (State.NOICR, State.READY) and tr.t_start is None:
            what = ACCEPTED
        elif tr.finished:
            what = STOPPING
        self.publish(state=what, fsm=state.value, progress=None if progress is None else round(progress, 3),
                     reason=run.stop_reason or "")

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


def final_errors(summary: dict) -> dict | None:
    """The run's final errors for the status: the pose fed to the controller against the path's final pose
    [m, rad] (and the true pose's on a simulator)."""
    from ..run.log_schema import FINAL_TRUE

    if "final" not in summary:
        return None
    errors = {"e_p": summary["final"]["e_p"], "e_theta": summary["final"]["e_theta"]}
    if FINAL_TRUE in summary:
        errors["e_p_true"], errors["e_theta_true"] = summary[FINAL_TRUE]["e_p"], summary[FINAL_TRUE]["e_theta"]
    return {k: (None if not math.isfinite(v) else float(v)) for k, v in errors.items()}

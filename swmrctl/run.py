"""One tracking run: target, tracker and the run folder (summary.json, log.csv: see log_schema)."""

from __future__ import annotations

import csv
import gc
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import RunFailed
from .interfaces import Bounds, State, Target, WheelCommand
from .kinematics import wrap_angle
from .log_schema import FINAL_TRUE, LIMIT_KEYS, LOG_FILE, MOVING_ENDED_BY, SUMMARY_FILE, TRACKING_TRUE, log_columns
from .tracker import StepInfo, Tracker

VIOLATION_TOLERANCE = 1e-6
FLIP_THRESHOLD = 0.5  # rad in one step
END_WINDOW = 2.0  # s: the summary's end_of_run covers the reference's last seconds and what follows them


@dataclass
class StepRow:
    t: float
    info: StepInfo
    cmd: WheelCommand  # what was sent, after the safety clamp
    raw: WheelCommand  # what the controller asked for
    step_ms: float
    slip: float
    icr_world: np.ndarray | None
    true_pose: np.ndarray | None = None  # (x, y, theta) of the base, when the target knows it


@dataclass
class RunLog:
    rows: list[StepRow] = field(default_factory=list)
    violations: int = 0
    events: list[tuple[float, str]] = field(default_factory=list)
    wall_s: float = float("nan")  # wall time of the whole loop: target, tracker and log, every step
    counters: dict = field(default_factory=dict)  # the target's (Target.counters), into the summary as they are


def clamp_command(cmd: WheelCommand, u: np.ndarray, bounds: Bounds) -> tuple[WheelCommand, bool]:
    """Clip every wheel command to the hardware limits; report whether that changed anything."""
    lo_w, hi_w = bounds.steer_velocity
    lo_v, hi_v = bounds.drive_velocity
    lo_a, hi_a = bounds.drive_acceleration
    rates, drives, a = cmd.steer_rate, cmd.drive_velocity, float(u[0])
    tol = VIOLATION_TOLERANCE
    r, d = rates.tolist(), drives.tolist()  # a handful of numbers: plain floats are quicker than ufuncs
    violated = (min(r) < lo_w - tol or max(r) > hi_w + tol or min(d) < lo_v - tol
                or max(d) > hi_v + tol or a < lo_a - tol or a > hi_a + tol)
    if min(r) < lo_w or max(r) > hi_w:
        rates = np.minimum(np.maximum(rates, lo_w), hi_w)
    else:
        rates = rates.copy()
    if min(d) < lo_v or max(d) > hi_v:
        drives = np.minimum(np.maximum(drives, lo_v), hi_v)
    else:
        drives = drives.copy()
    return WheelCommand(cmd.beta.copy(), rates, drives), bool(violated)


def _icr_world(tracker: Tracker, info: StepInfo, beta: np.ndarray) -> np.ndarray | None:
    if info.state == State.NOICR:
        return None
    if not tracker.has_icr(beta):
        return None
    point = tracker.kinematics.icr_point(tracker.icr_twist(beta))
    if point is None:
        return None
    x, y, th = info.chi[:3]
    c, s = math.cos(th), math.sin(th)
    return np.array([x + c * point[0] - s * point[1], y + s * point[0] + c * point[1]])


def run_loop(
    tracker: Tracker,
    target: Target,
    max_duration: float,
    on_step: Callable[[float, State], None] | None = None,
    realtime: bool = False,
) -> RunLog:
    """Drive the target until the tracker is back at rest. Any failure brings the robot to rest."""
    log = RunLog()
    bounds = tracker.robot.bounds
    period = tracker.period
    beta = None
    true_pose = getattr(target, "true_pose", None)  # a target that knows the truth has this method
    next_step = loop_start = time.perf_counter()  # realtime: when the next step is due
    # The cyclic garbage collector would pause random control steps (the loop makes no cycles).
    gc_was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        while True:
            meas = target.measure()
            truth = None if true_pose is None else true_pose()
            beta = meas.beta
            t0 = time.perf_counter()
            raw, info = tracker.step(meas)
            cmd, violated = clamp_command(raw, info.u, bounds)
            t1 = time.perf_counter()
            target.command(cmd)
            log.violations += int(violated)
            for e in info.events:
                log.events.append((meas.t, e))
            log.rows.append(
                StepRow(meas.t, info, cmd, raw, (t1 - t0) * 1e3, getattr(target, "slip", float("nan")),
                        _icr_world(tracker, info, cmd.beta), truth)
            )
            if on_step is not None:
                on_step(meas.t, info.state)
            if tracker.finished:
                log.wall_s = time.perf_counter() - loop_start
                return log
            if meas.t > max_duration:
                raise RunFailed(f"the robot did not come to rest within {max_duration:.0f} s")
            if realtime:
                # Keep the steps on the period's grid: a step that sleeps `period` after its own work
                # runs slow, and a robot would then travel further per step than the tracker integrates.
                now = time.perf_counter()
                next_step = max(next_step + period, now - period)
                time.sleep(max(0.0, next_step - now))
    except BaseException as exc:
        if beta is not None:
            target.bring_to_rest(beta)
        if isinstance(exc, RunFailed):
            raise
        if isinstance(exc, KeyboardInterrupt):
            raise RunFailed("interrupted; the robot was brought to rest") from exc
        raise RunFailed(f"{type(exc).__name__} during the run: {exc}; the robot was brought to rest") from exc
    finally:
        log.counters = target.counters()
        if gc_was_enabled:
            gc.enable()


def _percentile(values, q) -> float:
    values = [v for v in values if np.isfinite(v)]
    return float(np.percentile(values, q)) if values else float("nan")


def _end_of_run(rows: list[StepRow], tracker: Tracker) -> dict:
    """The largest commands from END_WINDOW before the reference's end on (what paper Fig. 7 shows grow
    when Stopping is removed): null when the reference never started."""
    end = {"window_s": END_WINDOW, "steer_velocity_max_abs": None, "drive_velocity_max_abs": None}
    if tracker.t_start is None:
        return end
    since = tracker.t_start + tracker.ref.duration - END_WINDOW
    last = [r for r in rows if r.t >= since]
    if last:
        end["steer_velocity_max_abs"] = max(float(np.max(np.abs(r.raw.steer_rate))) for r in last)
        end["drive_velocity_max_abs"] = max(float(np.max(np.abs(r.raw.drive_velocity))) for r in last)
    return end


def summarize(log: RunLog, tracker: Tracker, meta: dict) -> dict:
    rows = log.rows
    states: list[str] = []
    for r in rows:
        if not states or states[-1] != r.info.state.value:
            states.append(r.info.state.value)
    moving = [r for r in rows if r.info.state == State.MOVING]
    final = tracker.ref.final_pose()
    flips = 0  # a wheel told to be, at the end of a period, far from where it was told to be a period before
    period = tracker.period
    for prev, cur in zip(rows, rows[1:]):
        flips += int(np.sum(np.abs(cur.raw.beta + period * cur.raw.steer_rate
                                   - prev.raw.beta - period * prev.raw.steer_rate) > FLIP_THRESHOLD))
    bounds = tracker.robot.bounds
    tracking, final_error = _errors([r.info.chi for r in moving], moving, rows[-1].info.chi, final)
    truth = {}
    if rows[-1].true_pose is not None:
        truth[TRACKING_TRUE], truth[FINAL_TRUE] = _errors([r.true_pose for r in moving], moving,
                                                          rows[-1].true_pose, final)
    duration = rows[-1].t - rows[0].t + tracker.period
    return {
        **meta,
        "rate_hz": tracker.robot.control.rate_hz,
        "steps": len(rows),
        "duration_s": duration,
        "fsm_states": states,
        MOVING_ENDED_BY: tracker.moving_ended_by,
        "tracking": tracking,
        "final": final_error,
        **truth,
        "bounds": {
            "drive_velocity_max_abs": max(float(np.max(np.abs(r.raw.drive_velocity))) for r in rows),
            "steer_velocity_max_abs": max(float(np.max(np.abs(r.raw.steer_rate))) for r in rows),
            "drive_acceleration_max_abs": max(abs(float(r.info.u[0])) for r in rows),
            "violations": log.violations,
        },
        "singularity": {
            "min_joint_speed": min((float(np.min(np.abs(r.info.joint_speed))) for r in moving), default=float("nan")),
            "steering_flips": flips,
        },
        "timing_ms": {
            "step_p50": _percentile([r.step_ms for r in rows], 50),
            "step_p99": _percentile([r.step_ms for r in rows], 99),
            "step_max": max(r.step_ms for r in rows),
            "stg_p50": _percentile([r.info.stg_ms for r in moving], 50),
            "linearise_p50": _percentile([r.info.linearise_ms for r in moving], 50),
            "solve_p50": _percentile([r.info.solve_ms for r in moving], 50),
            "solve_p99": _percentile([r.info.solve_ms for r in moving], 99),
            "rest_p50": _percentile([r.step_ms - r.info.stg_ms - r.info.linearise_ms - r.info.solve_ms for r in moving], 50),
        },
        "end_of_run": _end_of_run(rows, tracker),
        "timing": {"loop_wall_s": log.wall_s, "realtime_factor": duration / log.wall_s},
        "solver_failures": tracker.nmpc_failures,
        "fallback_steps": tracker.fallback_steps,
        "slack_steps": sum(1 for r in moving if r.info.slack > VIOLATION_TOLERANCE),
        "slip_max": max((r.slip for r in rows if np.isfinite(r.slip)), default=float("nan")),
        "geometry": {
            "wheels": tracker.kinematics.positions.tolist(),
            "caster_offset": tracker.kinematics.d,
            "wheel_radius": tracker.robot.wheel_radius,
        },
        "limits": {key: list(getattr(bounds, key)) for key in LIMIT_KEYS},
        "events": [{"t": round(t, 6), "event": e} for t, e in log.events],
        **log.counters,
    }


def _errors(poses: list[np.ndarray], moving: list[StepRow], last: np.ndarray, final: np.ndarray) -> tuple[dict, dict]:
    """Table II's errors of `poses` (one per Moving row) against the reference, and of `last` against `final`."""
    e_p = [float(np.hypot(*(p[:2] - r.info.ref_pose[:2]))) for p, r in zip(poses, moving)]
    e_th = [abs(float(wrap_angle(p[2] - r.info.ref_pose[2]))) for p, r in zip(poses, moving)]
    mean = lambda v: float(np.mean(v)) if v else float("nan")  # noqa: E731
    tracking = {"e_p_avg": mean(e_p), "e_p_max": max(e_p, default=float("nan")),
                "e_theta_avg": mean(e_th), "e_theta_max": max(e_th, default=float("nan"))}
    return tracking, {"e_p": float(np.hypot(*(last[:2] - final[:2]))), "e_theta": abs(float(wrap_angle(last[2] - final[2])))}


def _cell(v) -> str:
    if v is None:
        return ""
    v = float(v)
    return "" if not math.isfinite(v) else repr(round(v, 9))


def write_log(path: Path, log: RunLog, n: int) -> None:
    truth = bool(log.rows) and log.rows[-1].true_pose is not None
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(log_columns(n, true_pose=truth))
        for r in log.rows:
            i = r.info
            icr = r.icr_world
            e_p = float(np.hypot(*(i.chi[:2] - i.ref_pose[:2])))
            e_th = abs(float(wrap_angle(i.chi[2] - i.ref_pose[2])))
            w.writerow(
                [_cell(r.t), i.state.value, *map(_cell, i.chi[:3]), *map(_cell, i.ref_pose), _cell(i.chi[4]),
                 _cell(i.chi[5]), *map(_cell, i.u), *map(_cell, r.cmd.beta), *map(_cell, r.cmd.steer_rate),
                 *map(_cell, r.cmd.drive_velocity), _cell(r.step_ms), _cell(i.solve_ms), _cell(i.kappa),
                 _cell(None if icr is None else icr[0]), _cell(None if icr is None else icr[1]), _cell(r.slip),
                 _cell(i.slack), _cell(i.stg_ms), _cell(i.linearise_ms), _cell(e_p), _cell(e_th)]
                + ([*map(_cell, r.true_pose)] if truth else [])
            )


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_run_folder(out: Path, log: RunLog, summary: dict, robot_file: Path, trajectory_file: Path, n: int,
                     extra_files: dict[str, Path] | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(robot_file, out / "robot.yaml")
    shutil.copyfile(trajectory_file, out / "trajectory.yaml")
    for name, src in (extra_files or {}).items():
        shutil.copyfile(src, out / name)
    summary = {**summary, "robot_file": "robot.yaml", "trajectory_file": "trajectory.yaml"}
    (out / SUMMARY_FILE).write_text(json.dumps(_json_safe(summary), indent=2) + "\n")
    write_log(out / LOG_FILE, log, n)


def new_run_dir(root: Path, robot: str, trajectory: str, solver: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = root / f"{stamp}-{robot}-{trajectory}-{solver}"
    path, k = base, 1
    while path.exists():
        k += 1
        path = Path(f"{base}-{k}")
    return path


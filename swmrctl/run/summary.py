"""summary.json of a run (docs/files.md, "Run folder"), made of its StepRecord, and its result: whether the run
tracked the trajectory, and if not, why (the command line exits 1 then)."""

from __future__ import annotations

import math

import numpy as np

from ..interfaces import State
from ..kinematics import pose_errors
from ..tracker import Tracker
from .log_schema import FINAL_TRUE, LIMIT_KEYS, MOVING_ENDED_BY, TRACKING_TRUE
from .loop import RunLog
from .steps import END_WINDOW, FLIP_THRESHOLD, LATE_FACTOR

PERSISTENTLY_LATE = 0.05  # of the steps: more late ones than this, and the run says its steps miss the period


def _finite_or_nan(value: float) -> float:
    return value if math.isfinite(value) else float("nan")


def _end_of_run(tally, tracker: Tracker) -> dict:
    """The largest commands from END_WINDOW before the reference's end to the first rest (what paper Fig. 7 shows
    grow when Stopping is removed; a final approach's steering at rest is not the end of tracking): null when
    the reference never started."""
    end = {"window_s": END_WINDOW, "steer_velocity_max_abs": None, "drive_velocity_max_abs": None}
    if tracker.t_start is not None and tally.end_maxes is not None:
        end["steer_velocity_max_abs"] = tally.end_maxes["steer_max"]
        end["drive_velocity_max_abs"] = tally.end_maxes["drive_max"]
    return end


def _late_steps(tally) -> dict:
    """The steps that came more than LATE_FACTOR periods after the one before (the measurements' times): how many,
    their fraction of the run, and whether that is persistent (more than PERSISTENTLY_LATE of the steps)."""
    fraction = tally.late / max(1, tally.count - 1)
    return {"count": tally.late, "fraction": fraction, "after_periods": LATE_FACTOR,
            "persistent": fraction > PERSISTENTLY_LATE}


def _errors(tally, suffix: str, final: np.ndarray) -> tuple[dict, dict]:
    """Table II's errors of the pose (`suffix` "": the one fed to the controller, "_true": the true one) over the
    Moving steps against the reference, and of the last step's against `final`."""
    n = tally.moving
    mean = lambda name: tally.error_sums[name + suffix] / n if n else float("nan")  # noqa: E731
    largest = lambda name: tally.error_maxes[name + suffix] if n else float("nan")  # noqa: E731
    tracking = {"e_p_avg": mean("e_p"), "e_p_max": largest("e_p"), "e_theta_avg": mean("e_theta"),
                "e_theta_max": largest("e_theta")}
    last = np.array([tally.last_value(name + suffix) for name in ("x", "y", "theta")])
    e_p_final, e_th_final = pose_errors(last, final)
    return tracking, {"e_p": e_p_final, "e_theta": e_th_final}


def _first_rest(tracker: Tracker, final: np.ndarray) -> dict | None:
    """The error of the pose fed back where the first Stopping came to rest (before any final approach), None
    when none did."""
    if not tracker.rests:
        return None
    e_p, e_theta = pose_errors(tracker.rests[0][1], final)
    return {"e_p": e_p, "e_theta": e_theta}


def summarize(log: RunLog, tracker: Tracker, meta: dict) -> dict:
    """The summary of the steps in `log`, with its `result` (of a run that failed before its first step: the
    names, the counters and the result only)."""
    if not len(log.steps):
        summary = {**meta, "rate_hz": tracker.robot.control.rate_hz, "steps": 0, "fsm_states": [],
                   MOVING_ENDED_BY: None, "fault": None, "events": [], **log.counters}
        summary["result"] = result(summary, tracker, log)
        return summary
    tally = log.steps.tally()
    final = tracker.ref.final_pose()
    bounds = tracker.robot.bounds
    tracking, final_error = _errors(tally, "", final)
    truth = {}
    if math.isfinite(tally.last_value("x_true")):
        truth[TRACKING_TRUE], truth[FINAL_TRUE] = _errors(tally, "_true", final)
    duration = float(tally.t_last - tally.t_first + tracker.period)
    phases = tally.phase_ms
    summary = {
        **meta,
        "rate_hz": tracker.robot.control.rate_hz,
        "steps": tally.count,
        "duration_s": duration,
        "fsm_states": [state.value for state in tally.states],
        MOVING_ENDED_BY: tracker.moving_ended_by,
        "fault": tracker.fault,
        "tracking": tracking,
        "final": final_error,
        "final_approaches": tracker.approaches,
        "first_rest": _first_rest(tracker, final),
        **truth,
        "bounds": {
            "drive_velocity_max_abs": _finite_or_nan(tally.maxes["drive_max"]),
            "steer_velocity_max_abs": _finite_or_nan(tally.maxes["steer_max"]),
            "drive_acceleration_max_abs": _finite_or_nan(tally.maxes["accel"]),
            "violations": int(tally.sums["violated"]),
        },
        "singularity": {
            "min_joint_speed": tally.joint_speed if tally.moving else float("nan"),
            "steering_flips": int(tally.sums["flips"]),
            "sign_epsilon": tracker.robot.nmpc.sign_epsilon,
        },
        "timing_ms": {
            "step_p50": tally.step_ms.percentile(50),
            "step_p99": tally.step_ms.percentile(99),
            "step_max": _finite_or_nan(tally.maxes_step_ms),
            "stg_p50": phases["stg_ms"].percentile(50),
            "linearise_p50": phases["linearise_ms"].percentile(50),
            "solve_p50": phases["solve_ms"].percentile(50),
            "solve_p99": phases["solve_ms"].percentile(99),
            "rest_p50": tally.rest_ms.percentile(50),
        },
        "late_steps": _late_steps(tally),
        "end_of_run": _end_of_run(tally, tracker),
        "timing": {"loop_wall_s": log.wall_s, "realtime_factor": duration / log.wall_s,
                   "deadline_misses": tally.deadline_misses},
        "solver_failures": int(tally.sums["failures"]),
        "fallback_steps": int(tally.sums["fallbacks"]),
        "slack_steps": int(tally.slack_steps),
        "slip_max": _finite_or_nan(tally.slip),
        "geometry": {
            "wheels": tracker.kinematics.positions.tolist(),
            "caster_offset": tracker.kinematics.d,
            "wheel_radius": tracker.robot.wheel_radius,
        },
        "limits": {key: list(getattr(bounds, key)) for key in LIMIT_KEYS},
        "events": [{"t": round(t, 6), "event": e} for t, e in log.events],
        **log.counters,
    }
    summary["singularity"]["near"] = near_singularity(summary)
    summary["result"] = result(summary, tracker, log)
    return summary


def near_singularity(summary: dict) -> bool:
    """Whether the run passed near a singularity: a joint slower than sign_epsilon in Moving, or steps that needed
    the slack of the NMPC's softened constraints."""
    sg = summary["singularity"]
    return bool(sg["min_joint_speed"] < sg["sign_epsilon"] or summary["slack_steps"] > 0)


def never_tracked(summary: dict) -> str | None:
    """Why the run failed when Moving ended at its first step for want of any plan (the NMPC failed from the
    start: the paper's run without Starting), else None."""
    from ..tracker.fsm import NO_PLAN, NO_PLAN_SAFETY_STOP

    if summary.get("moving_ended_by") not in (NO_PLAN, NO_PLAN_SAFETY_STOP) or "Moving" in summary["fsm_states"]:
        return None  # Moving commanded the wheels at least once
    failed = next((e["event"] for e in summary["events"] if e["event"].startswith("solver failed")), "no solution")
    why = "the NMPC had no plan at Moving's first step"
    if "starting" in summary.get("without", ()):
        why += " (without Starting its initial state has v_1S = 0, where the decoupling matrix H is singular)"
    return f"{why}: {failed}; the base was brought to rest without tracking"


def result(summary: dict, tracker: Tracker, log: RunLog) -> dict:
    """{"ok": whether the run tracked the trajectory, "reasons": why not, each a sentence, "completed": whether
    it ran to its end (not cut short, its log whole)}. A run fails when it
    ended early (log.failure: a watchdog, an interrupt, an error), when its log could not be written in full,
    when the NMPC never had a plan or its plan ran out, when it ended farther from the final pose than
    control.goal_distance / goal_angle (the pose fed to the controller; and, on a target that knows it, sim or
    mujoco, the true pose: on a robot it is not known), when a wheel flipped, or when a command had to be clamped
    to the limits."""
    from ..tracker.fsm import NO_PLAN, NO_PLAN_SAFETY_STOP

    ctl = tracker.ctl
    reasons = [why for why in (log.failure, log.log_failure) if why]
    if not summary["steps"]:
        return {"ok": False, "reasons": reasons or ["no control step was run"], "completed": False}
    fault = summary.get("fault")
    if fault and fault not in reasons and summary[MOVING_ENDED_BY] not in (NO_PLAN, NO_PLAN_SAFETY_STOP):
        reasons.append(f"a fault: {fault}; the wheels were brought to rest from their measured speeds")
    tracked = never_tracked(summary)
    if tracked:
        reasons.append(tracked)
    elif summary[MOVING_ENDED_BY] in (NO_PLAN, NO_PLAN_SAFETY_STOP):
        reasons.append(f"the NMPC's plan ran out after {summary['solver_failures']} solver failures (Moving ended by "
                       f"{summary[MOVING_ENDED_BY]}): the base was stopped before the end of the trajectory")
    final = summary["final"]
    off = final["e_p"] > ctl.goal_distance or final["e_theta"] > ctl.goal_angle
    if final["e_p"] > ctl.goal_distance:
        reasons.append(f"it ended {final['e_p']:.3f} m from the final pose (more than control.goal_distance "
                       f"{ctl.goal_distance:g} m)")
    if final["e_theta"] > ctl.goal_angle:
        reasons.append(f"it ended {final['e_theta']:.3f} rad off the final heading (more than control.goal_angle "
                       f"{ctl.goal_angle:g} rad)")
    truth = summary.get(FINAL_TRUE)
    if truth is not None and not off and (truth["e_p"] > ctl.goal_distance or truth["e_theta"] > ctl.goal_angle):
        slip = summary.get("slip_max")
        reasons.append(f"its true pose ended {truth['e_p']:.3f} m / {truth['e_theta']:.3f} rad from the final pose "
                       f"(more than control.goal_distance / goal_angle), where the pose fed back said "
                       f"{final['e_p']:.3f} m / {final['e_theta']:.3f} rad" +
                       (f": the wheels slipped (up to {slip:.2f} m/s)" if slip is not None and slip > 0.01 else ""))
    flips = summary["singularity"]["steering_flips"]
    if flips:
        reasons.append(f"{flips} steering flip{'s' if flips > 1 else ''} (a wheel commanded more than "
                       f"{FLIP_THRESHOLD:g} rad from where the previous command put it)")
    tracking = summary["tracking"]
    if ctl.track_distance is not None and tracking["e_p_max"] > ctl.track_distance:
        reasons.append(f"its tracking error in Moving reached {tracking['e_p_max']:.3f} m (more than "
                       f"control.track_distance {ctl.track_distance:g} m)")
    if ctl.track_angle is not None and tracking["e_theta_max"] > ctl.track_angle:
        reasons.append(f"its heading error in Moving reached {tracking['e_theta_max']:.3f} rad (more than "
                       f"control.track_angle {ctl.track_angle:g} rad)")
    violations = summary["bounds"]["violations"]
    if violations:
        reasons.append(f"{violations} command{'s' if violations > 1 else ''} beyond the wheel limits (clamped)")
    return {"ok": not reasons, "reasons": reasons, "completed": not (log.failure or log.log_failure)}

"""What a worker does with one run's specification: the code of `swmrctl track` (scenario.build_scenario,
make_target, run_into), into a folder of its own, and one row of results.

A worker process keeps the Controller it built for a robot file and solver (overrides included: they are in
the file's text) and reuses it for every later run of that kind; compiled code comes from the compiled-function
cache. The run folder is written in a temporary folder on the worker and its files are returned with the row,
so that a worker on another machine needs no shared file system.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import socket
import tempfile
import time
import traceback
from pathlib import Path

from .plan import RunSpec

_CONTROLLERS: dict[tuple[str, str], object] = {}  # (hash of the robot file's text, solver) -> Controller
CACHE_SIZE = 16  # controllers kept per worker process (each holds compiled functions and a solver)

# (pattern of a reason of run_summary.result, the class it names); the first that matches
FAILURE_CLASSES = (
    (r"steering flip", "flip"),
    (r"beyond the wheel limits", "violation"),
    (r"NMPC had no plan", "no plan"),
    (r"plan ran out", "plan ran out"),
    (r"its true pose ended", "true pose off the goal"),
    (r"from the final pose \(more than control\.goal_distance", "final pose off the goal"),
    (r"off the final heading", "final heading off the goal"),
    (r"did not come to rest", "never came to rest"),
    (r"did not settle on the start configuration", "start configuration not reached"),
    (r"watchdog|stalled|overrun", "watchdog"),
    (r"interrupt", "interrupted"),
)


def failure_class(reason: str) -> str:
    """The named class of one reason a run did not track its trajectory."""
    for pattern, name in FAILURE_CLASSES:
        if re.search(pattern, reason, re.IGNORECASE):
            return name
    words = re.sub(r"[^a-zA-Z ]", " ", reason).split()
    return " ".join(words[:5]).lower() or "unnamed"


def _controller(robot, solver: str, robot_text: str):
    from ..controller import Controller

    key = (hashlib.sha256(robot_text.encode()).hexdigest(), solver)
    parts = _CONTROLLERS.get(key)
    if parts is None:
        if len(_CONTROLLERS) >= CACHE_SIZE:
            _CONTROLLERS.pop(next(iter(_CONTROLLERS)))
        parts = _CONTROLLERS[key] = Controller(robot, solver)
    return parts


def _options(spec: RunSpec):
    """The target's options (hw.targets) of the run's condition and seed, checked as `swmrctl track`'s are; on mujoco
    the lags are not applied (its servos have their own dynamics), as `swmrctl track --target mujoco` refuses them."""
    from hw import targets

    from .spec import CONDITION_KEYS

    values = {key: value for key, value in spec.condition.items() if key in CONDITION_KEYS}
    if spec.axes["target"] == "mujoco":
        values = {key: value for key, value in values.items() if key not in ("steer_lag", "drive_lag")}
    return targets.target_options(spec.axes["target"], {**values, "seed": int(spec.axes["seed"])})


def _row(spec: RunSpec, summary: dict | None) -> dict:
    row = {"run_id": spec.run_id, **spec.axes, "feasible": spec.feasible, "duration_ref": spec.duration}
    if summary is None:
        return row
    result = summary.get("result", {})
    reasons = result.get("reasons", [])
    get = lambda section, key: (summary.get(section) or {}).get(key)  # noqa: E731
    row.update({
        "ok": bool(result.get("ok")),
        "reasons": "; ".join(reasons),
        "failure_class": failure_class(reasons[0]) if reasons else "",
        "failure_classes": ";".join(dict.fromkeys(failure_class(r) for r in reasons)),
        "final_e_p": get("final", "e_p"), "final_e_theta": get("final", "e_theta"),
        "final_true_e_p": get("final_true", "e_p"), "final_true_e_theta": get("final_true", "e_theta"),
        "e_p_avg": get("tracking", "e_p_avg"), "e_p_max": get("tracking", "e_p_max"),
        "e_theta_avg": get("tracking", "e_theta_avg"), "e_theta_max": get("tracking", "e_theta_max"),
        "e_p_avg_true": get("tracking_true", "e_p_avg"), "e_theta_avg_true": get("tracking_true", "e_theta_avg"),
        "violations": get("bounds", "violations"), "flips": get("singularity", "steering_flips"),
        "min_joint_speed": get("singularity", "min_joint_speed"), "slip_max": summary.get("slip_max"),
        "final_approaches": summary.get("final_approaches"), "moving_ended_by": summary.get("moving_ended_by"),
        "solver_failures": summary.get("solver_failures"),
        "step_p50_ms": get("timing_ms", "step_p50"), "step_p99_ms": get("timing_ms", "step_p99"),
        "realtime_factor": get("timing", "realtime_factor"), "loop_wall_s": get("timing", "loop_wall_s"),
        "duration_s": summary.get("duration_s"),
    })
    return row


START_TOPIC = "swmrctl-run-start"  # a worker's event: the run's loop starts (its build is done)


def _started(spec: RunSpec) -> None:
    """Tell the client that the run's loop starts now: its --run-timeout counts from here, not from the build of
    its controller (which may take minutes for a new robot on a busy machine)."""
    try:
        from distributed import get_worker

        get_worker().log_event(START_TOPIC, {"run_id": spec.run_id})
    except (ImportError, ValueError):  # not on a Dask worker
        pass


def run_task(spec: RunSpec, into: Path | None = None) -> dict:
    """Run one sweep run; returns {"row": ..., "files": {name: bytes}, "failure": why the run loop failed, or ""}:
    the run folder's files to keep, or none when `into` names the folder to write it in (in this process). A run
    that raises is a row with its `error` (the traceback's last line and where); an interrupted one (Ctrl-C) raises
    Interrupted, its folder written."""
    from ..scenario import build_scenario, check_controller, make_target, run_into
    from ..errors import Interrupted, RunFailed
    from ..run.log_schema import LOG_FILE, SUMMARY_FILE
    from ..run.folder import RunFolder

    started = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    tmp = Path(tempfile.mkdtemp(prefix="swmrctl-sweep-"))
    summary, error, files, failure = None, "", {}, ""
    try:
        robot_file = tmp / "robot.yaml"
        robot_file.write_text(spec.robot_text, encoding="utf-8")
        trajectory_file = tmp / Path(spec.trajectory_file).name
        trajectory_file.write_text(spec.trajectory_text, encoding="utf-8")
        for name, text in spec.files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        a = spec.axes
        check_controller(a["controller"], spec.without)
        from ..config import load_robot

        parts = _controller(load_robot(robot_file), a["solver"], spec.robot_text)
        scenario = build_scenario(robot_file, trajectory_file, a["solver"], controller=a["controller"],
                                  without=spec.without, parts=parts)
        options = _options(spec)
        folder = RunFolder(into or tmp / "run", replace=into is not None)
        folder.check()
        target = make_target(a["target"], scenario, options)
        _started(spec)
        try:
            run_into(folder, scenario, target, a["solver"], a["target"])
        except Interrupted:
            raise
        except RunFailed as exc:
            failure = str(exc)  # the folder is written, marked failed: its summary says why
        finally:
            target.close()
        import json

        summary = json.loads((folder.path / SUMMARY_FILE).read_text(encoding="utf-8"))
        keep_log = spec.logs == "all" or (spec.logs == "failed" and not summary.get("result", {}).get("ok"))
        for path in folder.path.iterdir() if into is None else ():
            if path.is_file() and (path.name != LOG_FILE or keep_log):
                files[path.name] = path.read_bytes()
        if into is not None and not keep_log:
            (folder.path / LOG_FILE).unlink(missing_ok=True)
    except Interrupted:
        raise
    except Exception as exc:  # a run that raises is a row, the sweep goes on
        frames = traceback.extract_tb(exc.__traceback__)
        where = f" at {Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else ""
        error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}{where}"
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    row = _row(spec, summary)
    row.update({"error": error, "worker": worker, "wall_s": time.perf_counter() - started})
    return {"row": row, "files": files, "failure": failure}

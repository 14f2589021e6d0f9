"""What `swmrctl serve` does: check the options, connect to the robot as `track` does, serve (server.py) until a
stop signal, bring the robot to rest. Raises BadInput (exit 2: nothing moved) or RunFailed (exit 1: a path
failed, or the robot did); returns normally (exit 0) when nothing failed."""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from ..errors import BadInput, RunFailed

if TYPE_CHECKING:
    from hw.mujoco_sim import MujocoOptions
    from hw.ros_options import RosOptions
    from hw.sim import SimOptions


@dataclass(frozen=True, kw_only=True)
class ServeOptions:
    robot: str
    solver: str
    target: str
    out: Path
    strict: bool = False
    record: bool = False
    quiet: bool = False
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # sim, mujoco: where the robot stands; else its odometry
    controller: str = "nmpc"


def _domain_id(ros: RosOptions) -> RosOptions:
    if ros.domain_id is not None:
        if not 0 <= ros.domain_id <= 232:
            raise BadInput(f"--domain-id must be in 0..232, got {ros.domain_id}")
        return ros
    env = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if env and not env.isdigit():
        raise BadInput(f"ROS_DOMAIN_ID must be a whole number, got '{env}'")
    return replace(ros, domain_id=int(env) if env else 0)


def serve_command(opts: ServeOptions, *, sim: SimOptions, ros: RosOptions, mujoco: MujocoOptions | None) -> None:
    import importlib.util

    import solvers

    from .. import app
    from ..config import ConfigError, load_robot, ros_name_problem
    from ..controller import Controller
    from ..interfaces import TargetUnavailable

    if opts.target not in app.TARGETS:
        raise BadInput(f"unknown target '{opts.target}'; choose one of: {', '.join(app.TARGETS)}")
    app.check_controller(opts.controller)
    if ros.dry_run:
        raise BadInput("--dry-run applies to `swmrctl track`: serve drives the robot")
    if ros.namespace is not None and ros_name_problem(ros.namespace, namespace=True):
        raise BadInput(f"--namespace {ros_name_problem(ros.namespace, namespace=True)}")
    if not all(np.isfinite(opts.start_pose)):
        raise BadInput(f"--start-pose must be three finite numbers, got {opts.start_pose}")
    for field_name, flag in app._SIM_FLAGS.items():
        value = getattr(sim, field_name)
        if not np.isfinite(value) or value < 0:
            raise BadInput(f"{flag} must be a finite number >= 0, got {value}")
    mujoco = app._checked_mujoco_options(opts.target, sim, mujoco)
    ros = _domain_id(ros)
    if importlib.util.find_spec("cyclonedds") is None:
        raise BadInput("swmrctl serve hears its paths over ROS 2 (DDS): it needs the package cyclonedds; "
                       "install it with: pip install 'swmrctl[mpo700]'")
    if opts.record and importlib.util.find_spec("rosbags") is None:
        raise BadInput("--record writes rosbag2 files with the package rosbags; install it with: "
                       "pip install 'swmrctl[record]'")
    out = Path(opts.out)
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out} is a file, not a folder: give a folder for the runs")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"--out {out} cannot be made: {exc.strerror or exc}") from None
    try:
        robot = load_robot(opts.robot)
        controller = Controller(robot, opts.solver)
    except (ConfigError, solvers.BackendUnavailable) as exc:
        raise BadInput(str(exc)) from exc

    from hw.odometry_out import OdometryOut
    from hw.ros_streams import ServeBus

    from .server import Server
    from .target import SIM_EPOCH, ServedTarget, Settings

    settings = Settings.of(robot, ros.namespace)
    pose = np.array(opts.start_pose, float)
    simulated = opts.target in ("sim", "mujoco")
    stamp = (lambda t: SIM_EPOCH + t) if simulated else (lambda t: time.time())
    tf_topic = settings.odometry.tf_topic if settings.pose_source == "tf" else None
    # What make_target reads of a scenario: the robot, where it stands, its wheels (at zero on a simulator).
    where = SimpleNamespace(robot=robot, start_pose=pose, start_beta=np.zeros(robot.n),
                            reference=SimpleNamespace(start_pose=lambda: pose))
    try:
        target = app.make_target(opts.target, where, sim=sim, mujoco=mujoco, ros=ros)
    except TargetUnavailable as exc:
        raise (BadInput if exc.bad_input else RunFailed)(str(exc)) from exc
    # On a ROS target, the target's own DDS participant (one per process); on a simulator, one of its own.
    bus = ServeBus(ros.domain_id, settings.namespace, settings.serve.topics, tf_topic=tf_topic,
                   map_frame=settings.map_frame, odom_frame=settings.odometry.odom_frame,
                   participant=getattr(target, "_participant", None))
    signals = None
    if simulated:
        from hw.stop_requests import StopSignals

        signals = StopSignals()  # a ROS target has its own, from before it connected
        signals.install()
    odometry_out = None
    if simulated and settings.odometry.publish:
        odometry_out = OdometryOut(bus.participant, settings.odometry, settings.namespace)
    recorder = None
    if opts.record:
        from ..bag import Recorder

        recorder = Recorder.for_target(robot, target, opts.target, settings)
    served = ServedTarget(target, bus, odometry_out=odometry_out, stamp=stamp, tf_timeout=settings.tf_timeout,
                          recorder=recorder)
    say = None if opts.quiet else _say
    server = Server(robot=robot, controller=controller, target=served, target_name=opts.target, bus=bus,
                    settings=settings, out=out, solver=opts.solver, strict=opts.strict, recorder=recorder,
                    moving=opts.controller, on_status=say, stamp=stamp)
    try:
        ok = server.run()
    finally:
        server.close()
        served.close()
        bus.close()
        if signals is not None:
            signals.restore()
    counts = server.status.paths
    if not opts.quiet:
        stalls = f"; {server.stalls_at_rest} stalls of the loop at rest" if server.stalls_at_rest else ""
        print(f"serve ended: {', '.join(f'{v} {k}' for k, v in counts.items())}{stalls}", file=sys.stderr)
    if server.fault is not None:
        raise RunFailed(f"{server.fault}; the robot was brought to rest")
    if not ok:
        raise RunFailed(f"{counts['failed']} path(s) failed (their run folders under {out} say why); the robot is "
                        "at rest")


_last: dict = {}


def _say(status: dict) -> None:
    """A line on stderr for every change of the status's state or reason."""
    key = (status["state"], status["reason"], status["fsm"])
    if _last.get("key") == key:
        return
    _last["key"] = key
    extra = f" [{status['fsm']}]" if status["fsm"] else ""
    reason = f": {status['reason']}" if status["reason"] else ""
    print(f"serve: {status['state']}{extra}{reason}", file=sys.stderr, flush=True)

"""What `swmrctl serve` does: check the options, connect to the robot as `track` does, serve (server.py) until a
stop signal, bring the robot to rest. Raises BadInput (exit 2: nothing moved) or RunFailed (exit 1: a path
failed, or the robot did); returns normally (exit 0) when nothing failed."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from ..errors import BadInput, RunFailed

if TYPE_CHECKING:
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


def serve_command(opts: ServeOptions, *, sim: SimOptions, ros: RosOptions) -> None:
    import importlib.util

    import solvers

    from .. import scenario
    from ..config import ConfigError, load_robot
    from ..controller import Controller
    from ..interfaces import TargetOptionError, TargetUnavailable, install_hint

    from hw import targets

    try:
        info = targets.get(opts.target)
    except LookupError as exc:
        raise BadInput(str(exc)) from None
    scenario.check_controller(opts.controller)
    if not all(np.isfinite(opts.start_pose)):
        raise BadInput(f"--start-pose must be three finite numbers, got {opts.start_pose}")
    # serve's --namespace and --domain-id name its own topics on every target; a ROS target's, the robot's too
    try:
        ros = ros.checked()
        values = {"steer_lag": sim.steer_lag, "drive_lag": sim.drive_lag, "latency": sim.latency_steps,
                  "noise_position": sim.noise_position, "noise_heading": sim.noise_heading, "seed": sim.seed}
        if info.ros:
            values.update(namespace=ros.namespace, domain_id=ros.domain_id)
        options = targets.target_options(opts.target, values)
    except TargetOptionError as exc:
        flag = {"namespace": "--namespace", "domain_id": "--domain-id"}.get(exc.field)
        raise BadInput(f"{flag} {exc.problem}" if flag else exc.problem) from None
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    if importlib.util.find_spec("cyclonedds") is None:
        raise BadInput("swmrctl serve hears its paths over ROS 2 (DDS): it needs the package cyclonedds; "
                       f"install it with: {install_hint('mpo700')}")
    if opts.record and importlib.util.find_spec("rosbags") is None:
        raise BadInput("--record writes rosbag2 files with the package rosbags; install it with: "
                       f"{install_hint('record')}")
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
    simulated = not info.ros
    stamp = (lambda t: SIM_EPOCH + t) if simulated else (lambda t: time.time())
    tf_topic = settings.odometry.tf_topic if settings.pose_source == "tf" else None
    # What make_target reads of a scenario: the robot, where it stands, its wheels (at zero on a simulator).
    where = SimpleNamespace(robot=robot, start_pose=pose, start_beta=np.zeros(robot.n),
                            reference=SimpleNamespace(start_pose=lambda: pose))
    try:
        target = scenario.make_target(opts.target, where, options)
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

"""Target `mujoco`: the robot file's physics model (hw/mjcf.py) stepped by MuJoCo between control commands.

Each control period the command's steering and driving are handed to the servos and the physics runs for one
period (10 steps at 75 Hz). The controller sees what it would see on the robot: joint states, read at the
control rate, with steering angles from the steering joints and driving velocities as encoder differences of
the drive joints over the period, turned into a pose by the same wheel odometry as on the MPO-700
(`swmrctl.estimation.WheelOdometry`). The true pose of the base is kept beside it (`true_pose`) for the log.

Servos:
- steering, `rate` (default): a position servo whose target moves at the commanded rate from the commanded
  angle, with velocity feed-forward; `position`: one target per period, the angle the wheel is to reach at
  its end, as the MPO-700's driver receives it (the servo then lags behind a moving target);
- driving: a velocity servo with a clamped integral term, torque limited.

Options beyond the physics: measurement noise on the joint states and on the odometry pose, a command latency
of whole periods, the contact's friction and torsional friction, a payload, and feeding back the true pose
instead of odometry.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from swmrctl.estimation import WheelOdometry
from swmrctl.interfaces import Measurement, Target, TargetOptionError, TargetUnavailable, WheelCommand, install_hint
from swmrctl.kinematics import WheelKinematics

from .sim import check_latency_and_seed, check_non_negative

from .mjcf import Physics, build_mjcf, start_qpos

STEERING_MODES = ("rate", "position")
POSE_SOURCES = ("odometry", "true")
MAX_PAYLOAD = 10_000.0  # kg on the base (the robot file's masses are at most 10 t too)
SETTLE_TIME = 0.2  # s of physics at rest before the run, for the wheels to settle into the floor


@dataclass(frozen=True, kw_only=True)
class MujocoOptions:
    """The physics target's options (the command line's --mujoco-* flags, and the measurement's noise and the
    latency, which the kinematic simulator shares)."""

    steering: str = "rate"  # "rate" or "position" (see the module's docstring)
    pose: str = "odometry"  # what the controller is fed: "odometry" or the "true" pose
    friction: float = 0.9  # sliding friction coefficient of wheel and floor
    torsion: float = 0.0  # torsional friction coefficient of the contact [m] (0: none; > 0: a stress case)
    payload_mass: float = 0.0  # kg, a point-like load fixed to the base
    payload_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, from the base's reference point at floor level
    latency_steps: int = 0  # control periods between a command and its effect
    noise_position: float = 0.0  # m, standard deviation added to the odometry's x and y
    noise_heading: float = 0.0  # rad, to its theta
    noise_steering: float = 0.0  # rad, to each measured steering angle
    noise_drive: float = 0.0  # m/s, to each measured driving velocity
    seed: int = 0

    def checked(self) -> MujocoOptions:
        """These options, or TargetOptionError naming the field out of range."""
        check_latency_and_seed(self)
        if self.steering not in STEERING_MODES:
            raise TargetOptionError("steering", f"must be one of {', '.join(STEERING_MODES)}, got '{self.steering}'")
        if self.pose not in POSE_SOURCES:
            raise TargetOptionError("pose", f"must be one of {', '.join(POSE_SOURCES)}, got '{self.pose}'")
        if not (np.isfinite(self.friction) and self.friction > 0):
            raise TargetOptionError("friction", f"must be a finite number > 0, got {self.friction}")
        check_non_negative(self, ("torsion", "payload_mass", "noise_position", "noise_heading", "noise_steering",
                                  "noise_drive", "latency_steps"))
        if self.payload_mass > MAX_PAYLOAD:
            raise TargetOptionError("payload_mass", f"must be at most {MAX_PAYLOAD:g} kg, got {self.payload_mass:g}")
        if not all(np.isfinite(self.payload_offset)):
            raise TargetOptionError("payload_offset", f"must be three finite numbers, got {self.payload_offset}")
        return self

    def physics(self) -> Physics:
        """The model's settings with these options' contact and payload."""
        return Physics(friction=self.friction, torsion=self.torsion, payload_mass=self.payload_mass,
                       payload_offset=tuple(self.payload_offset))


def _import_mujoco():
    try:
        import mujoco
    except ImportError:
        raise TargetUnavailable(
            f"target 'mujoco' needs the package mujoco; install it with: {install_hint('mujoco')}",
            bad_input=True) from None
    return mujoco


def _index(indices):
    """A slice over evenly spaced indices, else the index array."""
    k = np.asarray(indices, int)
    step = k[1] - k[0] if len(k) > 1 else 1
    if step > 0 and np.array_equal(k, k[0] + step * np.arange(len(k))):
        return slice(int(k[0]), int(k[-1]) + 1, int(step))
    return k


def _yaw(quat) -> float:
    w, x, y, z = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class MujocoSim(Target):
    name = "mujoco"

    def __init__(self, robot, period: float, pose, beta, options: MujocoOptions = MujocoOptions(),
                 physics: Physics | None = None):
        """`robot` a RobotConfig; `physics` defaults to `options.physics()`."""
        physics = options.physics() if physics is None else physics
        if options.steering not in STEERING_MODES:
            raise ValueError(f"steering must be one of {STEERING_MODES}, got {options.steering!r}")
        if options.pose not in POSE_SOURCES:
            raise ValueError(f"pose must be one of {POSE_SOURCES}, got {options.pose!r}")
        mj = self._mj = _import_mujoco()
        self.robot, self.options, self.physics = robot, options, physics
        self.period = float(period)
        self.bounds = robot.bounds  # the drives' own limits: commands beyond them are clipped
        self.n = n = robot.n
        self.radius = float(robot.wheel_radius)
        self.substeps = physics.substeps(self.period)
        self.model = mj.MjModel.from_xml_string(build_mjcf(robot, self.period, physics))
        self.data = mj.MjData(self.model)
        m = self.model
        joint = lambda name: mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        actuator = lambda name: mj.mj_name2id(m, mj.mjtObj.mjOBJ_ACTUATOR, name)  # noqa: E731
        steer = [joint(f"steer_{i}") for i in range(1, n + 1)]
        drive = [joint(f"drive_{i}") for i in range(1, n + 1)]
        # Slices where the indices are evenly spaced (they are in build_mjcf's models): views, not copies.
        self._steer_q = _index(m.jnt_qposadr[steer])
        self._drive_q = _index(m.jnt_qposadr[drive])
        self._drive_v = _index(m.jnt_dofadr[drive])
        self._steer_u = _index([actuator(f"steer_{i}") for i in range(1, n + 1)])
        self._drive_u = _index([actuator(f"drive_{i}") for i in range(1, n + 1)])
        self._base_q = int(m.jnt_qposadr[joint("base")])
        self._ground = mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, "ground")
        self._wheels = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, f"wheel_{i}") for i in range(1, n + 1)]
        self._velocity = np.zeros(6)
        self._integral = np.zeros(n)  # integral term of the drive servos [N·m]

        self.data.qpos[:] = start_qpos(m, robot, pose, beta)
        mj.mj_forward(m, self.data)
        self._hold(np.asarray(beta, float))
        for _ in range(max(1, round(SETTLE_TIME / m.opt.timestep))):
            self._step(np.zeros(n))
        self.data.time = 0.0

        self.t = 0.0
        self.slip = 0.0  # largest horizontal speed of a wheel's contact point at the end of the last period [m/s]
        self.clamped = False
        self.physics_seconds = 0.0  # wall time spent in the physics [s]
        self.physics_cpu_seconds = 0.0  # processor time of this thread in the physics [s] (what load does not stretch)
        self._yaw = float(pose[2])
        self._truth = np.zeros(3)
        self.wheel_slip = np.zeros(n)  # horizontal speed of each wheel's contact point [m/s]
        self._read_truth()
        self._last_steer = self.data.qpos[self._steer_q].copy()
        self._last_drive = self.data.qpos[self._drive_q].copy()
        self._pending = deque([WheelCommand.rest(self._last_steer)] * options.latency_steps)
        self._rng = np.random.default_rng(options.seed)
        self.odometry = WheelOdometry(WheelKinematics(robot.positions, robot.caster_offset), pose)

    # ------------------------------------------------------------------ physics
    def _hold(self, beta: np.ndarray) -> None:
        self.data.ctrl[self._steer_u] = beta
        self.data.ctrl[self._drive_u] = 0.0

    def _step(self, wheel_rate: np.ndarray) -> None:
        """One physics step with the drive servos' integral term updated before it."""
        p, h = self.physics, self.model.opt.timestep
        integral = self._integral
        integral += p.drive_ki * h * (wheel_rate - self.data.qvel[self._drive_v])
        np.minimum(np.maximum(integral, -p.drive_torque, out=integral), p.drive_torque, out=integral)
        self.data.ctrl[self._drive_u] = wheel_rate + integral * (1.0 / p.drive_kv)
        self._mj.mj_step(self.model, self.data)

    def _read_truth(self) -> None:
        mj = self._mj
        # After mj_step the positions and velocities of bodies and sites are those before it: update them.
        mj.mj_kinematics(self.model, self.data)
        mj.mj_comPos(self.model, self.data)
        mj.mj_comVel(self.model, self.data)
        yaw = _yaw(self.data.qpos[self._base_q + 3:self._base_q + 7].tolist())
        self._yaw += math.remainder(yaw - self._yaw, 2 * math.pi)
        x, y = self.data.site_xpos[self._ground][:2].tolist()
        self._truth = np.array([x, y, self._yaw])
        r = self.radius
        for i, body in enumerate(self._wheels):
            mj.mj_objectVelocity(self.model, self.data, mj.mjtObj.mjOBJ_BODY, body, self._velocity, 0)
            wx, wy, _, vx, vy, _ = self._velocity.tolist()
            # The wheel's material point at the contact, a radius below its centre: v + w x (0, 0, -r).
            self.wheel_slip[i] = math.hypot(vx - wy * r, vy + wx * r)
        self.slip = float(self.wheel_slip.max())

    # ------------------------------------------------------------------ Target
    def true_pose(self) -> np.ndarray:
        """The base's true pose (x, y, theta) at the last measurement, theta continuous."""
        return self._truth.copy()

    def joint_states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Steering angles [rad], steering rates [rad/s] and driving velocities v_iW [m/s] as a driver reports
        them for the last period: angles read now, rates as encoder differences over the period."""
        steer = self.data.qpos[self._steer_q].copy()
        drive = self.data.qpos[self._drive_q].copy()
        steer_rate = (steer - self._last_steer) / self.period
        drive_velocity = self.radius * (drive - self._last_drive) / self.period
        self._last_steer, self._last_drive = steer, drive
        return steer, steer_rate, drive_velocity

    def measure(self) -> Measurement:
        o, rng, n = self.options, self._rng, self.n
        steer, steer_rate, drive_velocity = self.joint_states()
        if o.noise_steering:
            steer = steer + rng.normal(0.0, o.noise_steering, n)
        if o.noise_drive:
            drive_velocity = drive_velocity + rng.normal(0.0, o.noise_drive, n)
        self.odometry.update(self.t, steer, steer_rate, drive_velocity)
        meas = self.odometry.measurement(self.t)
        if o.pose == "true":
            meas.pose = self._truth.copy()
        if o.noise_position:
            meas.pose[:2] += rng.normal(0.0, o.noise_position, 2)
        if o.noise_heading:
            meas.pose[2] += rng.normal(0.0, o.noise_heading)
        return meas

    def command(self, cmd: WheelCommand) -> None:
        self._pending.append(cmd)
        cmd = self._pending.popleft()
        lo_w, hi_w = self.bounds.steer_velocity
        lo_v, hi_v = self.bounds.drive_velocity
        rate = np.clip(cmd.steer_rate, lo_w, hi_w)
        drive = np.clip(cmd.drive_velocity, lo_v, hi_v)
        self.clamped = bool(np.any(rate != cmd.steer_rate) or np.any(drive != cmd.drive_velocity))
        wheel_rate = drive / self.radius
        h = self.model.opt.timestep
        p = self.physics
        start, cpu = time.perf_counter(), time.thread_time()
        if self.options.steering == "position":
            self.data.ctrl[self._steer_u] = cmd.beta + rate * self.period
            for _ in range(self.substeps):
                self._step(wheel_rate)
        else:
            lead = cmd.beta + (p.steer_kv / p.steer_kp) * rate  # velocity feed-forward through the servo's kv
            for k in range(self.substeps):
                self.data.ctrl[self._steer_u] = lead + rate * (k * h)
                self._step(wheel_rate)
        self.t += self.period
        self._read_truth()
        self.physics_seconds += time.perf_counter() - start
        self.physics_cpu_seconds += time.thread_time() - cpu

    @classmethod
    def for_run(cls, robot, pose, beta, options: MujocoOptions) -> MujocoSim:
        return cls(robot, 1.0 / robot.control.rate_hz, pose, beta, options)

    def bring_to_rest(self, beta: np.ndarray) -> None:
        self.command(WheelCommand.rest(beta))

    def physics_summary(self) -> dict:
        """The summary's `physics`: integration steps per control period, how much faster than real time."""
        return {"steps_per_period": self.substeps, "speed_factor": self.speed_factor,
                "cpu_speed_factor": self.cpu_speed_factor}

    @property
    def speed_factor(self) -> float:
        """Simulated time per wall time spent in the physics (and its read-out)."""
        return self.t / self.physics_seconds if self.physics_seconds > 0 else float("nan")

    @property
    def cpu_speed_factor(self) -> float:
        """Simulated time per processor time spent in the physics: the speed factor on an otherwise idle core."""
        return self.t / self.physics_cpu_seconds if self.physics_cpu_seconds > 0 else float("nan")

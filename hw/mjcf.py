"""The physics model of a robot file, as MuJoCo MJCF (target `mujoco`; docs/mujoco.md).

Any robot file with n >= 2 wheels gives one model: a free-floating base (a box of the robot's base mass) on a
floor plane, and per wheel a steering module hinged about the vertical axis at S_i, a horizontal link of length
d (the caster offset) along the wheel's axle, and a wheel hinged about that axle. As in the controller's model,
the wheel centre sits beside the steering axis: p_iW = p_iS + R(theta + beta_i) (0, -d), so a module whose
wheel rolls along +x (beta_i = 0) carries its wheel at (0, -d) of S_i.

The wheel is a sphere of the wheel radius: one contact point, no scrubbing (a cylinder or capsule touches at
two points that scrub against each other when the wheel steers). Contact and solver settings are those under
which pure rolling is clean (explicit Euler, 10 steps per control period, stiff contact, elliptic cones with a
high impedance ratio); `Physics` holds them, with the actuators' gains and limits.

A base whose wheels all stand on one line (every two-wheeled robot) would tip over: it gets two frictionless
ball supports beside that line, which carry weight and no horizontal force.

Joints and actuators are named `steer_i` and `drive_i`, i = 1..n in the robot file's order (the actuators
steer_1..steer_n first, then drive_1..drive_n); the site `ground`
is the base's reference point at floor level (its x, y are the robot's position).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Height of the base box and of its centre of mass above the wheel centres [m].
BASE_HEIGHT = 0.2
# Frictionless ball supports of a base whose wheels stand on one line: radius [m], at least this far beside the
# wheels' midpoint [m], and their contact's time constant [s], softer than the wheels' (0.005 s). With the wheels'
# stiffness they took 86 % of duo2's weight, and 80 kg 10 cm ahead of the midpoint lifted its rear wheel (the base
# seesawed on the supports, its wheels slipped and it spun round); softer, they leave the wheels a share. Softer
# still (0.02-0.05 s) loads the wheels more, and the loaded contact's shorter rolling radius costs the odometry:
# duo2's true e_p avg on the inward circle grew from +0.7 to +1.3-1.6 mm over the ideal simulator's.
SUPPORT_RADIUS = 0.02
SUPPORT_REACH = 0.4
SUPPORT_TIMECONST = 0.0075
# Margin of the base box beyond the outermost steering joints [m].
BASE_MARGIN = 0.05


@dataclass(frozen=True)
class Physics:
    """Solver, contact and actuator settings of the model. The defaults make pure rolling clean."""

    steps_per_second: float = 750.0  # physics rate; rounded so that a control period is a whole number of steps
    integrator: str = "Euler"  # implicitfast creates false slip while the drive torques change
    iterations: int = 50
    tolerance: float = 1e-10
    impratio: float = 10.0  # 1: ten times more sideways creep under load
    friction: float = 0.9  # sliding friction coefficient of wheel and floor
    torsion: float = 0.0  # torsional friction coefficient [m]; > 0 switches to condim 4 (a stress case)
    solref: tuple[float, float] = (0.005, 1.0)  # contact time constant [s] and damping ratio
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    steer_kp: float = 1000.0  # N·m/rad
    steer_kv: float = 20.0  # N·m·s/rad
    steer_torque: float = 40.0  # N·m; raised to 1.5·(d/r)·drive_torque when that is larger (see steer_torque_limit)
    steer_armature: float = 0.02  # kg·m²
    drive_kv: float = 30.0  # N·m·s/rad
    drive_ki: float = 300.0  # N·m/rad, integral gain (computed by the target between physics steps)
    drive_torque: float = 25.0  # N·m
    drive_armature: float = 0.03  # kg·m²
    payload_mass: float = 0.0  # kg, a point-like load fixed to the base
    payload_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, from the base's reference point at floor level

    def substeps(self, period: float) -> int:
        """Physics steps per control period."""
        return max(1, round(period * self.steps_per_second))

    def steer_torque_limit(self, caster_offset: float, wheel_radius: float) -> float:
        """The steering torque limit used: a drive force F puts d·F on the steering joint, so a drive torque
        that saturates needs (d/r) times it at the steering, or the module swings away."""
        return max(self.steer_torque, 1.5 * caster_offset / wheel_radius * self.drive_torque)


def _vec(values) -> str:
    return " ".join(f"{float(v):.12g}" for v in values)


def _box_inertia(mass: float, half: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, z = (2 * h for h in half)
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


def build_mjcf(robot, period: float, physics: Physics = Physics()) -> str:
    """MJCF text of the robot file `robot` (a RobotConfig) for control period `period` [s]."""
    positions = np.asarray(robot.positions, float)
    d, r = float(robot.caster_offset), float(robot.wheel_radius)
    mass = robot.mass
    h = period / physics.substeps(period)
    half = (float(np.max(np.abs(positions[:, 0]))) + BASE_MARGIN, float(np.max(np.abs(positions[:, 1]))) + BASE_MARGIN,
            BASE_HEIGHT / 2)
    base_inertia = _box_inertia(mass.base, half)
    # Module: a small block along the link; wheel: a disc (axle inertia m r²/2, the others m r²/4).
    module_inertia = _box_inertia(mass.module, (0.05, max(d, 0.02) / 2 + 0.02, 0.05))
    wheel_inertia = (mass.wheel * r * r / 4, mass.wheel * r * r / 2, mass.wheel * r * r / 4)
    steer_torque = physics.steer_torque_limit(d, r)
    condim = 4 if physics.torsion > 0 else 3
    contact = (f'condim="{condim}" friction="{_vec((physics.friction, physics.torsion, 0.0))}" priority="1" '
               f'solref="{_vec(physics.solref)}" solimp="{_vec(physics.solimp)}"')
    modules, steer_actuators, drive_actuators = [], [], []
    for i, (b, a) in enumerate(positions, start=1):
        modules.append(f"""
      <body name="module_{i}" pos="{_vec((b, a, 0.0))}">
        <joint name="steer_{i}" type="hinge" axis="0 0 1" armature="{physics.steer_armature:.12g}"/>
        <inertial pos="{_vec((0.0, -d / 2, 0.0))}" mass="{mass.module:.12g}" diaginertia="{_vec(module_inertia)}"/>
        <body name="wheel_{i}" pos="{_vec((0.0, -d, 0.0))}">
          <joint name="drive_{i}" type="hinge" axis="0 1 0" armature="{physics.drive_armature:.12g}"/>
          <inertial pos="0 0 0" mass="{mass.wheel:.12g}" diaginertia="{_vec(wheel_inertia)}"/>
          <geom name="wheel_{i}" type="sphere" size="{r:.12g}" contype="2" conaffinity="1" {contact}/>
        </body>
      </body>""")
        kp, kv = physics.steer_kp, physics.steer_kv
        steer_actuators.append(
            f'    <general name="steer_{i}" joint="steer_{i}" gainprm="{kp:.12g}" biastype="affine" '
            f'biasprm="0 {-kp:.12g} {-kv:.12g}" forcelimited="true" forcerange="{_vec((-steer_torque, steer_torque))}"/>')
        kv = physics.drive_kv
        drive_actuators.append(
            f'    <general name="drive_{i}" joint="drive_{i}" gainprm="{kv:.12g}" biastype="affine" '
            f'biasprm="0 0 {-kv:.12g}" forcelimited="true" '
            f'forcerange="{_vec((-physics.drive_torque, physics.drive_torque))}"/>')
    supports = ""
    centred = positions - positions.mean(axis=0)
    if np.linalg.matrix_rank(centred, tol=1e-6) < 2:  # the wheels stand on one line: the base would tip over
        u, _, vt = np.linalg.svd(centred)
        across = vt[-1] if centred.any() else np.array([0.0, 1.0])
        reach = max(SUPPORT_REACH, float(np.max(np.abs(centred @ vt[0]))) / 2)
        for k, side in enumerate((1.0, -1.0), start=1):
            px, py = positions.mean(axis=0) + side * reach * across
            supports += f"""
      <geom name="support_{k}" type="sphere" size="{SUPPORT_RADIUS:.12g}" pos="{_vec((px, py, SUPPORT_RADIUS - r))}"
            contype="2" conaffinity="1" condim="1" priority="1" solref="{_vec((SUPPORT_TIMECONST, physics.solref[1]))}"
            solimp="{_vec(physics.solimp)}" mass="0"/>"""
    payload = ""
    if physics.payload_mass > 0:
        px, py, pz = physics.payload_offset
        payload = f"""
      <body name="payload" pos="{_vec((px, py, pz - r))}">
        <inertial pos="0 0 0" mass="{physics.payload_mass:.12g}" diaginertia="{_vec((1e-3 * physics.payload_mass,) * 3)}"/>
      </body>"""
    return f"""<mujoco model="{robot.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{h:.17g}" integrator="{physics.integrator}" solver="Newton" iterations="{physics.iterations}"
          tolerance="{physics.tolerance:.3g}" cone="elliptic" impratio="{physics.impratio:.12g}" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="1" conaffinity="2"/>
    <body name="base" pos="{_vec((0.0, 0.0, r))}">
      <freejoint name="base"/>
      <inertial pos="{_vec((0.0, 0.0, BASE_HEIGHT / 2))}" mass="{mass.base:.12g}" diaginertia="{_vec(base_inertia)}"/>
      <geom name="base" type="box" pos="{_vec((0.0, 0.0, BASE_HEIGHT / 2))}" size="{_vec(half)}" contype="0"
            conaffinity="0" mass="0"/>
      <site name="ground" pos="{_vec((0.0, 0.0, -r))}"/>{supports}{payload}{''.join(modules)}
    </body>
  </worldbody>
  <actuator>
{chr(10).join(steer_actuators + drive_actuators)}
  </actuator>
</mujoco>
"""


def start_qpos(model, robot, pose, beta) -> np.ndarray:
    """qpos of the base at pose (x, y, theta) on the floor with its wheels at steering angles beta."""
    import mujoco

    qpos = model.qpos0.copy()
    x, y, th = (float(v) for v in pose)
    base = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "base")]
    qpos[base:base + 7] = [x, y, float(robot.wheel_radius), math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)]
    for i, angle in enumerate(np.asarray(beta, float), start=1):
        qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"steer_{i}")]] = angle
    return qpos

"""How fast a reference may be driven on a robot: a conservative estimate of the shortest duration.

The estimate scales the reference's timing law: stretching the duration by k divides every joint velocity
and steering rate by k and every acceleration by k². Sampling the reference once gives, per wheel, its
driving velocity v_iW = |ṗ_iS| + d·(ω + ω_i) and steering rate ω_i (the wheel kinematics of the rigid body:
each wheel rolling along its joint's velocity), and the coordinating wheel's acceleration; the shortest
duration is the one at which the largest of them meets its bound with `margin` to spare.

One function (`shortest_duration`) so that a more exact feasibility check can replace it.
"""

from __future__ import annotations

import math

import numpy as np

SAMPLES = 400  # reference samples over its duration
MARGIN = 1.3  # the estimate asks this much less than each bound (the NMPC plans within 98 % of them)


def wheel_demand(robot, reference, samples: int = SAMPLES) -> dict:
    """The reference's largest wheel demands over its duration, as driven: drive velocity [m/s], steering rate
    [rad/s] and the acceleration of the joints [m/s²]."""
    from ..kinematics import WheelKinematics

    kin = WheelKinematics(robot.positions, robot.caster_offset)
    t = np.linspace(0.0, reference.duration, samples)
    z, z_dot, z_ddot = reference.sample(t)
    theta = z[:, 2]
    c, s = np.cos(theta), np.sin(theta)
    # body-frame twist and its time derivative (the body frame turns at omega)
    vx, vy, w = c * z_dot[:, 0] + s * z_dot[:, 1], -s * z_dot[:, 0] + c * z_dot[:, 1], z_dot[:, 2]
    ax = c * z_ddot[:, 0] + s * z_ddot[:, 1] + w * vy
    ay = -s * z_ddot[:, 0] + c * z_ddot[:, 1] - w * vx
    aw = z_ddot[:, 2]
    a, b = kin.positions[:, 1], kin.positions[:, 0]  # y left (a_i), x forward (b_i)
    jx = vx[:, None] - w[:, None] * a[None]  # joint velocity in the body frame (as joint_velocities)
    jy = vy[:, None] + w[:, None] * b[None]
    jdx = ax[:, None] - aw[:, None] * a[None]
    jdy = ay[:, None] + aw[:, None] * b[None]
    speed = np.hypot(jx, jy)
    moving = speed > 1e-3 * max(float(speed.max()), 1e-12)
    # the steering angle atan2(jy, jx) turns at (j x j') / |j|², relative to the body
    rate = np.where(moving, (jx * jdy - jy * jdx) / np.where(moving, speed, 1.0) ** 2, 0.0)
    drive = speed + kin.d * np.abs(w[:, None] + rate)
    accel = np.hypot(jdx, jdy)
    return {"drive_velocity": float(drive.max()), "steer_velocity": float(np.abs(rate).max()),
            "drive_acceleration": float(accel.max())}


def shortest_duration(robot, reference, margin: float = MARGIN) -> float:
    """The shortest duration [s] at which the reference's wheel demands stay within the robot's bounds with
    `margin` to spare (its own duration times the largest ratio of demand to bound)."""
    demand = wheel_demand(robot, reference)
    bounds = robot.bounds
    ratio = max(demand["drive_velocity"] / min(-bounds.drive_velocity[0], bounds.drive_velocity[1]),
                demand["steer_velocity"] / min(-bounds.steer_velocity[0], bounds.steer_velocity[1]),
                math.sqrt(demand["drive_acceleration"] / min(-bounds.drive_acceleration[0],
                                                             bounds.drive_acceleration[1])))
    return reference.duration * ratio * margin

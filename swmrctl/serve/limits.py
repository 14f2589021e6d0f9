"""`swmrctl serve --strict`: a path whose timed reference asks a wheel for more than its limits is rejected.

The reference is sampled every control period; at each sample its body twist gives every steering joint's
velocity (kinematics.joint_velocities), hence each wheel's driving speed (the joint's speed plus the caster
offset's share, |omega| d) and its steering angle (the joint velocity's direction, mod pi); the steering rate is
that angle's change over the period, where the joint moves (slower than `STEER_SPEED` the angle is undefined and
the FSM steers the wheels at rest). Either beyond the robot's limits (limits.drive_velocity, steer_velocity): the
reason, with where and by how much.
"""

from __future__ import annotations

import numpy as np

from ..kinematics import WheelKinematics, wrap_angle

STEER_SPEED = 0.02  # m/s: below this a joint's direction is not asked to be followed


def beyond_limits(reference, robot) -> str | None:
    kin = WheelKinematics(robot.positions, robot.caster_offset)
    period = 1.0 / robot.control.rate_hz
    t = np.arange(0.0, reference.duration + period, period)
    z, z_dot, _ = reference.sample(t)
    c, s = np.cos(z[:, 2]), np.sin(z[:, 2])
    twists = np.column_stack([c * z_dot[:, 0] + s * z_dot[:, 1], -s * z_dot[:, 0] + c * z_dot[:, 1], z_dot[:, 2]])
    joint = np.stack([kin.joint_velocities(tw) for tw in twists])  # (m, n, 2)
    speed = np.hypot(joint[..., 0], joint[..., 1])
    drive = speed + np.abs(twists[:, 2:3]) * kin.d
    lo, hi = robot.bounds.drive_velocity
    top = min(-lo, hi)
    if drive.max() > top:
        k, i = np.unravel_index(int(np.argmax(drive)), drive.shape)
        return (f"the path asks wheel {i + 1} for {drive[k, i]:.3f} m/s at t = {t[k]:.2f} s, beyond "
                f"limits.drive_velocity {top:g} m/s")
    angle = np.arctan2(joint[..., 1], joint[..., 0])
    moving = (speed[1:] > STEER_SPEED) & (speed[:-1] > STEER_SPEED)
    rate = np.abs(wrap_angle(2 * np.diff(angle, axis=0)) / 2) / period  # mod pi: a wheel may roll either way
    rate = np.where(moving, rate, 0.0)
    lo, hi = robot.bounds.steer_velocity
    top = min(-lo, hi)
    if rate.size and rate.max() > top:
        k, i = np.unravel_index(int(np.argmax(rate)), rate.shape)
        return (f"the path asks wheel {i + 1} to steer at {rate[k, i]:.3f} rad/s at t = {t[k]:.2f} s, beyond "
                f"limits.steer_velocity {top:g} rad/s")
    return None

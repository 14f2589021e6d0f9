"""Kinematics of steerable, off-centred wheels on a rigid base: numbers only (numpy and math).

Conventions: wheel i's steering joint S_i sits at body coordinates (b_i, a_i) = (x forward, y left);
beta_i is its steering angle, d the caster offset (the wheel centre W_i trails S_i by d), v_iS the
speed of S_i along the wheel's rolling direction and v_iW = v_iS + d (omega + omega_i) the speed of the
wheel centre, omega_i the steering rate. A body twist is (v_x, v_y, omega) of the base frame.

`WheelKinematics` holds one robot's wheels and answers every numeric question about them:

forward   fit_twist: the body twist that best fits the wheels' steering angles, steering rates and drive
          velocities (least squares, as odometry does), and the slip that no rigid motion explains;
inverse   joint_velocities / joint_speeds (fastest_ / slowest_joint_speed) / drive_velocities: what each wheel does under a body twist;
          steering_for: the wheel angles of a twist's ICR;
          twist_from_reduced and v1s: between a twist and the reduced state (beta_1, v_1S, omega);
ICR       lateral_matrix, icr_twist(s), icr_twist_toward, misalignment(s), has_icr, icr_on_joint, curvature,
          icr_point.

The per-step twist fit (fit_wheel_twist) and the batch ICR questions of a whole log (icr_twists, misalignments)
are functions of the wheels' positions, which the class's methods of the same names call.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle):
    """Wrap to (-pi, pi]; works on numpy arrays and floats."""
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)


def pose_errors(pose, ref_pose) -> tuple[float, float]:
    """The position and heading error of `pose` against `ref_pose` (paper Table II's e_p, e_theta)."""
    x, y, theta = pose[0], pose[1], pose[2]
    dtheta = float(theta) - float(ref_pose[2])
    # wrap_angle's arithmetic on one float (the same operations, without an array)
    return float(np.hypot(float(x) - float(ref_pose[0]), float(y) - float(ref_pose[1]))), \
        abs(math.pi - (math.pi - dtheta) % (2.0 * math.pi))


def integrate_pose(pose: np.ndarray, twist: np.ndarray, h: float) -> np.ndarray:
    """Exact SE(2) exponential: move pose (x, y, theta) by a constant body twist for h seconds."""
    th = pose[2]
    return np.array(pose_step(pose[0], pose[1], th, math.cos(th), math.sin(th), twist[0], twist[1], twist[2], h))


def pose_step(x, y, th, c, s, vx, vy, w, h) -> tuple[float, float, float]:
    """integrate_pose in plain floats, with c, s = cos(th), sin(th) given (a search over h reuses them)."""
    phi = w * h
    if abs(phi) < 1e-6:
        sa, ca_ = 1.0 - phi * phi / 6.0, phi / 2.0
    else:
        sa, ca_ = math.sin(phi) / phi, (1.0 - math.cos(phi)) / phi
    dx_b = (sa * vx - ca_ * vy) * h
    dy_b = (ca_ * vx + sa * vy) * h
    return x + c * dx_b - s * dy_b, y + s * dx_b + c * dy_b, th + phi


def twist_between(pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The constant body twist that carries `pose` onto `target` in unit time (the SE(2) logarithm): the inverse
    of integrate_pose(pose, twist, 1.0), turning the shorter way (|omega| <= pi)."""
    x, y, th = (float(v) for v in pose)
    phi = math.remainder(float(target[2]) - th, 2.0 * math.pi)
    c, s = math.cos(th), math.sin(th)
    dx, dy = float(target[0]) - x, float(target[1]) - y
    body = np.array([c * dx + s * dy, -s * dx + c * dy])  # the displacement in the body frame at `pose`
    # the step is linear in (v_x, v_y): body = [[sa, -ca], [ca, sa]] (v_x, v_y), its first column the step of (1, 0, phi)
    sa, ca_, _ = pose_step(0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, phi, 1.0)
    vx, vy = np.linalg.solve(np.array([[sa, -ca_], [ca_, sa]]), body)  # sa^2 + ca^2 > 0 for |phi| <= pi
    return np.array([vx, vy, phi])


def fit_wheel_twist(a: list[float], b: list[float], d: float, beta, steer_rate,
                    drive_velocity) -> tuple[np.ndarray, float]:
    """WheelKinematics.fit_twist of the wheels whose steering joints are at (b_i, a_i) (plain floats), caster offset
    d: the body twist that best fits the wheels, and the slip: the largest equation residual [m/s].

    Each wheel rolls with v_iW = v_iS + d (omega + omega_i) and does not slide sideways; wheel
    states that no rigid-body motion explains leave a residual, which is slip.

    The least-squares solution of `wheel_equations(beta) @ twist = (v_iW - d omega_i, 0)`, solved through its
    normal equations, whose matrix has a fixed pattern because every wheel's two rows are orthonormal in
    (v_x, v_y): [[n, 0, p], [0, n, q], [p, q, r]] with p = sum(d c_i - a_i), q = sum(b_i + d s_i) and
    r = sum(a_i^2 + b_i^2 + d^2 + 2 d (b_i s_i - a_i c_i)) (c_i, s_i: cos and sin of beta_i). Its Schur
    complement r - (p^2 + q^2) / n is n times the spread of the points (b_i - d s_i, a_i + d c_i) about
    their mean (the wheels' contact lines, offset by d), positive for two distinct wheels.
    """
    n = len(a)
    cos, sin = math.cos, math.sin
    beta_l = beta.tolist() if isinstance(beta, np.ndarray) else [float(v) for v in beta]
    rate_l = steer_rate.tolist() if isinstance(steer_rate, np.ndarray) else [float(v) for v in steer_rate]
    drive_l = drive_velocity.tolist() if isinstance(drive_velocity, np.ndarray) else [float(v) for v in drive_velocity]
    cs = [(cos(x), sin(x)) for x in beta_l]
    u = [v - d * w for v, w in zip(drive_l, rate_l)]
    p = q = r = r1 = r2 = r3 = 0.0
    for (c, s), ai, bi, ui in zip(cs, a, b, u):
        g = bi * s - ai * c + d  # the rolling row's omega coefficient
        p += d * c - ai
        q += bi + d * s
        r += ai * ai + bi * bi + d * d + 2.0 * d * (bi * s - ai * c)
        r1 += c * ui
        r2 += s * ui
        r3 += g * ui
    omega = (r3 - (p * r1 + q * r2) / n) / (r - (p * p + q * q) / n)
    vx, vy = (r1 - p * omega) / n, (r2 - q * omega) / n
    residual = 0.0
    for (c, s), ai, bi, ui in zip(cs, a, b, u):
        rolling = c * vx + s * vy + (bi * s - ai * c + d) * omega - ui
        lateral = -s * vx + c * vy + (bi * c + ai * s) * omega
        residual = max(residual, abs(rolling), abs(lateral))
    return np.array([vx, vy, omega]), residual


def icr_twists(b: np.ndarray, a: np.ndarray, betas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """WheelKinematics.icr_twist, of the joints at (b_i, a_i), for each row of `betas` (k, n), in one batch: (k, 3)
    twists and the (k, 3) singular values of each row's lateral_matrix, largest first, zeros where n < 3 (the last
    column: icr_twist's residual)."""
    betas = np.asarray(betas, dtype=float)
    c, s = np.cos(betas), np.sin(betas)
    A = np.stack([-s, c, b * c + a * s], axis=-1)  # (k, n, 3): lateral_matrix of each row
    _, sv, vt = np.linalg.svd(A, full_matrices=True)
    sv = np.concatenate([sv, np.zeros((len(betas), 3 - sv.shape[1]))], axis=1)
    return vt[:, 2, :], sv


def misalignments(b: np.ndarray, a: np.ndarray, on_joint: float, betas: np.ndarray, twists: np.ndarray) -> np.ndarray:
    """WheelKinematics.misalignment, of the joints at (b_i, a_i), for each row of `betas` (k, n) under the matching
    row of `twists` (k, 3), in one batch (0 where the twist moves no joint; on_joint: WheelKinematics.ON_JOINT)."""
    betas, twists = np.asarray(betas, dtype=float), np.asarray(twists, dtype=float)
    jx = twists[:, :1] - twists[:, 2:] * a  # (k, n): joint_velocities of each row
    jy = twists[:, 1:2] + twists[:, 2:] * b
    speed = np.hypot(jx, jy)
    moving = speed > on_joint * np.maximum(speed.max(axis=1, keepdims=True), 1e-12)
    across = np.abs(jy * np.cos(betas) - jx * np.sin(betas))
    with np.errstate(divide="ignore", invalid="ignore"):
        angle = np.arcsin(np.minimum(across / speed, 1.0))
    return np.where(moving, angle, 0.0).max(axis=1)


class WheelKinematics:
    """Where the steering joints are (body frame, metres) and the caster offset d, with the wheels' kinematics."""

    # A wheel whose joint moves slower than this fraction of the fastest joint has the ICR on its joint.
    ON_JOINT = 1e-3

    def __init__(self, positions, caster_offset: float):
        self.positions = np.array(positions, dtype=float)  # shape (n, 2): (b_i, a_i)
        if self.positions.ndim != 2 or self.positions.shape[1] != 2:
            raise ValueError(f"wheel positions must have shape (n, 2), got {self.positions.shape}")
        self.b = self.positions[:, 0].copy()
        self.a = self.positions[:, 1].copy()
        self.d = float(caster_offset)
        self.n = int(self.positions.shape[0])
        self._joint_1 = (float(self.b[0]), float(self.a[0]))
        self._a, self._b = self.a.tolist(), self.b.tolist()  # plain floats for the per-step fits

    # ------------------------------------------------------------------ forward
    def _lateral_rows(self, c: np.ndarray, s: np.ndarray) -> np.ndarray:
        rows = np.empty((self.n, 3))
        rows[:, 0], rows[:, 1], rows[:, 2] = -s, c, self.b * c + self.a * s
        return rows

    def wheel_equations(self, beta: np.ndarray) -> np.ndarray:
        """(2n, 3) matrix mapping a body twist (v_x, v_y, omega) to each wheel's
        (v_iS + d*omega, lateral velocity of S_i): rolling rows first, then lateral rows."""
        c, s = np.cos(beta), np.sin(beta)
        n = self.n
        M = np.empty((2 * n, 3))
        M[:n, 0], M[:n, 1], M[:n, 2] = c, s, -self.a * c + self.b * s + self.d
        M[n:, 0], M[n:, 1], M[n:, 2] = -s, c, self.b * c + self.a * s
        return M

    def fit_twist(self, beta, steer_rate, drive_velocity) -> tuple[np.ndarray, float]:
        """Body twist that best fits the wheels, and the slip: the largest equation residual [m/s] (least squares,
        as odometry does: fit_wheel_twist)."""
        return fit_wheel_twist(self._a, self._b, self.d, beta, steer_rate, drive_velocity)

    # ------------------------------------------------------------------ inverse
    def joint_velocities(self, twist: np.ndarray) -> np.ndarray:
        """(n, 2) body-frame velocity of every S_i for a body twist (v_x, v_y, omega) of the base frame."""
        vx, vy, w = twist
        return np.column_stack([vx - w * self.a, vy + w * self.b])

    def joint_speeds(self, twist: np.ndarray) -> np.ndarray:
        """|p_dot_iS|: how fast every steering joint moves under a body twist."""
        joint = self.joint_velocities(twist)
        return np.hypot(joint[:, 0], joint[:, 1])

    def _plain_joint_speeds(self, twist) -> list[float]:
        vx, vy, w = float(twist[0]), float(twist[1]), float(twist[2])
        return [math.hypot(vx - w * a, vy + w * b) for a, b in zip(self._a, self._b)]

    def fastest_joint_speed(self, twist) -> float:
        """max(joint_speeds(twist)) in plain floats (the stop planner asks it at every step)."""
        return max(self._plain_joint_speeds(twist))

    def slowest_joint_speed(self, twist) -> float:
        """min(joint_speeds(twist)) in plain floats."""
        return min(self._plain_joint_speeds(twist))

    def steering_for(self, twist: np.ndarray, near: np.ndarray) -> np.ndarray:
        """The wheel angles whose axes meet at the twist's ICR (each wheel rolling along its joint's velocity),
        each on the branch (mod pi) nearest `near`: a wheel may roll either way."""
        joint = self.joint_velocities(twist)
        angles = np.arctan2(joint[:, 1], joint[:, 0])
        return near + wrap_angle(2 * (angles - near)) / 2

    def drive_velocities(self, twist: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v_iW, v_iS) of every wheel under a body twist with the steering held at beta (omega_i = 0).

        v_iS is the joint's velocity along the wheel's rolling direction, v_iW = v_iS + d * omega.
        """
        joint = self.joint_velocities(twist)
        speed = joint[:, 0] * np.cos(beta) + joint[:, 1] * np.sin(beta)
        return speed + self.d * twist[2], speed

    def twist_from_reduced(self, beta_1: float, v: float, omega: float) -> np.ndarray:
        """Body twist of the base frame from the reduced state (beta_1, v_1S, omega)."""
        b1, a1 = self._joint_1
        c, s = math.cos(beta_1), math.sin(beta_1)
        return np.array([v * c + omega * a1, v * s - omega * b1, omega])

    def v1s(self, twist: np.ndarray, beta_1: float) -> float:
        """v_1S: the speed of S_1 along wheel 1's rolling direction beta_1 under a body twist."""
        b1, a1 = self._joint_1
        vx, vy, w = twist
        return float((vx - w * a1) * math.cos(beta_1) + (vy + w * b1) * math.sin(beta_1))

    # ------------------------------------------------------------------ the ICR
    def lateral_matrix(self, beta: np.ndarray) -> np.ndarray:
        """Rows of the no-lateral-slip constraints (2) in body-frame twist coordinates (v_x, v_y, omega)."""
        beta = np.asarray(beta, dtype=float)
        return self._lateral_rows(np.cos(beta), np.sin(beta))

    def icr_twist(self, beta: np.ndarray) -> tuple[np.ndarray, float]:
        """Unit body twist compatible with the wheel angles (the ICR as a twist) and the residual.

        The residual is the smallest singular value of the lateral constraint matrix: zero when all
        wheel axes meet in one point (or are parallel), i.e. when an ICR exists.
        """
        A = self.lateral_matrix(beta)
        _, sv, vt = np.linalg.svd(A, full_matrices=True)
        residual = float(sv[2]) if sv.size >= 3 else 0.0
        return vt[2], residual

    def icr_twist_toward(self, beta: np.ndarray, toward: np.ndarray, tolerance: float) -> np.ndarray:
        """The unit twist compatible with the wheel angles (within `tolerance` rad, as has_icr) nearest `toward`.

        Where the wheels admit more than one ICR (two wheels whose axes lie on one line: any point of it), the
        smallest singular vector is any of them, and steering noise picks one at random; this is the one of
        them that moves the base most like `toward`, or icr_twist's when none does better.
        """
        A = self.lateral_matrix(beta)
        _, sv, vt = np.linalg.svd(A, full_matrices=True)
        sv = np.concatenate([sv, np.zeros(3 - sv.size)])
        null = vt[sv <= tolerance]  # rows: the twists each wheel's axis admits within about `tolerance`
        fallback = vt[2] * (1.0 if float(vt[2] @ toward) >= 0 else -1.0)
        if len(null) < 2:
            return fallback
        twist = null.T @ (null @ toward)
        norm = float(np.linalg.norm(twist))
        if norm < 1e-12 or self.misalignment(beta, twist / norm) > tolerance:
            return fallback
        return twist / norm

    def misalignment(self, beta: np.ndarray, twist: np.ndarray) -> float:
        """The largest angle (mod pi) between a wheel and the direction its steering joint moves in under
        `twist` [rad]; a wheel whose joint the twist leaves at rest (the ICR on it) fits any angle."""
        return float(self.misalignments(np.asarray(beta, dtype=float)[None], np.asarray(twist, dtype=float)[None])[0])

    def icr_twists(self, betas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """icr_twist of each row of `betas` (k, n), in one batch (module function icr_twists)."""
        return icr_twists(self.b, self.a, betas)

    def misalignments(self, betas: np.ndarray, twists: np.ndarray) -> np.ndarray:
        """misalignment of each row of `betas` (k, n) under the matching row of `twists` (k, 3), in one batch."""
        return misalignments(self.b, self.a, self.ON_JOINT, betas, twists)

    def has_icr(self, beta: np.ndarray, tolerance: float) -> bool:
        """Whether the wheel axes meet in one point (or are parallel): every wheel within `tolerance` rad
        (mod pi) of the angle the least-squares ICR (icr_twist) gives it."""
        twist, _ = self.icr_twist(beta)
        return self.misalignment(beta, twist) <= tolerance

    def icr_on_joint(self, twist: np.ndarray) -> bool:
        """Whether the twist's ICR lies on a steering joint: that wheel could never start rolling."""
        speeds = self.joint_speeds(twist)
        return bool(speeds.min() < self.ON_JOINT * max(speeds.max(), 1e-12))

    def curvature(self, beta: np.ndarray) -> float:
        """kappa = omega / v_1S of the ICR defined by the wheel angles (0 when the ICR is at infinity).

        Equivalent to 1/kappa = (b_1 - c_x) sin(beta_1) - (a_1 - c_y) cos(beta_1), (c_x, c_y) the ICR,
        but computed from the null twist so that the ICR at infinity needs no special case.
        """
        twist, _ = self.icr_twist(beta)
        v1 = self.v1s(twist, beta[0])
        if abs(v1) < 1e-12:
            return float("inf")  # ICR on wheel 1's steering axis: it cannot roll
        return float(twist[2] / v1)

    @staticmethod
    def icr_point(twist: np.ndarray, eps: float = 1e-9) -> np.ndarray | None:
        """ICR in the body frame for a body twist, None when at infinity (pure translation)."""
        vx, vy, w = twist
        if abs(w) <= eps * max(1.0, float(np.hypot(vx, vy))):
            return None
        return np.array([-vy / w, vx / w])

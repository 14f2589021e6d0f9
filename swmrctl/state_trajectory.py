"""State trajectory generation by dynamic feedback linearization (paper Sect. III-C, Algorithm 1).

From the current state chi_k and the reference pose with its first and second time derivatives at
the N+1 NMPC nodes, it produces chi_ref_0..N (chi_ref_0 = chi_k) and u_ref_0..N-1 by rolling the
model forward under u = H^+(chi) (eta - m(chi)), eta = z_ref'' + K_P (z_ref - z) + K_D (z_ref' - z')
(docs/method.md, section 2, corrections 2-3), and the tracked outputs y(chi_ref_j) on the wheels' branches.

H(chi) is singular at v_1S = 0, so its inverse is singularity-robust: damped least squares
u = (H'H + lambda^2 I)^-1 H' r with lambda^2 = lambda_0^2 exp(-(v_1S/lambda_0)^2), which vanishes
once the robot moves and keeps u bounded as v_1S approaches zero.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .model import NU, NX, SwmrModel


def state_trajectory_function(
    model: SwmrModel, horizon: int, dt: float, kp, kd, damping: float
) -> ca.Function:
    """Algorithm 1 as one CasADi function.

    (chi_k[6], z_ref[3, N+1], z_ref_dot[3, N+1], z_ref_ddot[3, N+1], s[n])
        -> (chi_ref[6, N+1], u_ref[3, N], y_ref[n+5, N+1])
    """
    N = horizon
    chi_k = ca.SX.sym("chi_k", NX)
    Z = ca.SX.sym("z_ref", 3, N + 1)
    Zd = ca.SX.sym("z_ref_dot", 3, N + 1)
    Zdd = ca.SX.sym("z_ref_ddot", 3, N + 1)
    s = ca.SX.sym("s", model.n)
    KP = ca.diag(ca.DM(np.asarray(kp, float)))
    KD = ca.diag(ca.DM(np.asarray(kd, float)))

    chi_sym = ca.SX.sym("chi", NX)
    m_sym, H_sym = model.decoupling(chi_sym)
    r_sym = ca.SX.sym("r", 3)
    lam2 = damping**2 * ca.exp(-((chi_sym[4] / damping) ** 2))
    u_dls = ca.solve(ca.mtimes(H_sym.T, H_sym) + lam2 * ca.SX.eye(3), ca.mtimes(H_sym.T, r_sym - m_sym))
    feedback_linearization = ca.Function("u_dls", [chi_sym, r_sym], [u_dls])

    chis, us = [chi_k], []
    for j in range(N):
        chi = chis[-1]
        z_dot = model.dynamics(chi, ca.DM.zeros(NU))[:3]  # the pose rates do not depend on u
        error = Z[:, j] - chi[:3]
        error[2] = ca.atan2(ca.sin(error[2]), ca.cos(error[2]))
        eta = Zdd[:, j] + ca.mtimes(KP, error) + ca.mtimes(KD, Zd[:, j] - z_dot)
        u = feedback_linearization(chi, eta)
        us.append(u)
        chis.append(model.rk4(chi, u, dt))
    X = ca.horzcat(*chis)
    Y = ca.horzcat(*[model.output(c, s) for c in chis])
    return ca.Function(
        "state_trajectory",
        [chi_k, Z, Zd, Zdd, s],
        [X, ca.horzcat(*us), Y],
        ["chi_k", "z_ref", "z_ref_dot", "z_ref_ddot", "s"],
        ["chi_ref", "u_ref", "y_ref"],
    )


def hermite_pose(x, coefficients, rate):
    """Pose, velocity and acceleration of one TabulatedReference interval at local position x.

    coefficients: the interval's 18 polynomial coefficients (power-major, then x, y, theta) as
    TabulatedReference.node_data gives them; rate = 1/h inside the reference, 0 where it is at rest.
    """
    c = ca.reshape(coefficients, 3, 6)  # column p: the coefficients of x^p
    powers = [ca.SX(1.0)]
    for _ in range(5):
        powers.append(powers[-1] * x)
    z = sum((c[:, p] * powers[p] for p in range(6)), ca.SX.zeros(3))
    z_dot = sum((p * c[:, p] * powers[p - 1] for p in range(1, 6)), ca.SX.zeros(3)) * rate
    z_ddot = sum((p * (p - 1) * c[:, p] * powers[p - 2] for p in range(2, 6)), ca.SX.zeros(3)) * rate**2
    return z, z_dot, z_ddot


def step_preparation_function(stg: ca.Function, horizon: int, n_wheels: int) -> ca.Function:
    """Everything the NMPC does before the backend runs (the timings' phase stg), as one function (one compiled call).

    (chi_k[6], x[N+1], coefficients[18 (N+1)], rate[N+1], s[n], ref_speed[n (N+1)], w_prev[nw], fraction)
        -> (p, w_ref, w_shift, z_0)

    It evaluates the tabulated reference at the N+1 nodes (`hermite_pose`), runs Algorithm 1 (`stg`),
    packs the OCP parameters p = (chi_k, y_ref, u_ref, s, ref_speed) (ref_speed: the reference's joint speeds
    at the nodes, node after node: nmpc.ReferenceJointSpeeds), and gives two linearisation points: the
    state trajectory itself (w_ref, when there is no previous plan) and the previous plan w_prev
    moved forward by `fraction` of a node interval (w_shift: linear interpolation between nodes, the
    last state extrapolated, the last input held, node 0 set to chi_k). z_0 is the reference pose now.
    """
    N = horizon
    chi_k = ca.SX.sym("chi_k", NX)
    x = ca.SX.sym("x", N + 1)
    coefficients = ca.SX.sym("coefficients", 18 * (N + 1))
    rate = ca.SX.sym("rate", N + 1)
    s = ca.SX.sym("s", n_wheels)
    ref_speed = ca.SX.sym("ref_speed", n_wheels * (N + 1))
    nw = NX * (N + 1) + NU * N
    w_prev = ca.SX.sym("w_prev", nw)
    fraction = ca.SX.sym("fraction")

    poses = [hermite_pose(x[j], coefficients[18 * j:18 * (j + 1)], rate[j]) for j in range(N + 1)]
    Z, Zd, Zdd = (ca.horzcat(*[pose[i] for pose in poses]) for i in range(3))
    X_ref, U_ref, Y_ref = stg(chi_k, Z, Zd, Zdd, s)
    p = ca.vertcat(chi_k, ca.vec(Y_ref), ca.vec(U_ref), s, ref_speed)
    w_ref = ca.vertcat(ca.vec(X_ref), ca.vec(U_ref))

    X = ca.reshape(w_prev[:NX * (N + 1)], NX, N + 1)
    U = ca.reshape(w_prev[NX * (N + 1):], NU, N)
    states = [chi_k] + [X[:, j] + fraction * (X[:, j + 1] - X[:, j]) for j in range(1, N)]
    states.append(X[:, N] + fraction * (X[:, N] - X[:, N - 1]))
    inputs = [U[:, j] + fraction * (U[:, j + 1] - U[:, j]) for j in range(N - 1)] + [U[:, N - 1]]
    w_shift = ca.vertcat(*states, *inputs)
    return ca.Function(
        "step_preparation",
        [chi_k, x, coefficients, rate, s, ref_speed, w_prev, fraction],
        [p, w_ref, w_shift, Z[:, 0]],
        ["chi_k", "x", "coefficients", "rate", "s", "ref_speed", "w_prev", "fraction"],
        ["p", "w_ref", "w_shift", "z_0"],
    )

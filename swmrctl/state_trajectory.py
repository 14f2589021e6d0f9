"""State trajectory generation by dynamic feedback linearization (paper Sect. III-C, Algorithm 1).

From the current state chi_k and the reference pose with its first and second time derivatives at
the N+1 NMPC nodes, it produces chi_ref_0..N (chi_ref_0 = chi_k) and u_ref_0..N-1 by rolling the
model forward under u = H^+(chi) (eta - m(chi)), eta = z_ref'' + K_P (z_ref - z) + K_D (z_ref' - z')
(NOTES.md errata 2-3), and the tracked outputs y(chi_ref_j) on the wheels' branches.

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

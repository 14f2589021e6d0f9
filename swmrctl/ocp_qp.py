"""The OCP's Gauss-Newton QP (docs/method.md, section 6.8), in Clarabel's form, for the sparse RTI backends.

At a point w_bar, in z = (delta_w, sigma):

    min 1/2 z'Pz + q'z  s.t.  A z + slack = b,  slack in {0}^n_eq x R_+^rest

with P = [2 J'J 0; 0 0], q = (2 J'R, rho 1), the equality rows first (J_h delta_w = -h), then the finite sides
of g and of the boxes on w, then sigma >= 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .ocp import OCP


@dataclass
class QpLayout:
    """Sparsity and cone layout of the Gauss-Newton QP in z = (delta_w, sigma), fixed per OCP."""

    function: ca.Function  # (w_bar, p) -> (P nonzeros, q, A nonzeros, b)
    P_shape: tuple[int, int]
    P_colind: np.ndarray
    P_row: np.ndarray
    A_shape: tuple[int, int]
    A_colind: np.ndarray
    A_row: np.ndarray
    n_eq: int  # first rows of A form the zero cone, the rest the nonnegative cone


def gauss_newton_qp(ocp: OCP) -> QpLayout:
    """The Gauss-Newton QP of `ocp` at w_bar, as one CasADi function of (w_bar, p) and its fixed layout."""
    w, p = ocp.w, ocp.p
    J = ca.jacobian(ocp.residual, w)
    r = ocp.residual
    Jh = ca.jacobian(ocp.equality, w)
    Jg = ca.jacobian(ocp.inequality, w)
    g = ocp.inequality
    ns = ocp.ng
    Z = lambda rr, cc: ca.SX(rr, cc)  # noqa: E731  structural zero block

    P = ca.blockcat([[2 * ca.mtimes(J.T, J), Z(ocp.nw, ns)], [Z(ns, ocp.nw), Z(ns, ns)]])
    P = ca.triu(P)
    q = ca.vertcat(2 * ca.mtimes(J.T, r), ca.DM.ones(ns) * ocp.settings.slack_penalty)

    upper = np.flatnonzero(np.isfinite(ocp.ubg))
    lower = np.flatnonzero(np.isfinite(ocp.lbg))
    E = ca.SX.eye(ns)
    blocks, rhs = [ca.horzcat(Jh, Z(Jh.shape[0], ns))], [-ocp.equality]
    blocks.append(ca.horzcat(Jg[upper.tolist(), :], -E[upper.tolist(), :]))
    rhs.append(ca.DM(ocp.ubg[upper]) - g[upper.tolist()])
    blocks.append(ca.horzcat(-Jg[lower.tolist(), :], -E[lower.tolist(), :]))
    rhs.append(g[lower.tolist()] - ca.DM(ocp.lbg[lower]))
    box_hi = np.flatnonzero(np.isfinite(ocp.ubw))
    box_lo = np.flatnonzero(np.isfinite(ocp.lbw))
    Iw = ca.SX.eye(ocp.nw)
    blocks.append(ca.horzcat(Iw[box_hi.tolist(), :], Z(box_hi.size, ns)))
    rhs.append(ca.DM(ocp.ubw[box_hi]) - w[box_hi.tolist()])
    blocks.append(ca.horzcat(-Iw[box_lo.tolist(), :], Z(box_lo.size, ns)))
    rhs.append(w[box_lo.tolist()] - ca.DM(ocp.lbw[box_lo]))
    blocks.append(ca.horzcat(Z(ns, ocp.nw), -E))
    rhs.append(ca.DM.zeros(ns))
    A = ca.vertcat(*blocks)
    b = ca.vertcat(*rhs)

    fn = ca.Function(
        "gauss_newton_qp", [w, p], [ca.vertcat(*P.nonzeros()), q, ca.vertcat(*A.nonzeros()), b]
    )
    sp_P, sp_A = P.sparsity(), A.sparsity()
    return QpLayout(
        function=fn,
        P_shape=(sp_P.size1(), sp_P.size2()),
        P_colind=np.array(sp_P.colind(), dtype=np.int64),
        P_row=np.array(sp_P.row(), dtype=np.int64),
        A_shape=(sp_A.size1(), sp_A.size2()),
        A_colind=np.array(sp_A.colind(), dtype=np.int64),
        A_row=np.array(sp_A.row(), dtype=np.int64),
        n_eq=int(Jh.shape[0]),
    )

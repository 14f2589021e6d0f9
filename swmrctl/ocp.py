"""The optimal control problem of Sect. III-D, written once, symbolically.

Every solver backend reads this object; none re-derives the model, the costs or the constraints.
The NLP in multiple-shooting form, with decision vector w = (chi_0..chi_N, u_0..u_{N-1}) and
parameters p = (chi_k, y_ref_0..y_ref_N, u_ref_0..u_ref_{N-1}, s_1..s_n, ref_speed_0..ref_speed_N), ref_speed_j
the planned reference's joint speeds at node j (the sign margins'):

    min  ||R(w, p)||^2 + rho * sum(sigma)
    s.t. h(w, p) = 0                                  initial state and dynamics chi_{j+1} = F(chi_j, u_j)
         lbg - sigma <= g(w, p) <= ubg + sigma,  sigma >= 0   wheel bounds and sign constraints (8), softened
         lbw <= w <= ubw                              a and omega_1 (plain boxes, kept hard)

R stacks the weighted residual of the tracked output y(chi) against y_ref (size n+5; the steering
rows measured across each wheel's reference axis, see SwmrModel.output_residual) at every node and
u - u_ref at every stage. The L1 penalty rho * sum(sigma) is exact: when the hard problem
is feasible and rho exceeds the multipliers, the soft problem has the same solution; when it is
not, every QP stays feasible.

The rows of g and the boxes are ocp_constraints'; the Gauss-Newton QP a sparse RTI backend solves is
ocp_qp's.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .interfaces import Bounds
from .model import NU, NX, SwmrModel
from .ocp_constraints import RowBlock, input_boxes, inequalities, reference_joint_speeds


@dataclass(frozen=True)
class OcpSettings:
    horizon: int
    dt: float
    control_period: float
    w_state: tuple[float, ...]  # n + 5 weights on y(chi)
    w_input: tuple[float, float, float]
    slack_penalty: float
    bound_margin: float  # the NMPC keeps this fraction inside every nonlinear wheel bound
    sign_epsilon: float  # |p_dot_iS| >= epsilon keeps every coordinating function regular


class OCP:
    """The OCP of one robot and one set of NMPC settings, built once; every backend reads it.

    Sizes: `n` wheels, horizon `N`, `ny` = n + 5 tracked outputs, `nw` = len(w), `np_` = len(p), `ng` = len(g).

    Symbols and expressions (CasADi SX): `w`, `p`; `residual` R(w, p); `equality` h(w, p); `inequality` g(w, p).

    Where each quantity sits, as index tables (fixed per OCP; nothing else may assume an order):

    - in w: `state_index` (N+1, NX), chi_j = w[state_index[j]]; `input_index` (N, NU), u_j = w[input_index[j]];
    - in p: `chi_k_index` (NX); `y_ref_index` (N+1, ny); `u_ref_index` (N, NU); `sign_index` (n), the s_i;
      `ref_speed_index` (N+1, n): each node's reference joint speeds (the sign margins',
      ocp_constraints.sign_margin); `v1_ref_index` (N+1): each node's reference v_1S, y_ref_index[:, n + 3];
    - in h: `equality_index` (N+1, NX): block 0 is chi_0 - chi_k, block j + 1 is chi_{j+1} - F(chi_j, u_j);
    - in g: `inequality_blocks`, one RowBlock per kind and stage or node (`rows_of(kind, node)`), and
      `inequality_kinds` (ng), each row's kind.

    Bounds: `lbg`, `ubg` on g (the wheel bounds shrunk by the bound margin; sign rows >= 0); `lbw`, `ubw` on w
    (a and omega_1 of every stage; infinite elsewhere). `commanded_rows`: the rows of g that bound what is
    commanded in this control period (stage 0's wheel bounds), with their hard limits `commanded_lo`, `commanded_hi`.
    """

    model: SwmrModel
    settings: OcpSettings
    bounds: Bounds
    n: int
    N: int
    ny: int
    nw: int
    np_: int
    ng: int
    w: ca.SX
    p: ca.SX
    state_index: np.ndarray
    input_index: np.ndarray
    chi_k_index: np.ndarray
    y_ref_index: np.ndarray
    u_ref_index: np.ndarray
    sign_index: np.ndarray
    ref_speed_index: np.ndarray
    v1_ref_index: np.ndarray
    residual: ca.SX
    equality: ca.SX
    equality_index: np.ndarray
    inequality: ca.SX
    inequality_blocks: tuple[RowBlock, ...]
    inequality_kinds: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    lbw: np.ndarray
    ubw: np.ndarray
    commanded_rows: np.ndarray
    commanded_lo: np.ndarray
    commanded_hi: np.ndarray

    def __init__(self, model: SwmrModel, settings: OcpSettings, bounds: Bounds):
        self.model, self.settings, self.bounds = model, settings, bounds
        m, st, N = model, settings, settings.horizon
        n = m.n
        if len(st.w_state) != n + 5:
            raise ValueError(f"w_state needs {n + 5} weights, got {len(st.w_state)}")
        self.n, self.N = n, N
        self.ny = ny = n + 5
        X = ca.SX.sym("X", NX, N + 1)
        U = ca.SX.sym("U", NU, N)
        x0 = ca.SX.sym("chi_k", NX)
        Yref = ca.SX.sym("y_ref", ny, N + 1)
        Uref = ca.SX.sym("u_ref", NU, N)
        s = ca.SX.sym("s", n)
        RefSpeed = ca.SX.sym("ref_speed", n, N + 1)
        # w = (vec X, vec U), p = (chi_k, vec Y_ref, vec U_ref, s, vec RefSpeed); vec stacks the columns (one node
        # each).
        self.w = ca.vertcat(ca.vec(X), ca.vec(U))
        self.p = ca.vertcat(x0, ca.vec(Yref), ca.vec(Uref), s, ca.vec(RefSpeed))
        self.nw, self.np_ = self.w.numel(), self.p.numel()
        self.state_index = np.arange(NX * (N + 1)).reshape(N + 1, NX)
        self.input_index = NX * (N + 1) + np.arange(NU * N).reshape(N, NU)
        self.chi_k_index = np.arange(NX)
        self.y_ref_index = NX + np.arange(ny * (N + 1)).reshape(N + 1, ny)
        self.u_ref_index = NX + ny * (N + 1) + np.arange(NU * N).reshape(N, NU)
        self.sign_index = NX + ny * (N + 1) + NU * N + np.arange(n)
        self.ref_speed_index = self.sign_index[-1] + 1 + np.arange(n * (N + 1)).reshape(N + 1, n)
        self.v1_ref_index = self.y_ref_index[:, n + 3]

        sqrt_wy = ca.DM(np.sqrt(np.asarray(st.w_state, dtype=float)))
        sqrt_wu = ca.DM(np.sqrt(np.asarray(st.w_input, dtype=float)))
        s0 = 2.0 * st.sign_epsilon  # below this reference joint speed a steering row fades out
        scales = [ca.sqrt(reference_joint_speeds(m, Yref[:, j]) ** 2 + s0**2) for j in range(N + 1)]
        residual = [sqrt_wy * m.output_residual(X[:, j], s, Yref[:, j], scales[j]) for j in range(N + 1)]
        residual += [sqrt_wu * (U[:, j] - Uref[:, j]) for j in range(N)]
        self.residual = ca.vertcat(*residual)

        equality = [X[:, 0] - x0]
        equality += [X[:, j + 1] - m.rk4(X[:, j], U[:, j], st.dt) for j in range(N)]
        self.equality = ca.vertcat(*equality)
        self.equality_index = np.arange(NX * (N + 1)).reshape(N + 1, NX)

        g = inequalities(m, bounds, X, U, s, Yref, RefSpeed, bound_margin=st.bound_margin,
                         control_period=st.control_period, sign_epsilon=st.sign_epsilon)
        self.inequality, self.inequality_blocks, self.inequality_kinds = g.expression, g.blocks, g.kinds
        self.ng = self.inequality.numel()
        self.lbg, self.ubg = g.lower, g.upper
        self.commanded_rows, self.commanded_lo, self.commanded_hi = g.commanded_rows, g.commanded_lo, g.commanded_hi
        self.lbw, self.ubw = input_boxes(bounds, st.bound_margin, self.nw, self.input_index)
        self._reference_speeds = ca.Function("reference_speeds", [Yref], [ca.horzcat(
            *[reference_joint_speeds(m, Yref[:, j]) for j in range(N + 1)])])

    def rows_of(self, kind: str, node: int) -> slice:
        """The rows of g of one kind at one stage (wheel bounds) or node (sign)."""
        (block,) = [b for b in self.inequality_blocks if b.kind == kind and b.node == node]
        return block.rows

    # ------------------------------------------------------------------ packing
    def pack_parameters(self, chi_k, y_ref, u_ref, signs, ref_speeds=None) -> np.ndarray:
        """y_ref: (N+1, n+5), u_ref: (N, 3), ref_speeds: (N+1, n) -> p. Without `ref_speeds`, y_ref's own joint
        speeds."""
        p = np.empty(self.np_)
        p[self.chi_k_index] = chi_k
        p[self.y_ref_index] = y_ref
        p[self.u_ref_index] = u_ref
        p[self.sign_index] = signs
        if ref_speeds is None:
            ref_speeds = np.asarray(self._reference_speeds(np.asarray(y_ref, float).T)).T
        p[self.ref_speed_index] = ref_speeds
        return p

    def pack(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """states (N+1, 6), inputs (N, 3) -> w."""
        w = np.empty(self.nw)
        w[self.state_index] = states
        w[self.input_index] = inputs
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """w -> states (N+1, 6), inputs (N, 3)."""
        w = np.asarray(w)
        return w[self.state_index], w[self.input_index]

    # ------------------------------------------------------------------ derived functions
    def functions(self) -> dict[str, ca.Function]:
        """Numeric residual, equality and inequality functions of (w, p)."""
        return {
            "residual": ca.Function("residual", [self.w, self.p], [self.residual]),
            "equality": ca.Function("equality", [self.w, self.p], [self.equality]),
            "inequality": ca.Function("inequality", [self.w, self.p], [self.inequality]),
        }

    def commanded_excess(self) -> ca.Function:
        """(w, p) -> how far the first period's wheel commands exceed the hard limits (<= 0: within)."""
        g0 = self.inequality[self.commanded_rows.tolist()]
        excess = ca.fmax(g0 - ca.DM(self.commanded_hi), ca.DM(self.commanded_lo) - g0)
        return ca.Function("commanded_excess", [self.w, self.p], [ca.mmax(excess)])

"""Condensed real-time iteration with DAQP: one Gauss-Newton step per control step, as a dense QP.

The same Gauss-Newton QP as `clarabel-rti`, with the states eliminated: the linearised dynamics
delta_chi_{j+1} = A_j delta_chi_j + B_j delta_u_j - h_{j+1} (h the shooting defects, delta_chi_0 = -h_0,
0 when node 0 is the measured state) give delta_w = M delta_u + m, so the QP lives in the input
increments and the slacks only:

    min 1/2 du' H du + f' du + rho 1'sigma + eps/2 |sigma|^2
    s.t. lbg - g_hat - sigma <= C du <= ubg - g_hat + sigma,  sigma >= 0,  box on u

The condensing is numeric: one compiled CasADi function of (w_bar, p), whose code does not grow with
the horizon (solvers/stage_blocks.py), gives every stage's blocks (A_j, B_j, h, the Gauss-Newton cost
blocks Rx'Rx, Ru'Rx, Ru'Ru, Rx'r, Ru'r of every node, and each inequality row's gradient in its node's
state and input); a small C routine (condense.c) forms H, f, the bounds and m from them in O(N^2)
flops, factors H = L'L and writes the QP in v = L du (identity Hessian, rows C L^-1, delta_w = M v + m).
(Expanding the condensed QP symbolically instead gives an expression, and a gcc time, growing as N^2:
226 s at N = 40.)
DAQP (a dual active-set solver) solves the small dense QP, warm-started with the previous active
set. The slacks are DAQP's own soft constraints, so the QP has only the 3N input increments as
variables; the tiny eps keeps the slack subproblem strictly convex, and the L1 term stays exact
(its gradient rho dominates eps * sigma near sigma = 0).
"""

from __future__ import annotations

import ctypes
import math
import time
from pathlib import Path

import daqp
import numpy as np

from swmrctl.compiled import BufferedFunction, compile_function, shared_library
from swmrctl.model import NU, NX
from swmrctl.ocp import OCP

from .base import Backend, Solution
from .stage_blocks import BLOCKS, stage_blocks_function

SLACK_CURVATURE = 1e-3

class _CondenseData(ctypes.Structure):
    _fields_ = [("N", ctypes.c_int), ("ng", ctypes.c_int), ("nb", ctypes.c_int), ("row_node", ctypes.c_void_p),
                ("box", ctypes.c_void_p)] + [
        (name, ctypes.c_void_p) for name in (*BLOCKS, "lbg", "ubg", "lbu", "ubu", "u_bar", "M", "m", "H", "f",
                                             "lower", "upper", "Z", "L", "A_v", "f_v", "lower_v", "upper_v",
                                             "node_order", "v", "w_guess", "w", "slack")
    ]


FLAGS = ("-O3",)


def _condense_library():
    """condense.c's functions (condense, factor, recover), compiled once; None without a C compiler."""
    source = (Path(__file__).with_name("condense.c")).read_bytes()
    library = shared_library("condense", source, FLAGS)
    if library is None:
        return None
    lib = ctypes.CDLL(str(library))
    for fn in (lib.swmrctl_condense, lib.swmrctl_factor, lib.swmrctl_recover):
        fn.argtypes, fn.restype = [ctypes.POINTER(_CondenseData)], ctypes.c_int
    return lib


def condense_numpy(N: int, row_node: np.ndarray, b: dict, lbg, ubg, lbu, ubu, u_bar, out: dict) -> None:
    """condense.c's computation in numpy (where no C compiler is found): the same outputs, in place."""
    nu = NU * N
    A, B = b["A"].reshape(N, NX, NX), b["B"].reshape(N, NX, NU)
    h = b["h"].reshape(N + 1, NX)
    Qxx, Qux = b["Qxx"].reshape(N + 1, NX, NX), b["Qux"].reshape(N, NU, NX)
    Quu, qx, qu = b["Quu"].reshape(N, NU, NU), b["qx"].reshape(N + 1, NX), b["qu"].reshape(N, NU)
    Gx, Gu = b["Gx"].reshape(-1, NX), b["Gu"].reshape(-1, NU)
    M, m = out["M"], out["m"]
    G = M[:NX * (N + 1)].reshape(N + 1, NX, nu)
    c = m[:NX * (N + 1)].reshape(N + 1, NX)
    G[0], c[0] = 0.0, -h[0]
    for j in range(N):
        G[j + 1] = A[j] @ G[j]
        G[j + 1][:, NU * j:NU * (j + 1)] = B[j]
        c[j + 1] = A[j] @ c[j] - h[j + 1]
    m[NX * (N + 1):] = 0.0
    H, f = out["H"], out["f"]
    Z, z = Qxx[N] @ G[N], Qxx[N] @ c[N] + qx[N]
    for j in range(N - 1, -1, -1):
        rows = slice(NU * j, NU * (j + 1))
        H[rows] = B[j].T @ Z + Qux[j] @ G[j]
        H[rows, rows] += Quu[j]
        f[rows] = 2.0 * (B[j].T @ z + Qux[j] @ c[j] + qu[j])
        Z, z = Qxx[j] @ G[j] + A[j].T @ Z, Qxx[j] @ c[j] + qx[j] + A[j].T @ z
    lower_triangle = np.tril(H)
    H[:] = 2.0 * (lower_triangle + np.tril(H, -1).T)
    g_hat = b["g"] + np.einsum("ra,ra->r", Gx, c[row_node])
    out["lower"][:nu], out["upper"][:nu] = lbu - u_bar, ubu - u_bar
    out["lower"][nu:], out["upper"][nu:] = lbg - g_hat, ubg - g_hat


def factor_numpy(N: int, row_node: np.ndarray, b: dict, box: np.ndarray, out: dict) -> bool:
    """condense.c's factor in numpy, after condense_numpy: H = L'L (L lower triangular), X = L^-1; out's M in v
    (the state rows G_j X, the input rows X), A_v (X's rows at `box`, then C X) and f_v = X'f in place; False where
    H is not positive definite."""
    nu = NU * N
    try:
        flipped = np.linalg.cholesky(out["H"][::-1, ::-1])
    except np.linalg.LinAlgError:
        return False
    X = np.linalg.inv(flipped[::-1, ::-1].T)
    M, A_v = out["M"], out["A_v"]
    G = M[:NX * (N + 1)].reshape(N + 1, NX, nu)
    Gx, Gu = b["Gx"].reshape(-1, NX), b["Gu"].reshape(-1, NU)
    C = np.einsum("ra,rak->rk", Gx, G[row_node])  # the rows in du
    for r, n in enumerate(row_node):
        if n < N:
            C[r, NU * n:NU * (n + 1)] = Gu[r]
    G[:] = G @ X
    M[NX * (N + 1):] = X
    A_v[:box.size] = X[box]
    A_v[box.size:] = C @ X
    out["f_v"][:] = X.T @ out["f"]
    return True


SOFT = 8  # DAQP's sense flag: a constraint it may violate at a price


class DaqpRti(Backend):
    name = "daqp-rti"
    kind = "RTI"

    def __init__(self, ocp: OCP):
        super().__init__(ocp)
        N = ocp.N
        fn, self.row_node = stage_blocks_function(ocp)
        self._blocks = BufferedFunction(compile_function(fn, ("-O1",)))
        nu, ng, nw = NU * N, ocp.ng, ocp.nw
        self.nu, self.ng = nu, ng
        self.u_index = ocp.input_index.ravel()  # u_0, u_1, ...: the order of du
        # condense.c's M and m hold delta_w = M v + m in node order (chi_0 .. chi_N, then u_0 .. u_{N-1});
        # this takes them to the OCP's layout of w.
        self._node_order = np.concatenate([ocp.state_index.ravel(), self.u_index]).astype(np.int32)
        self._w_of = np.argsort(self._node_order)
        self._bounds = (ocp.lbg.copy(), ocp.ubg.copy(), ocp.lbw[self.u_index].copy(), ocp.ubw[self.u_index].copy())
        self._u_bar = np.zeros(nu)
        # The condensed QP's arrays, in DAQP's layout: DAQP keeps pointers to them, and every step
        # rewrites them in place before `update` tells it what changed.
        self._H, self._f = np.zeros((nu, nu)), np.zeros(nu)
        self._M, self._m = np.zeros((nw, nu)), np.zeros(nw)
        self._lower, self._upper = np.zeros(nu + ng), np.zeros(nu + ng)
        # DAQP solves the QP in v = L du (H = L'L): identity Hessian, rows A_v v = the finite input
        # boxes (hard), then every softened row C du in [lo, hi]; see condense.c's factor.
        self.box = np.flatnonzero(np.isfinite(self._bounds[2]) | np.isfinite(self._bounds[3])).astype(np.int32)
        nb = self.box.size
        self._H_v, self._f_v, self._A_v = np.eye(nu), np.zeros(nu), np.zeros((nb + ng, nu))
        self._lower_v, self._upper_v = np.zeros(nb + ng), np.zeros(nb + ng)
        self._rows_v, self._lower_rows, self._upper_rows = self._A_v[nb:], self._lower_v[nb:], self._upper_v[nb:]
        self._out = {"M": self._M, "m": self._m, "H": self._H, "f": self._f, "lower": self._lower,
                     "upper": self._upper, "A_v": self._A_v, "f_v": self._f_v}
        self._lib = _condense_library()
        if self._lib is not None:
            arrays = dict(zip(BLOCKS, self._blocks.outputs))
            self._v, self._w_guess, self._w, self._slack = np.zeros(nu), np.zeros(nw), np.zeros(nw), np.zeros(ng)
            arrays.update(zip(("lbg", "ubg", "lbu", "ubu"), self._bounds), u_bar=self._u_bar, Z=np.zeros((2 * NX, nu)),
                          L=np.zeros((nu, nu)), row_node=self.row_node, box=self.box, lower_v=self._lower_v,
                          upper_v=self._upper_v, node_order=self._node_order, v=self._v, w_guess=self._w_guess,
                          w=self._w, slack=self._slack, **self._out)
            self._arrays = arrays  # the C side holds their addresses
            self._data = _CondenseData(N, ng, nb, *[arrays[name].ctypes.data for name, _ in _CondenseData._fields_[3:]])
            self._data_ref = ctypes.byref(self._data)
        self.sense = np.zeros(nb + ng, dtype=np.int32)
        self.sense[nb:] = SOFT
        self.model = daqp.Model()
        self._ready = False

    def _condensed_qp(self, w_guess: np.ndarray, p: np.ndarray) -> bool:
        """The condensed QP at (w_guess, p), in du (H, f, bounds) and in v (A_v, f_v, M, m); False: H not
        definite."""
        outputs = self._blocks(w_guess, p)
        self._u_bar[:] = w_guess[self.u_index]
        nb = self.box.size
        if self._lib is not None:
            self._lib.swmrctl_condense(self._data_ref)
            definite = self._lib.swmrctl_factor(self._data_ref) == 0
        else:
            blocks = dict(zip(BLOCKS, outputs))
            condense_numpy(self.ocp.N, self.row_node, blocks, *self._bounds, self._u_bar, self._out)
            definite = factor_numpy(self.ocp.N, self.row_node, blocks, self.box, self._out)
            self._lower_v[:nb], self._upper_v[:nb] = self._lower[self.box], self._upper[self.box]
            self._lower_rows[:], self._upper_rows[:] = self._lower[self.nu:], self._upper[self.nu:]
        return definite

    def _recovered(self, v: np.ndarray, w_guess: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(w, slack) of DAQP's solution v: w = w_guess + M v + m in the OCP's layout, each row's slack; None
        where v is not finite."""
        if self._lib is not None:
            self._v[:] = v
            self._w_guess[:] = w_guess
            if self._lib.swmrctl_recover(self._data_ref):
                return None
            return self._w.copy(), self._slack.copy()
        if not math.isfinite(v.dot(v)):  # a NaN or inf anywhere makes the dot one
            return None
        delta = self._M @ v
        delta += self._m
        w = delta[self._w_of]
        w += w_guess
        row = self._rows_v @ v
        slack = np.maximum(row - self._upper_rows, self._lower_rows - row)
        np.maximum(slack, 0.0, out=slack)
        return w, slack

    def _setup(self):
        self.model.setup(self._H_v, self._f_v, self._A_v, self._upper_v, self._lower_v, self.sense)
        # Each soft row pays rho * violation in its own units (exact L1, as in the OCP) plus a
        # vanishing quadratic term that a dual active-set method needs. (DAQP's global w_soft
        # setting would weigh row-normalised violations instead, i.e. a different OCP.)
        m = self.sense.size
        linear = np.full(m, self.ocp.settings.slack_penalty)
        reciprocal_quadratic = np.full(m, 1.0 / SLACK_CURVATURE)
        self.model.soft_weights(rho_l=reciprocal_quadratic, rho_u=reciprocal_quadratic, w_l=linear, w_u=linear)
        self._ready = True

    def reset(self) -> None:
        """A new model and no active set: the warm start is within one Moving phase only."""
        self.sense[:] = 0
        self.model = daqp.Model()
        self._ready = False

    def solve(self, w_guess: np.ndarray, p: np.ndarray) -> Solution:
        t0 = time.perf_counter()
        definite = self._condensed_qp(w_guess, p)
        t1 = time.perf_counter()
        if not definite:
            return Solution(w_guess, np.zeros(self.ng), False, "Hessian not positive definite", (t1 - t0) * 1e3, 0.0)
        if not self._ready:
            self._setup()
        else:  # the same arrays, new contents (the Hessian stays the identity)
            self.model.update(f=self._f_v, A=self._A_v, bupper=self._upper_v, blower=self._lower_v)
        v, _, exitflag, info = self.model.solve()
        t2 = time.perf_counter()
        recovered = self._recovered(v, w_guess) if exitflag > 0 else None
        ok = recovered is not None
        w, slack = recovered if ok else (w_guess, np.zeros(self.ng))
        return Solution(w, slack, ok, f"daqp exit flag {exitflag}", (t1 - t0) * 1e3, (t2 - t1) * 1e3,
                        int(info.get("iterations", 1)))

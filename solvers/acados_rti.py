"""The paper's solver: acados SQP_RTI with HPIPM, on the same OCP, one real-time iteration per call.

acados wants the OCP stage by stage: x_{j+1} = F(x_j, u_j), a nonlinear least-squares cost
||y(x_j, u_j, p_j)||^2 and constraints lh <= h(x_j, u_j, p_j) <= uh, with one expression for every
stage 0..N-1 and one for the terminal node. These are cut out of the OCP's own expressions
(`StageForms`): each row of its residual and of its inequalities is assigned to the one node it
depends on and rewritten in that node's variables and the stage's parameters
p_j = (y_ref_j, u_ref_j, s, ref_speed_j, first); F is read off its dynamics rows chi_{j+1} - F(chi_j, u_j).
The first stage bounds what is commanded in the current control period with other expressions
than the later stages, so acados' stage expression switches on the parameter `first`. Before use,
the cut is checked against the OCP's own functions at a random point.

The softened rows get L1 slacks (acados' zl = zu = rho, Zl = Zu = 0), the OCP's exact penalty;
acados has a lower and an upper slack per row where the OCP has one, which changes nothing since a
row can exceed only one of its bounds. The discrete dynamics make the shooting intervals' lengths
irrelevant except as a weight acados puts on each stage cost: they are 1 so the cost is the OCP's.

The generated C code is compiled once per OCP into the user cache folder, keyed by a hash of the
stage expressions, bounds and options, and reused from there.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import hashlib
import importlib.metadata
import io
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from swmrctl.compiled import cache_dir
from swmrctl.model import NU, NX
from swmrctl.ocp import OCP

from . import BackendUnavailable
from .acados_setup import prepare
from .base import Backend, Solution

# Stands for an absent bound (one-sided rows). The rows are speeds [m/s] or steering rates [rad/s]
# of the order of 1, so 1e3 is never reached. acados' own 1e9 is not masked out by this release:
# measured, HPIPM then stops at its iteration limit short of a 1e-8 tolerance (100 iterations
# instead of ~9, ten times slower).
NO_BOUND = 1e3

OPTIONS = {
    "nlp_solver_type": "SQP_RTI",
    "qp_solver": "PARTIAL_CONDENSING_HPIPM",
    "hessian_approx": "GAUSS_NEWTON",
    "integrator_type": "DISCRETE",
    "hpipm_mode": "SPEED",  # measured on the MPO-700 OCP: 6 iterations instead of 9, half the time, same answer
    "qp_solver_iter_max": 100,
    "qp_solver_tol_stat": 1e-8,  # as tight as Clarabel's, so that the RTI backends agree
    "qp_solver_tol_eq": 1e-8,
    "qp_solver_tol_ineq": 1e-8,
    "qp_solver_tol_comp": 1e-8,
    "print_level": 0,
}


_SUCCESS = 0
_STATUS = {1: "failed (not a number in the iterate)", 2: "iteration limit", 3: "step too small", 4: "QP not solved"}


@dataclass
class StageForms:
    """The OCP, stage by stage, as acados reads it."""

    x: ca.SX
    u: ca.SX
    p: ca.SX  # stage parameters (y_ref_j, u_ref_j, s, ref_speed_j, first)
    dynamics: ca.SX  # F(x, u)
    cost: ca.SX  # residual rows of stages 0..N-1
    cost_terminal: ca.SX
    path: ca.SX  # h of stages 0..N-1 (switching on `first`)
    path_terminal: ca.SX
    lh: np.ndarray  # (N, nh) bounds of every stage's h
    uh: np.ndarray
    lh_terminal: np.ndarray
    uh_terminal: np.ndarray
    rows: list[np.ndarray]  # per node: the OCP's inequality rows that h's first rows are
    lbu: np.ndarray
    ubu: np.ndarray
    idxbu: np.ndarray


class _Cut:
    """Where each node's variables and each stage's parameters sit in the OCP's w and p."""

    def __init__(self, ocp: OCP):
        N, ny, n = ocp.N, ocp.ny, ocp.n
        self.ocp, self.N = ocp, N
        # The OCP's own index tables of w and p.
        self.ix, self.iu = ocp.state_index, ocp.input_index
        self.i_yref, self.i_uref, self.i_s = ocp.y_ref_index, ocp.u_ref_index, ocp.sign_index
        self.i_ref_speed = ocp.ref_speed_index
        self.node_of = np.full(ocp.nw, -1)
        for j in range(N + 1):
            self.node_of[self.ix[j]] = j
            if j < N:
                self.node_of[self.iu[j]] = j
        self.x = ca.SX.sym("x", NX)
        self.u = ca.SX.sym("u", NU)
        self.yref = ca.SX.sym("y_ref", ny)
        self.uref = ca.SX.sym("u_ref", NU)
        self.s = ca.SX.sym("s", n)
        self.ref_speed = ca.SX.sym("ref_speed", n)
        self.first = ca.SX.sym("first")
        self.p = ca.vertcat(self.yref, self.uref, self.s, self.ref_speed, self.first)

    def stage_parameters(self, p: np.ndarray) -> np.ndarray:
        """(N+1, np) acados stage parameters from the OCP's p."""
        N = self.N
        out = np.zeros((N + 1, self.p.numel()))
        ny = self.yref.numel()
        out[:, :ny] = p[self.i_yref]
        out[:N, ny:ny + NU] = p[self.i_uref]
        n = self.s.numel()
        out[:, ny + NU:ny + NU + n] = p[self.i_s]
        out[:, ny + NU + n:-1] = p[self.i_ref_speed]
        out[0, -1] = 1.0
        return out

    def rows_by_node(self, expr: ca.SX, constant_rows: bool = False) -> list[np.ndarray]:
        """For every node j, the rows of expr that depend on node j's variables (and on no other node's).

        constant_rows: rows that depend on no variable are left out (a cost row weighted 0 is such
        a row: it does not change the minimiser); otherwise they are an error, like rows coupling nodes.
        """
        rows, cols = (np.asarray(v) for v in ca.jacobian(expr, self.ocp.w).sparsity().get_triplet())
        nodes = [set() for _ in range(expr.numel())]
        for r, c in zip(rows, cols):
            nodes[r].add(int(self.node_of[c]))
        if any(len(k) > 1 or (not k and not constant_rows) for k in nodes):
            raise ValueError("an OCP row couples several nodes or depends on none: acados needs stage-wise rows")
        node = np.array([k.pop() if k else -1 for k in nodes])
        return [np.flatnonzero(node == j) for j in range(self.N + 1)]

    def at_stage(self, expr: ca.SX, j: int) -> ca.SX:
        """expr (rows of stage j only) in the stage's variables x, u and parameters p."""
        ocp = self.ocp
        w = [ca.SX(0)] * ocp.nw
        for k, i in enumerate(self.ix[j]):
            w[i] = self.x[k]
        if j < self.N:
            for k, i in enumerate(self.iu[j]):
                w[i] = self.u[k]
        p = [ca.SX(0)] * ocp.np_
        for k, i in enumerate(self.i_yref[j]):
            p[i] = self.yref[k]
        if j < self.N:
            for k, i in enumerate(self.i_uref[j]):
                p[i] = self.uref[k]
        for k, i in enumerate(self.i_s):
            p[i] = self.s[k]
        for k, i in enumerate(self.i_ref_speed[j]):
            p[i] = self.ref_speed[k]
        return ca.substitute([expr], [ocp.w, ocp.p], [ca.vertcat(*w), ca.vertcat(*p)])[0]


def _finite(v: np.ndarray) -> np.ndarray:
    return np.clip(v, -NO_BOUND, NO_BOUND)


def stage_forms(ocp: OCP, cut: _Cut) -> StageForms:
    N = ocp.N
    res_rows = cut.rows_by_node(ocp.residual, constant_rows=True)
    ineq_rows = cut.rows_by_node(ocp.inequality)
    cost = cut.at_stage(ocp.residual[res_rows[0].tolist()], 0)
    cost_terminal = cut.at_stage(ocp.residual[res_rows[N].tolist()], N)
    # Dynamics rows of stage j are chi_{j+1} - F(chi_j, u_j); chi_{j+1} is not a stage-j variable,
    # so at_stage sets it to 0 and leaves -F.
    dynamics = -cut.at_stage(ocp.equality[ocp.equality_index[1].tolist()], 0)

    first_rows = ineq_rows[0]
    later_rows = ineq_rows[1] if N > 1 else first_rows
    m0 = first_rows.size
    kinds = ocp.inequality_kinds
    if later_rows.size < m0 or not np.array_equal(kinds[first_rows], kinds[later_rows[:m0]]):
        raise ValueError("the first stage's constraints are not a prefix of the later stages': acados needs one h")
    h0 = cut.at_stage(ocp.inequality[first_rows.tolist()], 0)
    h1 = cut.at_stage(ocp.inequality[later_rows.tolist()], 1) if N > 1 else h0
    f = cut.first
    # At the first stage the later stages' extra rows are 0, inside the bounds [-1, 1] set there.
    path = ca.vertcat(f * h0 + (1 - f) * h1[:m0], (1 - f) * h1[m0:])
    path_terminal = cut.at_stage(ocp.inequality[ineq_rows[N].tolist()], N)

    nh = later_rows.size
    lh, uh = np.empty((N, nh)), np.empty((N, nh))
    for j in range(N):
        rows = ineq_rows[j]
        lh[j, : rows.size], uh[j, : rows.size] = ocp.lbg[rows], ocp.ubg[rows]
        lh[j, rows.size:], uh[j, rows.size:] = -1.0, 1.0
    iu0 = cut.iu[0]
    if np.isfinite(np.concatenate([ocp.lbw[cut.ix.ravel()], ocp.ubw[cut.ix.ravel()]])).any():
        raise ValueError("the OCP bounds states directly: acados-rti maps input boxes only")
    idxbu = np.flatnonzero(np.isfinite(ocp.lbw[iu0]) | np.isfinite(ocp.ubw[iu0]))
    forms = StageForms(
        cut.x, cut.u, cut.p, dynamics, cost, cost_terminal, path, path_terminal,
        _finite(lh), _finite(uh), _finite(ocp.lbg[ineq_rows[N]]), _finite(ocp.ubg[ineq_rows[N]]),
        ineq_rows, _finite(ocp.lbw[iu0[idxbu]]), _finite(ocp.ubw[iu0[idxbu]]), idxbu,
    )
    _check(ocp, cut, forms, res_rows, ineq_rows)
    return forms


def _check(ocp: OCP, cut: _Cut, forms: StageForms, res_rows, ineq_rows) -> None:
    """The stage forms reproduce the OCP's residual, dynamics and constraints at a random point."""
    rng = np.random.default_rng(0)
    w = rng.uniform(-1, 1, ocp.nw)
    p = rng.uniform(-1, 1, ocp.np_)
    p[cut.i_s] = rng.choice([-1.0, 1.0], ocp.n)
    ref = ocp.functions()
    R = np.asarray(ref["residual"](w, p)).ravel()
    H = np.asarray(ref["equality"](w, p)).ravel()
    G = np.asarray(ref["inequality"](w, p)).ravel()
    P = cut.stage_parameters(p)
    args = [forms.x, forms.u, forms.p]
    cost = ca.Function("cost", args, [forms.cost])
    path = ca.Function("path", args, [forms.path])
    dyn = ca.Function("dynamics", args, [forms.dynamics])
    cost_e = ca.Function("cost_e", args, [forms.cost_terminal])
    path_e = ca.Function("path_e", args, [forms.path_terminal])
    N, err = ocp.N, 0.0
    for j in range(N + 1):
        x, u = w[cut.ix[j]], (w[cut.iu[j]] if j < N else np.zeros(NU))
        if j < N:
            err = max(err, np.abs(np.asarray(cost(x, u, P[j])).ravel() - R[res_rows[j]]).max())
            h = np.asarray(path(x, u, P[j])).ravel()
            err = max(err, np.abs(h[: ineq_rows[j].size] - G[ineq_rows[j]]).max())
            nxt = w[cut.ix[j + 1]] - np.asarray(dyn(x, u, P[j])).ravel()
            err = max(err, np.abs(nxt - H[ocp.equality_index[j + 1]]).max())
        else:
            err = max(err, np.abs(np.asarray(cost_e(x, u, P[j])).ravel() - R[res_rows[j]]).max())
            err = max(err, np.abs(np.asarray(path_e(x, u, P[j])).ravel() - G[ineq_rows[j]]).max())
    if not err < 1e-9:
        raise ValueError(f"the OCP is not the same at every stage (stage forms differ by {err:.2e}): acados needs that")


def _describe(ocp: OCP, forms: StageForms, name: str, folder: Path):
    from acados.acados_template import AcadosModel, AcadosOcp

    N, rho = ocp.N, ocp.settings.slack_penalty
    model = AcadosModel()
    model.name = name
    model.x, model.u, model.p = forms.x, forms.u, forms.p
    model.disc_dyn_expr = forms.dynamics
    model.cost_y_expr = forms.cost
    model.cost_y_expr_e = forms.cost_terminal
    model.con_h_expr = forms.path
    model.con_h_expr_e = forms.path_terminal

    d = AcadosOcp()
    d.model = model
    d.dims.N = N
    ny, ny_e = forms.cost.numel(), forms.cost_terminal.numel()
    nh, nh_e = forms.path.numel(), forms.path_terminal.numel()
    d.cost.cost_type = d.cost.cost_type_e = "NONLINEAR_LS"
    d.cost.W, d.cost.W_e = 2.0 * np.eye(ny), 2.0 * np.eye(ny_e)  # acados' 1/2 y'Wy is the OCP's ||R||^2
    d.cost.yref, d.cost.yref_e = np.zeros(ny), np.zeros(ny_e)
    d.constraints.constr_type = d.constraints.constr_type_e = "BGH"
    d.constraints.x0 = np.zeros(NX)
    d.constraints.idxbu = forms.idxbu
    d.constraints.lbu, d.constraints.ubu = forms.lbu, forms.ubu
    d.constraints.lh, d.constraints.uh = forms.lh[-1], forms.uh[-1]
    d.constraints.lh_e, d.constraints.uh_e = forms.lh_terminal, forms.uh_terminal
    d.constraints.idxsh, d.constraints.idxsh_e = np.arange(nh), np.arange(nh_e)
    d.cost.zl = d.cost.zu = rho * np.ones(nh)
    d.cost.Zl = d.cost.Zu = np.zeros(nh)
    d.cost.zl_e = d.cost.zu_e = rho * np.ones(nh_e)
    d.cost.Zl_e = d.cost.Zu_e = np.zeros(nh_e)
    d.parameter_values = np.zeros(forms.p.numel())
    for key, value in OPTIONS.items():
        setattr(d.solver_options, key, value)
    d.solver_options.tf = float(N)  # unit intervals: see the module's docstring
    d.code_export_directory = str(folder / "c_generated_code")
    return d


def _key(forms: StageForms, acados_root: Path) -> str:
    h = hashlib.sha256(str(acados_root).encode())  # the generated code links against that installation
    args = [forms.x, forms.u, forms.p]
    for e in (forms.dynamics, forms.cost, forms.cost_terminal, forms.path, forms.path_terminal):
        h.update(ca.Function("f", args, [e]).serialize().encode())
    for a in (forms.lh, forms.uh, forms.lh_terminal, forms.uh_terminal, forms.lbu, forms.ubu, forms.idxbu):
        h.update(np.ascontiguousarray(a, float).tobytes())
    h.update(json.dumps(OPTIONS, sort_keys=True).encode())
    for package in ("comma-deps-acados", "casadi"):
        h.update(importlib.metadata.version(package).encode())
    return h.hexdigest()[:16]


@contextlib.contextmanager
def _captured():
    """Collect what acados' generator, t_renderer and make print (file descriptors 1 and 2)."""
    with tempfile.TemporaryFile(mode="w+") as sink, contextlib.redirect_stdout(io.StringIO()) as py:
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield lambda: (py.getvalue() + (sink.seek(0) or sink.read()))[-1000:]
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


def _solver(ocp: OCP, forms: StageForms):
    """The compiled acados solver of this OCP, from the cache or generated and built into it."""
    from acados.acados_template import AcadosOcpSolver

    key = _key(forms, prepare())
    folder = cache_dir().parent / "acados" / key
    folder.mkdir(parents=True, exist_ok=True)
    description = _describe(ocp, forms, f"swmr_{key}", folder)
    json_file = str(folder / "ocp.json")
    done = folder / "complete"
    with open(folder / "lock", "w") as lock, _captured() as output:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another process may be building the same solver
        try:
            if done.exists():
                try:
                    return AcadosOcpSolver(description, json_file=json_file, build=False, generate=False, verbose=False)
                except OSError:  # a corrupt or truncated entry: build it again
                    done.unlink()
            shutil.rmtree(description.code_export_directory, ignore_errors=True)  # left by a failed build
            solver = AcadosOcpSolver(description, json_file=json_file)  # make prints into _captured
            done.touch()
            return solver
        except Exception as exc:
            raise BackendUnavailable(f"solver 'acados-rti' could not be built here: {exc}\n{output()}") from exc


class _Interface:
    """acados' C interface, called directly through ctypes on fixed buffers.

    The template's Python wrapper declares the C types and checks the sizes again on every call,
    ~8 us each, some 4 (N + 1) calls per control step: more than the QP itself. Here every buffer's
    address is taken once, and a call costs 0.66 us. acados' Cython wrapper (`AcadosOcpSolverCython`,
    built with Cython 3.3 against the same generated solver) was measured the same way at 0.66 us a
    call (set and get of every stage, N = 40: 188 us both) and the same step time at N = 5 and 40,
    for some 30 s more of first build: this path is acados' interface at its fastest from Python.
    """

    def __init__(self, solver, N: int, nh: int, nh_e: int, n_p: int):
        self.owner = solver  # holds the C memory the pointers below point into
        lib, name = solver.shared_lib, solver.model_name
        ptr, i32 = ctypes.c_void_p, ctypes.c_int
        self._set_out, self._get_out = lib.ocp_nlp_out_set, lib.ocp_nlp_out_get
        self._set_bound, self._get = lib.ocp_nlp_constraints_model_set, lib.ocp_nlp_get
        for fn in (self._set_out, self._get_out, self._set_bound):
            fn.argtypes = [ptr, ptr, ptr, i32, ctypes.c_char_p, ptr]
        self._get.argtypes = [ptr, ptr, ctypes.c_char_p, ptr]
        self._set_p = getattr(lib, f"{name}_acados_update_params")
        self._set_p.argtypes = [ptr, i32, ptr, i32]
        self._solve = getattr(lib, f"{name}_acados_solve")
        self._solve.argtypes, self._solve.restype = [ptr], i32
        self._reset = getattr(lib, f"{name}_acados_reset")
        self._reset.argtypes, self._reset.restype = [ptr, i32], i32
        self._nlp = (solver.nlp_config, solver.nlp_dims)
        self._in, self._out = solver.nlp_in, solver.nlp_out
        self._solver, self._capsule = solver.nlp_solver, solver.capsule
        self.N, self.n_p = N, n_p
        # inputs and outputs, and the address of every stage's row in them
        self.x_in, self.u_in, self.p_in = np.zeros((N + 1, NX)), np.zeros((N, NU)), np.zeros((N + 1, n_p))
        self.x, self.u = np.zeros((N + 1, NX)), np.zeros((N, NU))
        self.sl, self.su = np.zeros(N * nh + nh_e), np.zeros(N * nh + nh_e)
        self.chi = np.zeros(NX)
        rows = lambda a: [r.ctypes.data for r in a]  # noqa: E731
        self._ax_in, self._au_in, self._ap_in = rows(self.x_in), rows(self.u_in), rows(self.p_in)
        self._ax, self._au = rows(self.x), rows(self.u)
        offsets = [nh * j for j in range(N + 1)]
        self._asl = [self.sl.ctypes.data + 8 * o for o in offsets]
        self._asu = [self.su.ctypes.data + 8 * o for o in offsets]
        self._achi = self.chi.ctypes.data
        self._time = np.zeros(1)
        self._atime = self._time.ctypes.data

    def set_bound(self, stage: int, field: bytes, value: np.ndarray) -> None:
        """lh or uh of one stage (once, at setup)."""
        value = np.ascontiguousarray(value, dtype=float)
        self._set_bound(*self._nlp, self._in, stage, field, value.ctypes.data)

    def solve(self, x: np.ndarray, u: np.ndarray, params: np.ndarray, chi_k: np.ndarray) -> int:
        """One call of the solver from iterate (x, u); the new iterate and slacks are then in x, u, sl, su."""
        self.x_in[:], self.u_in[:], self.p_in[:], self.chi[:] = x, u, params, chi_k
        config, dims = self._nlp
        self._set_bound(config, dims, self._in, 0, b"lbx", self._achi)
        self._set_bound(config, dims, self._in, 0, b"ubx", self._achi)
        for j in range(self.N + 1):
            self._set_p(self._capsule, j, self._ap_in[j], self.n_p)
            self._set_out(config, dims, self._out, j, b"x", self._ax_in[j])
            if j < self.N:
                self._set_out(config, dims, self._out, j, b"u", self._au_in[j])
        status = self._solve(self._capsule)
        if status != _SUCCESS:  # else its multipliers and slacks, maybe not numbers, spoil the next calls
            self._reset(self._capsule, 1)
        for j in range(self.N + 1):
            self._get_out(config, dims, self._out, j, b"x", self._ax[j])
            if j < self.N:
                self._get_out(config, dims, self._out, j, b"u", self._au[j])
            self._get_out(config, dims, self._out, j, b"sl", self._asl[j])
            self._get_out(config, dims, self._out, j, b"su", self._asu[j])
        return status

    def time_ms(self, field: bytes) -> float:
        """One of acados' timers of the last call (time_lin, time_tot, ...)."""
        self._get(self._nlp[0], self._solver, field, self._atime)
        return float(self._time[0]) * 1e3


class AcadosRti(Backend):
    name = "acados-rti"
    kind = "RTI"

    def __init__(self, ocp: OCP):
        super().__init__(ocp)
        self._cut = cut = _Cut(ocp)
        self.forms = forms = stage_forms(ocp, cut)
        nh, nh_e = forms.path.numel(), forms.path_terminal.numel()
        self._acados = _Interface(_solver(ocp, forms), ocp.N, nh, nh_e, forms.p.numel())
        for j in range(ocp.N):  # every stage's own bounds (the description holds one stage's)
            self._acados.set_bound(j, b"lh", forms.lh[j])
            self._acados.set_bound(j, b"uh", forms.uh[j])
        # where each OCP inequality row's slack is in acados' stacked sl, su
        self._slack_rows = np.concatenate(forms.rows)
        self._slack_at = np.concatenate([nh * j + np.arange(r.size) for j, r in enumerate(forms.rows)])

    def solve(self, w_guess: np.ndarray, p: np.ndarray) -> Solution:
        ocp, cut, acados = self.ocp, self._cut, self._acados
        status = acados.solve(w_guess[cut.ix], w_guess[cut.iu], cut.stage_parameters(p), w_guess[cut.ix[0]])
        w = np.empty(ocp.nw)
        w[cut.ix] = acados.x
        w[cut.iu] = acados.u
        slack = np.zeros(ocp.ng)
        slack[self._slack_rows] = (acados.sl + acados.su)[self._slack_at]
        ok = status == _SUCCESS and bool(np.all(np.isfinite(w)))
        linearise_ms = acados.time_ms(b"time_lin")
        return Solution(
            w=w if ok else w_guess,
            slack=np.maximum(slack, 0.0) if ok else np.zeros(ocp.ng),
            ok=ok,
            status="solved" if ok else _STATUS.get(status, "failed"),
            linearise_ms=linearise_ms,
            solve_ms=acados.time_ms(b"time_tot") - linearise_ms,  # the QP, mostly
            iterations=1,
        )

"""The stage blocks that daqp-rti's condensing (condense.c) reads: one function of (w_bar, p), compiled once.

The blocks are A_j, B_j and the defects h of the dynamics; the Gauss-Newton cost blocks Rx'Rx, Ru'Rx, Ru'Ru,
Rx'r, Ru'r of every node; and each inequality row's gradient in its own node's state and input (every row of
the OCP depends on one node). They are formed from the OCP's own expressions (its Jacobians in w), then cut
into stages: stage j owns the dynamics from node j to j + 1, node j's cost blocks and node j's rows (stage 0
also h_0). Each stage becomes a function of the entries of w and p it depends on; stages whose functions are
the same algorithm (the interior ones: the same expressions on other nodes' variables) share one compiled
function, evaluated once per stage in a loop (CasADi's map). The code is then O(1) in the horizon instead of
O(N): at N = 40 3.6k operations instead of 62k, compiled in seconds instead of ~40 s, and small enough to stay
in the instruction cache between control steps (the O(N) function took 0.28 ms a step in a closed loop
against 0.04 ms called in a tight loop). The result is the O(N) function's, operation for operation.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from swmrctl.model import NU, NX
from swmrctl.ocp import OCP

BLOCKS = ("A", "B", "h", "Qxx", "Qux", "Quu", "qx", "qu", "Gx", "Gu", "g")
_PER_STAGE = {"A": NX * NX, "B": NX * NU, "Qux": NU * NX, "Quu": NU * NU, "qu": NU}  # stages 0 .. N-1
_PER_NODE = {"Qxx": NX * NX, "qx": NX}  # nodes 0 .. N
_PER_ROW = {"Gx": NX, "Gu": NU, "g": 1}  # inequality rows, each at its node


def _rows(block: ca.SX) -> ca.SX:
    """A matrix's entries row by row (CasADi stores column by column)."""
    return ca.vec(ca.densify(block).T)


def _row_nodes(J: ca.SX, ocp: OCP) -> np.ndarray:
    """The node (0..N) of every row of a Jacobian in w; an error where a row couples two nodes."""
    node_of = np.empty(ocp.nw, dtype=int)  # each variable's node, from the OCP's index tables
    for j in range(ocp.N + 1):
        node_of[ocp.state_index[j]] = j
        if j < ocp.N:
            node_of[ocp.input_index[j]] = j
    rows, cols = (np.asarray(v, dtype=int) for v in J.sparsity().get_triplet())
    node = np.full(J.shape[0], -1)
    for r, n in zip(rows, node_of[cols]):
        if node[r] not in (-1, n):
            raise ValueError("an OCP row depends on two nodes: the condensing needs stage-wise rows")
        node[r] = n
    return np.maximum(node, 0)  # a row on no variable: any node


def block_expressions(ocp: OCP) -> tuple[dict[str, ca.SX], np.ndarray]:
    """Every block (each matrix row by row, stage after stage) as an expression of (w, p); each inequality
    row's node."""
    N, w = ocp.N, ocp.w
    xc = lambda j: ocp.state_index[j].tolist()  # noqa: E731
    uc = lambda j: ocp.input_index[j].tolist()  # noqa: E731
    Jh = ca.jacobian(ocp.equality, w)
    Jr = ca.jacobian(ocp.residual, w)
    Jg = ca.jacobian(ocp.inequality, w)
    _row_nodes(Jr, ocp)  # every cost row on one node: no cross-node cost blocks
    row_node = _row_nodes(Jg, ocp)
    dyn = lambda j: ocp.equality_index[j + 1].tolist()  # noqa: E731  rows chi_{j+1} - F(chi_j, u_j)
    A = [-Jh[dyn(j), xc(j)] for j in range(N)]
    B = [-Jh[dyn(j), uc(j)] for j in range(N)]
    Rx = [Jr[:, xc(j)] for j in range(N + 1)]
    Ru = [Jr[:, uc(j)] for j in range(N)]
    r = ocp.residual
    Gx, Gu = ca.SX(ocp.ng, NX), ca.SX(ocp.ng, NU)
    for j in range(N + 1):  # each row is nonzero at its own node only: the sum picks it
        Gx += Jg[:, xc(j)]
        if j < N:
            Gu += Jg[:, uc(j)]
    out = {
        "A": ca.vertcat(*map(_rows, A)), "B": ca.vertcat(*map(_rows, B)),
        "h": ca.densify(ocp.equality[ocp.equality_index.ravel().tolist()]),  # node by node
        "Qxx": ca.vertcat(*[_rows(ca.mtimes(R.T, R)) for R in Rx]),
        "Qux": ca.vertcat(*[_rows(ca.mtimes(Ru[j].T, Rx[j])) for j in range(N)]),
        "Quu": ca.vertcat(*[_rows(ca.mtimes(R.T, R)) for R in Ru]),
        "qx": ca.vertcat(*[ca.densify(ca.mtimes(R.T, r)) for R in Rx]),
        "qu": ca.vertcat(*[ca.densify(ca.mtimes(R.T, r)) for R in Ru]),
        "Gx": _rows(Gx), "Gu": _rows(Gu), "g": ca.densify(ocp.inequality),
    }
    return out, row_node.astype(np.int32)


def stage_entries(N: int, row_node: np.ndarray) -> list[list[tuple[str, np.ndarray]]]:
    """For each stage j = 0..N, the (block, indices in its flat output) it owns; together, every entry once."""
    stages = []
    for j in range(N + 1):
        owned = [(k, size * j + np.arange(size)) for k, size in _PER_STAGE.items() if j < N]
        if j == 0:
            owned.append(("h", np.arange(NX)))  # chi_0 - chi_k
        if j < N:
            owned.append(("h", NX * (j + 1) + np.arange(NX)))  # chi_{j+1} - F(chi_j, u_j)
        owned += [(k, size * j + np.arange(size)) for k, size in _PER_NODE.items()]
        rows = np.flatnonzero(row_node == j)
        if rows.size:
            owned += [(k, (size * rows[:, None] + np.arange(size)).ravel()) for k, size in _PER_ROW.items()]
        stages.append(owned)
    return stages


def _stage_function(entries: ca.SX, w: ca.SX, p: ca.SX) -> tuple[list[ca.SX], list[int], list[int]]:
    """`entries` as an expression [inputs, output] of the entries of w and p it depends on (each in its order
    in w, p), written on fresh symbols so that two stages with the same algorithm serialise alike; those
    entries."""
    w_dep = sorted(set(ca.jacobian_sparsity(entries, w).get_col()))
    p_dep = sorted(set(ca.jacobian_sparsity(entries, p).get_col()))
    a, b = ca.SX.sym("w_stage", len(w_dep)), ca.SX.sym("p_stage", len(p_dep))
    local = ca.substitute(entries, ca.vertcat(w[w_dep], p[p_dep]), ca.vertcat(a, b))
    return [a, b, local], w_dep, p_dep


def stage_blocks_function(ocp: OCP) -> tuple[ca.Function, np.ndarray]:
    """(w_bar, p) -> the stage blocks that condense.c reads (every matrix row by row, as named in BLOCKS);
    each inequality row's node."""
    out, row_node = block_expressions(ocp)
    stages = stage_entries(ocp.N, row_node)
    groups: dict[bytes, list] = {}  # one algorithm -> its function and every stage (w_dep, p_dep, entries)
    for owned in stages:
        entries = ca.vertcat(*[out[k][idx.tolist()] for k, idx in owned])
        expression, w_dep, p_dep = _stage_function(entries, ocp.w, ocp.p)
        key = ca.Function("stage_blocks", expression[:2], expression[2:]).serialize().encode()
        groups.setdefault(key, [expression, []])[1].append((w_dep, p_dep, owned))
    w, p = ca.MX.sym("w_bar", ocp.w.shape), ca.MX.sym("p", ocp.p.shape)
    results, offset = [], 0
    source = {k: np.full(out[k].numel(), -1) for k in BLOCKS}  # each entry's place in `results`
    for g, (expression, members) in enumerate(groups.values()):
        fn = ca.Function(f"stage_blocks_{g}", expression[:2], expression[2:])  # its own name in the C code
        n, size = len(members), fn.numel_out(0)
        w_local = ca.reshape(w[np.concatenate([m[0] for m in members]).tolist()], fn.numel_in(0), n)
        p_local = ca.reshape(p[np.concatenate([m[1] for m in members]).tolist()], fn.numel_in(1), n)
        results.append(ca.vec((fn.map(n) if n > 1 else fn)(w_local, p_local)))
        for c, (_, _, owned) in enumerate(members):
            at = offset + size * c
            for k, idx in owned:
                source[k][idx] = at + np.arange(idx.size)
                at += idx.size
        offset += size * n
    assert all((s >= 0).all() for s in source.values()), "a block entry no stage owns"
    stacked = ca.vertcat(*results)
    fn = ca.Function("condensing_blocks", [w, p], [stacked[source[k].tolist()] for k in BLOCKS], ["w_bar", "p"],
                     list(BLOCKS))
    return fn, row_node

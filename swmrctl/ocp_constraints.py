"""The OCP's inequality rows and boxes (docs/method.md, sections 6.4-6.6), built once per OCP.

g(w, p) stacks, stage by stage, every wheel's driving velocity and every coordinated wheel's steering rate
(stage 0: the secant rates actually commanded in the control period), then node by node from node 1 the sign
constraints (8); each block of rows of one kind at one stage or node is a RowBlock. Their bounds are the
wheel bounds shrunk by the bound margin, and >= 0 for the sign rows; the boxes on w bound a and omega_1.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .interfaces import Bounds
from .model import SwmrModel


_SPEED_FLOOR = 1e-6  # m/s: keeps the sign rows' |p_dot_iS| differentiable at rest (far below any margin)


@dataclass(frozen=True)
class RowBlock:
    """One block of rows of the inequality g: the rows of one kind at one stage or node."""

    kind: str  # "drive_velocity", "steer_velocity" (the wheel bounds of a stage) or "sign" (constraint (8) at a node)
    node: int  # the stage j (wheel bounds: chi_j, u_j) or the node j (sign: chi_j) whose variables the rows constrain
    rows: slice  # where the rows sit in g

    @property
    def size(self) -> int:
        return self.rows.stop - self.rows.start


@dataclass(frozen=True)
class Inequalities:
    """g with its bounds and row tables (what OCP calls inequality, inequality_blocks, ...)."""

    expression: ca.SX  # g(w, p)
    blocks: tuple[RowBlock, ...]
    kinds: np.ndarray  # (ng,) each row's kind
    lower: np.ndarray  # lbg
    upper: np.ndarray  # ubg
    commanded_rows: np.ndarray  # stage 0's wheel bounds: what is commanded in this control period
    commanded_lo: np.ndarray  # their hard limits (not shrunk)
    commanded_hi: np.ndarray


def reference_joint_speeds(model: SwmrModel, y_ref):
    """|p_dot_iS| of every wheel in the reference (from its v_1S, omega and beta_1)."""
    n = model.n
    D, Nv = model.joint_velocity_body(ca.vertcat(0, 0, 0, y_ref[3], y_ref[n + 3], y_ref[n + 4]))
    return ca.sqrt(D**2 + Nv**2 + 1e-12)


def sign_margin(model: SwmrModel, epsilon: float, ref_speed, y_ref):
    """Lower bound on each |p_dot_iS| at a node: epsilon * s / (s + epsilon), s the larger of the planned reference's
    joint speed at that node's time (`ref_speed`: nmpc.ReferenceJointSpeeds) and the state trajectory's (y_ref's).

    It is ~epsilon wherever the reference moves faster than epsilon, and stays below the joint speed of one of the
    two where the reference slows down (to rest at its end), so that the NMPC can follow it down (instead of
    spinning the base to keep every joint above epsilon) until Stopping takes over; it is positive as long as
    either moves. The state trajectory's alone is not enough: Algorithm 1's trajectory slows down to rest
    wherever the base is ahead of its reference (after Starting, whose hand-over speed a slowly starting
    reference had not reached), and a margin following it let the joints stop in Moving, where the coordinating
    functions are singular. The planned reference's alone is not either: once it has ended, 0, and a base that
    moves on (the ablation without Stopping) let its joints stop too.
    """
    speed = ca.fmax(ref_speed, reference_joint_speeds(model, y_ref))
    return epsilon * speed / (speed + epsilon)


def inequalities(model: SwmrModel, bounds: Bounds, X, U, s, Yref, RefSpeed, *, bound_margin: float,
                 control_period: float, sign_epsilon: float) -> Inequalities:
    """g of the OCP with states X (NX, N+1), inputs U (NU, N), signs s and the reference's joint speeds at the
    nodes, RefSpeed (n, N+1), and the state trajectory's outputs Yref (ny, N+1) (`sign_margin`)."""
    m, bd, N = model, bounds, U.shape[1]
    inner = bd.shrunk(bound_margin)
    v_lo, v_hi = inner.drive_velocity
    w_lo, w_hi = inner.steer_velocity
    rows, lower, upper, blocks = [], [], [], []

    def add(expr, lo, hi, kind, node):
        start = len(lower)
        k = expr.numel()
        rows.append(expr)
        lower.extend([lo] * k)
        upper.extend([hi] * k)
        blocks.append(RowBlock(kind, node, slice(start, start + k)))

    for j in range(N):
        chi, u = X[:, j], U[:, j]
        if j == 0:
            # The first stage is what gets commanded: bound the secant rates actually sent.
            rates = m.commanded_rates(chi, u, s, control_period)
            drive = m.joint_speeds(chi, s) + m.d * (chi[5] + rates)
        else:
            _, rates, _, drive = m.wheel_quantities(chi, u, s)
        add(drive, v_lo, v_hi, "drive_velocity", j)
        add(rates[1:], w_lo, w_hi, "steer_velocity", j)
    for j in range(1, N + 1):  # node 0 is the measured state: nothing to decide there
        chi = X[:, j]
        D, Nv = m.joint_velocity_body(chi)
        eps = sign_margin(m, sign_epsilon, RefSpeed[:, j], Yref[:, j])
        # constraint (8) for the coordinating wheel; |p_dot_iS| > 0 keeps sgn(v_iS) of the others. Every row is a
        # speed [m/s], so that its slack costs the same per m/s for every wheel: as |p_dot_iS|^2 - eps^2 [m^2/s^2],
        # a slack of eps^2 (1e-4) dropped the whole constraint for 0.1 of cost, and the NMPC did so wherever
        # the state trajectory slowed a joint down (the joints then stopped in Moving).
        speed = ca.sqrt(Nv[1:] ** 2 + D[1:] ** 2 + _SPEED_FLOOR**2)
        add(ca.vertcat(s[0] * chi[4] - eps[0], speed - eps[1:]), 0.0, np.inf, "sign", j)
    expression = ca.vertcat(*rows)
    kinds = np.empty(expression.numel(), dtype=object)
    for block in blocks:
        kinds[block.rows] = block.kind
    # Stage 0's wheel bounds bound what is commanded in this control period; keep their hard limits.
    hard = {"drive_velocity": bd.drive_velocity, "steer_velocity": bd.steer_velocity}
    commanded = [b for b in blocks if b.node == 0 and b.kind in hard]
    return Inequalities(
        expression, tuple(blocks), kinds.astype(str), np.array(lower), np.array(upper),
        commanded_rows=np.concatenate([np.arange(b.rows.start, b.rows.stop) for b in commanded]),
        commanded_lo=np.concatenate([np.full(b.size, hard[b.kind][0]) for b in commanded]),
        commanded_hi=np.concatenate([np.full(b.size, hard[b.kind][1]) for b in commanded]),
    )


def input_boxes(bounds: Bounds, bound_margin: float, nw: int, input_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lbw, ubw): a within the drive acceleration bound and omega_1 within the steering bound shrunk by
    bound_margin, on every stage; everything else unbounded."""
    inner = bounds.shrunk(bound_margin)
    lbw = np.full(nw, -np.inf)
    ubw = np.full(nw, np.inf)
    a, omega_1 = input_index[:, 0], input_index[:, 2]  # u = (a, a_omega, omega_1)
    lbw[a], ubw[a] = bounds.drive_acceleration
    lbw[omega_1], ubw[omega_1] = inner.steer_velocity
    return lbw, ubw

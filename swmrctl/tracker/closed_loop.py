"""What Moving commands (Sect. III-C), closed around the measured pose; who is in charge is the tracker's `moving`:

nmpc_command       the NMPC's first input (or Algorithm 1's alone, baselines.dfl) as wheel commands, each
                   coordinated wheel steered from its set-point; when the backend fails, the input is the
                   NMPC's fallback (its previous plan, shifted), counted in the tracker's fallback_steps
following_command  the kinematic baseline's twist follower (baselines.kinematic)

Each is a function of the tracker, whose run state it reads and updates, and of the step (whose NMPC work,
prepared and solved once, the tracker's stop_decision and nmpc_result share with the FSM's guards).
"""

from __future__ import annotations

import numpy as np

from ..interfaces import State, WheelCommand
from .fsm import Step, StepInfo


def nmpc_command(tr, step: Step):
    """The NMPC's first input as wheel commands, each coordinated wheel steered back onto its angle."""
    result = tr.nmpc_result(step)
    fallback = not result.ok
    if fallback:
        tr.fallback_steps += 1
    u, chi = result.u0, step.chi
    # The coordinated wheels are commanded from their set-points, not from their measured angles: at low
    # joint speed the coordinated angles are ill-conditioned in (v_1S, omega), and commanding them (or
    # the measured angles they moved the wheels to) closed a loop through odometry that made the
    # steering chatter. A set-point moves only by its commanded (clamped) rate, so it cannot jump.
    tr.beta_set[0] = step.meas.beta[0]
    beta, rates, drive, speed = tr.c.moving_commands(chi, u, tr.c.nmpc.signs, tr.beta_set)
    lo, hi = tr.robot.bounds.steer_velocity
    tr.beta_set = beta + tr.period * np.clip(rates, lo, hi)
    cmd = WheelCommand(beta, rates, drive)
    info = StepInfo(
        State.MOVING, chi, u, speed, result.ref_pose, tr.estimate.curvature(),
        stg_ms=result.stg_ms, linearise_ms=result.linearise_ms, solve_ms=result.solve_ms,
        slack=result.slack_max, solver_ok=result.ok, fallback=fallback, events=step.events, rules=step.rules,
    )
    tr.estimate.integrate(u)
    tr.c.nmpc.advance()
    return cmd, info


def following_command(tr, step: Step):
    """The kinematic baseline's command; v_1S and omega of the estimate follow the commanded twist."""
    meas = step.meas
    ref_pose, ref_velocity, _ = tr.ref.sample(tr.reference_time(meas.t))
    out = tr.follower.step(meas.pose, meas.beta, ref_pose, ref_velocity)
    est = tr.estimate
    omega_before = est.omega
    est.v, est.omega = tr.kinematics.v1s(out.twist, float(meas.beta[0])), float(out.twist[2])
    # u as the paper's (a, a_omega, omega_1): the largest drive acceleration, omega's rate, wheel 1's rate
    u = np.array([out.drive_acceleration, (est.omega - omega_before) / tr.period, out.command.steer_rate[0]])
    info = StepInfo(State.MOVING, tr.chi(meas), u, out.joint_speed, ref_pose, tr.kinematics.curvature(meas.beta),
                    events=step.events, rules=step.rules)
    return out.command, info

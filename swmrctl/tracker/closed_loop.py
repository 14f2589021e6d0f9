"""What Moving commands (Sect. III-C), closed around the measured pose; who is in charge is the tracker's `moving`:

nmpc_command       the NMPC's first input (or Algorithm 1's alone, baselines.dfl) as wheel commands, each
                   coordinated wheel steered from its set-point; when the backend fails, the input is the
                   NMPC's fallback (its previous plan, shifted), counted in the tracker's fallback_steps
following_command  the kinematic baseline's twist follower (baselines.kinematic)

Each is a function of the tracker, whose run state it reads and updates, and of the step (whose NMPC work,
prepared and solved once, stop_decision and nmpc_result share with the FSM's guards through the tracker's
methods of the same names; a stop rule ends Moving once it has held: RuleHold).
"""

from __future__ import annotations

import numpy as np

from ..interfaces import State, WheelCommand
from .fsm import Step, StepInfo
from .stop_planner import CRAWLING, OVERRUN, StopDecision


def nmpc_command(tr, step: Step):
    """The NMPC's first input as wheel commands, each coordinated wheel steered back onto its angle."""
    result = tr.nmpc_result(step)
    fallback = not result.ok
    if fallback:
        tr.moving_state.fell_back()
    u, chi = result.u0, step.chi
    # The coordinated wheels are commanded from their set-points, not from their measured angles: at low
    # joint speed the coordinated angles are ill-conditioned in (v_1S, omega), and commanding them (or
    # the measured angles they moved the wheels to) closed a loop through odometry that made the
    # steering chatter. A set-point moves only by its commanded (clamped) rate, so it cannot jump.
    setpoints = tr.moving_state.steering_set(step.meas.beta[0])
    beta, rates, drive, speed = tr.c.moving_commands(chi, u, tr.c.nmpc.signs, setpoints)
    lo, hi = tr.robot.bounds.steer_velocity
    tr.moving_state.steered(beta + tr.period * np.clip(rates, lo, hi))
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
    est.take(tr.kinematics.v1s(out.twist, float(meas.beta[0])), float(out.twist[2]))
    # u as the paper's (a, a_omega, omega_1): the largest drive acceleration, omega's rate, wheel 1's rate
    u = np.array([out.drive_acceleration, (est.omega - omega_before) / tr.period, out.command.steer_rate[0]])
    info = StepInfo(State.MOVING, tr.chi(meas), u, out.joint_speed, ref_pose, tr.kinematics.curvature(meas.beta),
                    events=step.events, rules=step.rules)
    return out.command, info


def stop_decision(tr, step: Step) -> StopDecision | None:
    """The stop planner's decision at a Moving step (the NMPC's problem is prepared first: it says
    whether the state trajectory turns back). Asked once per step; the rest error is kept."""
    if step.prepared is None:
        meas = step.meas
        step.tau = clock = tr.reference_time(meas.t)
        step.chi = tr.chi(meas)
        tau, rate, caught_up = clock, 1.0, tr.caught_up
        if tr.catch_up is not None:  # a base behind near the end: the reference followed from where it is
            tau, rate, caught_up = tr.catch_up.clock(clock, meas.pose, caught_up, tr.moving_state.joined_at)
            if caught_up is not None and caught_up.given_up and not tr.caught_up.given_up:
                step.events.append(f"the catch-up gave up: the reference time it followed stalled at "
                                   f"{caught_up.time:.2f} s (the clock's {clock:.2f} s followed)")
        times = tau + rate * tr.node_times
        x, coefficients, rates = tr.ref.node_data(times)
        speeds = tr.ref_joint_speeds.at(times)
        if rate != 1.0:
            rates, speeds = rates * rate, speeds * rate
        step.prepared = tr.c.nmpc.prepare_step(step.chi, x, coefficients, rates, speeds)
        twist = tr.estimate.twist(meas.beta[0])
        step.stop, rest_error = tr.planner.decide(tau, meas.pose, twist, step.prepared.turns_back, tr.rest_error,
                                                  clock=clock)
        tr.moving_state.planned(rest_error, caught_up)
        step.stop = tr.hold.held(step.stop, meas.t, tr.ctl)
    return step.stop


def nmpc_result(tr, step: Step):
    """The backend's solution at a Moving step (solved once per step, after the stop rules)."""
    if step.result is None:
        stop_decision(tr, step)
        step.result = result = tr.law.solve(step.prepared)
        tr.moving_state.solved(result.ok)
        if not result.ok:
            step.events.append(f"solver failed ({result.status})")
    return step.result


class RuleHold:
    """A stop rule's decision held before it ends Moving (Tracker.hold): the rule and since when it has said so."""

    def __init__(self):
        self.pending: tuple[str, float, int] | None = None  # (stop rule, since when, steps) not yet held long enough

    def held(self, decision: StopDecision | None, t: float, ctl) -> StopDecision | None:
        """The decision once its rule has said so at ctl.rule_hold consecutive steps (and crawling for ctl.crawl_time
        s of measured time; ctl: the robot's control settings): no terminal decision on one sample. None meanwhile
        (Moving goes on). The overrun, a time, fires at once."""
        if decision is None or decision.rule == OVERRUN:
            self.pending = None
            return decision
        if self.pending is None or self.pending[0] != decision.rule:
            self.pending = (decision.rule, t, 0)
        rule, since, steps = self.pending
        self.pending = (rule, since, steps + 1)
        held = steps + 1 >= ctl.rule_hold
        if rule == CRAWLING:
            held = held and t - since >= ctl.crawl_time - 1e-9
        return decision if held else None

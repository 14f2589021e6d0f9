"""The tracker's finite state machine (paper Fig. 4): every transition a named rule, all in RULES.

A rule is (name, source state, guard, action, next state). A control step in state S:

1. S's *chained* rules are asked in table order; the first whose guard holds fires: its event is
   recorded, its action runs and the state becomes its next state, whose chained rules are asked in
   turn (NoICR -> Ready, Starting -> Moving -> Stopping -> Ready all happen within one step);
2. the state arrived at commands the wheels (Tracker.command);
3. that state's *after* rules are asked; the first whose guard holds fires, and its next state is
   the state of the next step (Ready -> Starting, Ready -> NoICR).

A base that Stopping brought to rest off the final pose makes a *final approach* (final_approach.py): NoICR ->
Ready -> Starting -> Stopping again along the one ICR that joins its rest pose and the final pose, by the
rules FINAL_APPROACH_RULES.

The first step starts from no state (source None). Guards are queries; what changes the tracker is
an action (and a state's command). Moving's guards share the step's work: the stop planner's
decision and the backend's solution are each computed the first time a guard asks for them
(Tracker.stop_decision, Tracker.nmpc_result), so the backend runs only when no stop rule fired.

A tracker runs one table (Tracker.rules), made by `rule_table`: the paper's (RULES), or a variant of it with
rules removed and replaced, never a branch elsewhere:

- without Starting (the paper's first ablation): Ready -> Moving from rest, the NMPC activated there (no final
  approach: nor in the other variants);
- without Stopping (its second): no stop planner; Moving lasts until the reference has ended plus `overrun`
  (or the NMPC has no plan left), then a safety stop brings the base to rest as fast as the drives'
  acceleration bound allows (state Stopping, the only one that commands an open-loop stop);
- the kinematic baseline (KINEMATIC_RULES): NoICR and Ready as the paper's, then Ready -> Moving with no
  Starting (a twist follower has no singular reduced model to start from), and Moving ends by itself once the
  reference has ended and the base is at rest, else with the safety stop after the overrun.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..interfaces import Measurement, State
from . import final_approach
from .nearest import nearest_ahead
from .stop_planner import AT_REST_ON_GOAL, CLOSEST_AFTER_END, CRAWLING, NEAREST_REST, OVERRUN, TURNS_BACK

NO_PLAN = "no_plan"


@dataclass
class Step:
    """One control step as the rules see it."""

    meas: Measurement
    events: list[str] = field(default_factory=list)  # what the step's rules (and the solver) report
    rules: list[str] = field(default_factory=list)  # the rules fired, in order
    # Moving's work, done the first time a guard asks for it (Tracker.stop_decision, Tracker.nmpc_result)
    tau: float = 0.0
    chi: np.ndarray | None = None
    prepared: Any = None  # the NMPC's PreparedStep
    stop: Any = None  # the stop planner's StopDecision, or None
    result: Any = None  # the backend's NmpcResult
    at_rest: bool | None = None  # Stopping: every joint below stop_speed (asked by two rules; None: not yet)
    # the final approach's questions, each asked once per step: at rest after Stopping, its move
    # (final_approach.wanted); in its Starting, the gain to stop with (final_approach.stop_gain)
    approach_asked: bool = False
    approach: Any = None
    gain_asked: bool = False
    approach_gain: float | None = None


@dataclass
class StepInfo:
    """What one control step reports (a row of the run's log)."""

    state: State
    chi: np.ndarray  # (x, y, theta, beta_1, v_1S, omega) estimate at the step
    u: np.ndarray  # (a, a_omega, omega_1) applied over the step
    joint_speed: np.ndarray  # v_iS of every wheel
    ref_pose: np.ndarray  # reference pose at this step's time
    kappa: float  # curvature of the wheel configuration (nan: no ICR)
    stg_ms: float = float("nan")
    linearise_ms: float = float("nan")
    solve_ms: float = float("nan")
    slack: float = 0.0
    solver_ok: bool = True
    fallback: bool = False
    events: list[str] = field(default_factory=list)
    rules: list[str] = field(default_factory=list)  # the FSM rules fired in this step


Guard = Callable[[Any, Step], bool]  # (the Tracker, the step)
Action = Callable[[Any, Step], None]


@dataclass(frozen=True)
class Rule:
    name: str
    source: State | None  # None: the first step
    guard: Guard
    action: Action | None
    next: State
    chained: bool = True  # False: asked after the source state's command, takes effect at the next step
    event: str | None = None  # recorded when it fires (in the summary's events)


# ---------------------------------------------------------------------------------- guards
def _has_icr(tr, step: Step) -> bool:
    return tr.has_icr(step.meas.beta)


def _landed_with_icr(tr, step: Step) -> bool:
    return tr.landed and tr.has_icr(step.meas.beta)


def _noicr_overdue(tr, step: Step) -> bool:
    """NoICR has lasted longer than its regulation may (phases.NOICR_PATIENCE) outside a final approach."""
    return tr.final_approach is None and tr.noicr.overdue(step.meas.t)


def _approach_overdue(tr, step: Step) -> bool:
    """A final approach's NoICR has lasted longer than its regulation may (phases.NOICR_PATIENCE)."""
    return tr.final_approach is not None and tr.noicr.overdue(step.meas.t)


def _start_configuration_needed(tr, step: Step) -> bool:
    """No ICR, one on a steering joint (that wheel could not start), or wheels that are not in the
    reference's start configuration (starting along their ICR would leave the NMPC to turn them)."""
    return not tr.finished and tr.final_approach is None and not tr.in_start_configuration(step.meas)


def _trajectory_available(tr, step: Step) -> bool:
    return not tr.finished and tr.final_approach is None and tr.in_start_configuration(step.meas)


def _at_start_speed(tr, step: Step) -> bool:
    """Every joint moves at start_speed or faster (not in a final approach, whose Starting ends in Stopping)."""
    if tr.final_approach is not None:
        return False
    twist = tr.estimate.twist(tr.held_beta[0])
    return bool(np.min(tr.kinematics.joint_speeds(twist)) >= tr.ctl.start_speed)


def _stop_rule(rule: str) -> Guard:
    def guard(tr, step: Step) -> bool:
        decision = tr.stop_decision(step)
        return decision is not None and decision.rule == rule

    guard.__name__ = f"_stop_planner_says_{rule}"
    return guard


def _overrun_passed(tr, step: Step) -> bool:
    """The reference has ended `overrun` ago (the stop planner's first rule, without the planner)."""
    return tr.reference_time(step.meas.t) >= tr.ref.duration + tr.ctl.overrun


def _ended_at_rest(tr, step: Step) -> bool:
    """The reference has ended and every joint of the last commanded twist is below stop_speed."""
    return tr.reference_time(step.meas.t) >= tr.ref.duration and tr.follower_at_rest()


def _no_plan_left(tr, step: Step) -> bool:
    return tr.nmpc_result(step).u0 is None


def _at_rest(tr, step: Step) -> bool:
    """Every joint below stop_speed, from Stopping's second step on (asked once per step; a fault's rest ramp
    ends by itself, from the measured wheels)."""
    if step.at_rest is None:
        step.at_rest = tr.ramp is None and tr.stopping_steps > 0 and bool(np.max(np.abs(tr.open_loop_speeds())) < tr.ctl.stop_speed)
    return step.at_rest


def _at_rest_off_goal(tr, step: Step) -> bool:
    """At rest, off the final pose by more than approach_distance or approach_angle but within goal_distance
    and goal_angle, an approach left, and a fixed-ICR move onto the final pose that the wheels can make."""
    return _at_rest(tr, step) and final_approach.wanted(tr, step) is not None


def _approach_configured(tr, step: Step) -> bool:
    """Ready in a final approach: NoICR has steered the wheels onto its ICR."""
    return tr.final_approach is not None


def _approach_lands(tr, step: Step) -> bool:
    """A final approach's Starting: the stop from here lands on the final pose (final_approach.stop_gain)."""
    return tr.final_approach is not None and final_approach.stop_gain(tr, step) is not None


# ---------------------------------------------------------------------------------- actions
def _regulate_steering(tr, step: Step) -> None:
    tr.noicr.aim()  # the target and the steering commanded from, both chosen at NoICR's first step


def _noicr_failed(tr, step: Step) -> None:
    """The wheels did not reach the start configuration: a fault, the run ends at rest (rest.py)."""
    tr.fail(f"the wheels did not settle on the start configuration within {tr.noicr.limit:.1f} s "
            f"(noicr_tolerance {tr.ctl.noicr_tolerance:g} rad)", step.meas)


def _prepare_start(tr, step: Step) -> None:
    tr.prepare_start(step.meas)


def _activate_nmpc(tr, step: Step) -> None:
    """Fix the wheels' branch signs s_i (constraint (8)) from how they roll now."""
    _, speed = tr.kinematics.drive_velocities(tr.estimate.twist(tr.held_beta[0]), tr.held_beta)
    signs = np.sign(speed)
    signs[0] = np.sign(tr.estimate.v)
    tr.c.nmpc.activate(signs)
    tr.moving_state.activate(tr.held_beta)
    _join_reference(tr, step)


def _join_reference(tr, step: Step) -> None:
    """Starting -> Moving: where the reference starts slower than Starting hands over (every joint at start_speed),
    its clock moves on to the first time its fastest joint moves as fast as the base's, or every joint at the sign
    constraints' epsilon, whichever comes first (ReferenceJointSpeeds.time_reaching). Otherwise the base is ahead of
    a reference slower than epsilon: Algorithm 1 slows it down towards rest, which the sign constraints forbid in
    Moving, and the joints came to rest where the coordinating functions are singular (steering and drive commands
    of many times the limits, flips). The reference's start slower than epsilon is Starting's to drive, as the
    reference check counts it (feasibility.near_singular).

    Before that, a base that starts ahead along the reference (off its start: a path from where an earlier one was
    begun, a replaced path's stop that overshot) has its clock moved on to the first reference position nearest it
    (nearest.nearest_ahead), if that is nearer by more than control.goal_distance: else the NMPC slows the base
    towards rest to wait for the reference, where the coordinating functions' steering rates grow without bound (a
    base 0.31 m ahead was commanded 10 rad/s steering rates, a fault, 0.15 s after the NMPC took over). Positions
    only: with the catch-up's heading term a reference that turns in place at its start (orientation `rate`) had
    its clock moved on by seconds to match the heading that Starting's rotation had reached, leaving the base far
    behind in position (random robots: 31 of 769 campaign runs moved, faults at 5-11 m/s asked)."""
    clock = tr.reference_time(step.meas.t)
    ahead, nearest, now = nearest_ahead(tr.ref.sample, tr.ref.duration, step.meas.pose, clock, 0.0)
    if now - nearest > tr.ctl.goal_distance:
        tr.phase.advance_reference(ahead - clock)
        step.events.append(f"the base starts {now - nearest:.3f} m nearer a later reference position: its clock "
                           f"moved on by {ahead - clock:.2f} s")
        clock = ahead
    fastest = tr.kinematics.fastest_joint_speed(tr.estimate.twist(tr.held_beta[0]))
    later = tr.ref_joint_speeds.time_reaching(fastest, tr.robot.nmpc.sign_epsilon, clock) - clock
    if later > 0.0:
        tr.phase.advance_reference(later)
        step.events.append(f"the reference starts slower than the base: its clock moved on by {later:.2f} s")
    tr.moving_state.joined(tr.reference_time(step.meas.t))


def _rolling_signs_from_rest(tr, beta: np.ndarray) -> np.ndarray:
    """The branch signs s_i with which the wheels would roll had Starting accelerated the base (after
    Tracker.prepare_start): along the wheels' ICR twist, oriented so that v_1S has the sign a_sign."""
    twist = tr.icr_twist(beta)
    twist = twist * tr.a_sign * np.sign(tr.kinematics.v1s(twist, beta[0]))
    signs = np.sign(tr.kinematics.drive_velocities(twist, beta)[1])
    signs[0] = tr.a_sign
    return signs


def _activate_from_rest(tr, step: Step) -> None:
    """Ready -> Moving without Starting: the reference clock starts and the NMPC takes over at v_1S = 0,
    with the branch signs the base would roll with had Starting accelerated it."""
    tr.prepare_start(step.meas)
    tr.c.nmpc.activate(_rolling_signs_from_rest(tr, step.meas.beta))
    tr.moving_state.activate(tr.held_beta)


def _safety_stop(rule: str) -> Action:
    """Begin Stopping by `rule` with the largest K the drives' acceleration bound allows (at most 1/T: in no less
    than one control period), from the measured steering."""

    def action(tr, step: Step) -> None:
        gain = tr.planner.safe_gain(tr.estimate.twist(step.meas.beta[0]), 1.0 / tr.period)
        tr.begin_stopping(step, rule, gain)

    return action


def _plan_lost(rule: str) -> Action:
    """Moving -> Stopping by `rule` (the NMPC has no plan left): a fault, the wheels ramped down from their measured
    speeds (rest.py), not stopped along an estimate that the failed steps integrated."""

    def action(tr, step: Step) -> None:
        tr.moving_state.ended_by(rule)
        tr.fail("the NMPC had no plan left", step.meas)

    return action


def _stop_by(rule: str) -> Action:
    """Begin Stopping with the stop planner's gain K."""

    def action(tr, step: Step) -> None:
        tr.begin_stopping(step, rule, tr.stop_decision(step).gain)

    return action


def _moving_ends(rule: str, guard: Guard, event: str) -> Rule:
    return Rule(rule, State.MOVING, guard, _stop_by(rule), State.STOPPING, event=event)


def _finish(tr, step: Step) -> None:
    tr.finish(step.meas)


# ---------------------------------------------------------------------------------- the table
_FINAL_POSE = "final pose reached"

RULES: tuple[Rule, ...] = (
    Rule("initial_icr", None, _has_icr, None, State.READY),
    Rule("initial_no_icr", None, lambda tr, step: not _has_icr(tr, step), None, State.NOICR),
    Rule("landed", State.NOICR, _landed_with_icr, None, State.READY, event="ICR reached"),
    Rule("noicr_overdue", State.NOICR, _noicr_overdue, _noicr_failed, State.STOPPING,
         event="the wheels did not settle on their target configuration"),
    Rule("start_configuration_needed", State.READY, _start_configuration_needed, _regulate_steering, State.NOICR,
         chained=False, event="start configuration needed"),
    Rule("trajectory_available", State.READY, _trajectory_available, _prepare_start, State.STARTING,
         chained=False),
    Rule("start_speed_reached", State.STARTING, _at_start_speed, _activate_nmpc, State.MOVING,
         event="NMPC activated"),
    # Moving -> Stopping: the stop planner's rules (one decision per step), then the NMPC's lack of a plan
    _moving_ends(OVERRUN, _stop_rule(OVERRUN), "reference overrun"),
    _moving_ends(TURNS_BACK, _stop_rule(TURNS_BACK), "the state trajectory turns back: stopping on the final pose"),
    _moving_ends(AT_REST_ON_GOAL, _stop_rule(AT_REST_ON_GOAL), f"{_FINAL_POSE} (at rest on it)"),
    _moving_ends(NEAREST_REST, _stop_rule(NEAREST_REST), f"{_FINAL_POSE} (nearest predicted rest)"),
    _moving_ends(CLOSEST_AFTER_END, _stop_rule(CLOSEST_AFTER_END), f"{_FINAL_POSE} (closest after the reference's end)"),
    _moving_ends(CRAWLING, _stop_rule(CRAWLING), "a joint crawls off the goal: stopping where the base is"),
    Rule(NO_PLAN, State.MOVING, _no_plan_left, _plan_lost(NO_PLAN), State.STOPPING, event="no plan left"),
    # the final approach (final_approach.py): at rest off the final pose, NoICR -> Ready -> Starting -> Stopping again
    Rule("final_approach", State.STOPPING, _at_rest_off_goal, final_approach.begin, State.NOICR,
         event="at rest off the final pose: final approach"),
    Rule("final_approach_overdue", State.NOICR, _approach_overdue, final_approach.give_up, State.READY,
         event="final approach given up: the wheels did not settle on its ICR"),
    Rule("final_approach_start", State.READY, _approach_configured, final_approach.start, State.STARTING,
         chained=False),
    Rule("final_approach_stop", State.STARTING, _approach_lands, final_approach.stop, State.STOPPING,
         event="final approach: stopping on the final pose"),
    Rule("at_rest", State.STOPPING, _at_rest, _finish, State.READY, event="at rest"),
)

FINAL_APPROACH_RULES = ("final_approach", "final_approach_overdue", "final_approach_start", "final_approach_stop")

RULE_NAMES = tuple(rule.name for rule in RULES)

# ---------------------------------------------------------------------------------- the variants
STARTING, STOPPING = "starting", "stopping"
ABLATIONS = (STARTING, STOPPING)  # what `swmrctl track --without` may remove
MOVING_FROM_REST = "moving_from_rest"
OVERRUN_SAFETY_STOP = "overrun_safety_stop"
NO_PLAN_SAFETY_STOP = "no_plan_safety_stop"
ENDED_AT_REST = "ended_at_rest"
REFERENCE_STARTED = "reference_started"

_SAFETY_STOP_AFTER_OVERRUN = Rule(OVERRUN_SAFETY_STOP, State.MOVING, _overrun_passed, _safety_stop(OVERRUN_SAFETY_STOP),
                                  State.STOPPING, event="reference overrun: safety stop")

_WITHOUT = {
    # (the rules removed, the rules put in place of the first of them)
    STARTING: (("trajectory_available", "start_speed_reached", *FINAL_APPROACH_RULES), (
        Rule(MOVING_FROM_REST, State.READY, _trajectory_available, _activate_from_rest, State.MOVING, chained=False,
             event="NMPC activated from rest (no Starting)"),
    )),
    STOPPING: ((OVERRUN, TURNS_BACK, AT_REST_ON_GOAL, NEAREST_REST, CLOSEST_AFTER_END, CRAWLING, NO_PLAN,
                *FINAL_APPROACH_RULES), (
        _SAFETY_STOP_AFTER_OVERRUN,
        Rule(NO_PLAN_SAFETY_STOP, State.MOVING, _no_plan_left, _plan_lost(NO_PLAN_SAFETY_STOP), State.STOPPING,
             event="no plan left: safety stop"),
    )),
}


def _replaced(rules: tuple[Rule, ...], removed: tuple[str, ...], added: tuple[Rule, ...]) -> tuple[Rule, ...]:
    """`rules` with those named `removed` taken out and `added` standing where the first of them stood."""
    at = next(i for i, rule in enumerate(rules) if rule.name in removed)
    kept = [rule for rule in rules if rule.name not in removed]
    at -= sum(1 for rule in rules[:at] if rule.name in removed)
    return (*kept[:at], *added, *kept[at:])


KINEMATIC_RULES: tuple[Rule, ...] = _replaced(
    RULES, ("trajectory_available", "start_speed_reached", *_WITHOUT[STOPPING][0]), (
        Rule(REFERENCE_STARTED, State.READY, _trajectory_available, _prepare_start, State.MOVING, chained=False),
        Rule(ENDED_AT_REST, State.MOVING, _ended_at_rest, _finish, State.READY, event="at rest after the reference's end"),
        _SAFETY_STOP_AFTER_OVERRUN,
    ))


def rule_table(kinematic: bool = False, without: frozenset[str] = frozenset()) -> tuple[Rule, ...]:
    """The rules of a run: the kinematic baseline's, or the paper's with the states in `without` removed."""
    unknown = set(without) - set(ABLATIONS)
    if unknown:
        raise ValueError(f"unknown ablation(s) {sorted(unknown)}; choose from {', '.join(ABLATIONS)}")
    if kinematic:
        if without:
            raise ValueError("the kinematic baseline has no Starting or Stopping to remove")
        return KINEMATIC_RULES
    rules = RULES
    for name in ABLATIONS:
        if name in without:
            rules = _replaced(rules, *_WITHOUT[name])
    return rules


def differences(rules: tuple[Rule, ...]) -> dict[str, list[str]]:
    """The rule names a table removed from the paper's and the ones it added (the summary's `fsm_rules`)."""
    names = [rule.name for rule in rules]
    return {"removed": [name for name in RULE_NAMES if name not in names],
            "added": [name for name in names if name not in RULE_NAMES]}


def _first(tr, step: Step, chained: bool) -> Rule | None:
    for rule in tr.rules:
        if rule.source is tr.state and rule.chained is chained and rule.guard(tr, step):
            return rule
    return None


def _fire(rule: Rule, tr, step: Step) -> None:
    step.rules.append(rule.name)
    if rule.event is not None:
        step.events.append(rule.event)
    if rule.action is not None:
        rule.action(tr, step)
    tr.state = rule.next


def run_step(tr, step: Step):
    """Fire the chained rules, take the command of the state arrived at, then fire an after rule."""
    for _ in tr.rules:  # a chain visits every rule at most once
        rule = _first(tr, step, chained=True)
        if rule is None:
            break
        _fire(rule, tr, step)
    out = tr.command(step)
    rule = _first(tr, step, chained=False)
    if rule is not None:
        _fire(rule, tr, step)
    return out

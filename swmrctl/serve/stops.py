"""A tracker that can be told to stop (`swmrctl serve`: an empty path, a newer path, a missing map transform):
the paper's FSM with four rules more, as every variant of it is made (swmrctl.tracker.fsm: rules added, never a
branch elsewhere).

stop_requested_at_rest   NoICR or Ready (the base at rest, wheels steering at most): the run ends there
stop_requested           Starting or Moving: Stopping, with k_stop as the drives' deceleration bound allows
                         (the stop planner's bounded_k_stop), along the ICR of the moment
and no final approach after a requested stop (it would drive on to the path's end).
"""

from __future__ import annotations

from dataclasses import replace

from ..interfaces import State
from ..tracker import Tracker
from ..tracker import fsm

STOP_REQUESTED = "stop_requested"
STOP_REQUESTED_AT_REST = "stop_requested_at_rest"


def _requested(tr, step: fsm.Step) -> bool:
    return tr.stop_request is not None and not tr.finished


def _end_here(tr, step: fsm.Step) -> None:
    tr.finish(step.meas)


def _stop_now(tr, step: fsm.Step) -> None:
    if tr.phase.held_beta is None:
        tr.phase.hold(step.meas.beta)
    gain = tr.planner.bounded_k_stop(tr.estimate.twist(step.meas.beta[0]))
    tr.begin_stopping(step, STOP_REQUESTED, gain)


def _no_approach_after_a_request(rule: fsm.Rule) -> fsm.Rule:
    guard = rule.guard

    def unless_requested(tr, step: fsm.Step) -> bool:
        return tr.stop_request is None and guard(tr, step)

    return replace(rule, guard=unless_requested)


def stoppable_rules(rules: tuple[fsm.Rule, ...]) -> tuple[fsm.Rule, ...]:
    """`rules` with the requested stop first (it is asked before any other rule of its states)."""
    added = tuple(
        fsm.Rule(STOP_REQUESTED_AT_REST, state, _requested, _end_here, State.READY, event="stop requested at rest")
        for state in (State.NOICR, State.READY)
    ) + tuple(
        fsm.Rule(STOP_REQUESTED, state, _requested, _stop_now, State.STOPPING, event="stop requested: stopping")
        for state in (State.STARTING, State.MOVING)
    )
    kept = tuple(_no_approach_after_a_request(r) if r.name == "final_approach" else r for r in rules)
    return added + kept


class StoppableTracker(Tracker):
    """A Tracker whose run ends early, brought to rest, once `request_stop` is called."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.rules = stoppable_rules(self.rules)
        self.stop_request: str | None = None  # why the run is to stop (None: it is not)

    def request_stop(self, why: str) -> None:
        if self.stop_request is None:
            self.stop_request = why

"""The tracker: a table-driven FSM (fsm), a pure stop planner (stop_planner), the v_1S/omega estimator
(reduced_state), what the open-loop states and Moving command (open_loop, closed_loop), and their
composition (tracker), which holds a run's state."""

from .fsm import StepInfo
from .tracker import Tracker

__all__ = ["StepInfo", "Tracker"]

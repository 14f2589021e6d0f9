"""The tracker's run state in parts, each changed through its methods (the FSM's actions and the states' commands
call them; Tracker exposes their fields under the names it always had: Alias).

OpenLoopPhase    what Starting and Stopping roll along: the held steering, the curvature, Starting's acceleration,
                 Stopping's gain, planned rest pose and steps taken, and when the reference starts
NoIcrRegulation  NoICR's steering regulation: the configuration it steers to, where it has commanded the wheels,
                 whether its last step has landed them there
MovingState      Moving's: the wheels' steering set-points, the stop planner's and CatchUp's memory, the rule hold,
                 the rule that ended Moving and the backend's failures and fallbacks
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from .closed_loop import RuleHold


class Alias:
    """A tracker attribute that is a field of one of its parts (read and written through it): `held_beta =
    Alias("phase")` makes tracker.held_beta tracker.phase.held_beta; `name` when the field is named otherwise."""

    def __init__(self, part: str, name: str | None = None):
        self.part, self.name = part, name

    def __set_name__(self, owner, name: str) -> None:
        self.name = self.name or name

    def __get__(self, obj, owner=None):
        return self if obj is None else getattr(getattr(obj, self.part), self.name)

    def __set__(self, obj, value) -> None:
        setattr(getattr(obj, self.part), self.name, value)


class OpenLoopPhase:
    """The start/stop state of the open-loop phases (open_loop's Starting and Stopping commands read it)."""

    def __init__(self, a_init: float, k_stop: float):
        self.t_start: float | None = None  # when the reference starts
        self.held_beta: np.ndarray | None = None  # the steering held through Starting or Stopping
        self.kappa = 0.0  # the open-loop phase's curvature
        self.a_sign = 1.0  # Starting accelerates v_1S by a_sign * start_accel
        self.start_accel = a_init  # (a final approach's: the fastest joint's acceleration is a_init)
        self.stop_gain = k_stop  # K of the current (or last) Stopping phase
        self.stop_rest: np.ndarray | None = None  # the rest pose Stopping plans to come to
        self.stopping_steps = 0  # Stopping steps taken in the current Stopping phase

    def start(self, beta: np.ndarray, kappa: float, a_sign: float, accel: float, t_start: float | None = None) -> None:
        """Starting begins along the steering `beta` (kept, copied), accelerating v_1S by a_sign * accel; the
        reference starts at t_start (None: its clock is left as it is)."""
        self.held_beta = beta.copy()
        self.kappa, self.a_sign, self.start_accel = kappa, a_sign, accel
        if t_start is not None:
            self.t_start = t_start

    def advance_reference(self, by: float) -> None:
        """The reference's clock moved on by `by` seconds (fsm._join_reference)."""
        self.t_start -= by

    def hold(self, beta: np.ndarray) -> None:
        """The steering held from here (a copy of `beta`)."""
        self.held_beta = beta.copy()

    def stop(self, gain: float, kappa: float, rest: np.ndarray) -> None:
        """Stopping begins with gain K = `gain` along the curvature `kappa` towards the rest pose `rest`."""
        self.stop_gain, self.kappa, self.stop_rest = gain, kappa, rest
        self.stopping_steps = 0  # the exit rule is asked from the next step on

    def stopped(self, gain: float, rest: np.ndarray) -> None:
        """A Stopping step has been commanded with the (re-planned) gain and rest pose."""
        self.stop_gain, self.stop_rest = gain, rest
        self.stopping_steps += 1

    def fault(self, beta: np.ndarray) -> None:
        """A fault's rest ramp: the steering held at `beta`, Stopping from its first step."""
        self.held_beta = beta.copy()
        self.stopping_steps = 0


# NoICR's landing under steering noise. Every wheel's measured error within noicr_tolerance at one step is the test
# without noise; a measurement noise well above the tolerance (5 mrad against 1 mrad: the chance that 8 wheels are
# all within it at once is 10^-6 a step) never passes it, and NoICR steered on for the rest of the run. So NoICR
# also lands once every wheel's error averaged over the last NOICR_WINDOW, and averaged over that window's later
# half, is within the tolerance: the regulation integrates gain x the measured error into the commanded angle, so a
# mean is the commanded angle's move over its time divided by gain x that time, zero-mean noise averaged out, and a
# wheel still turning keeps it large. The later half's own mean keeps a wheel that overshot its target under lag
# and latency (5 mrad with 0.1 s and 2 periods) from landing where the whole window's mean passes through zero.
NOICR_WINDOW = 1.0  # s
# NoICR lasts at most NOICR_PATIENCE times the time its regulation needs to bring the largest error within the
# tolerance (settle_time), plus NOICR_WINDOW and NOICR_GRACE; beyond that the wheels are not following (a steering
# drive that does not turn, noise the average cannot beat) and the FSM ends NoICR (its rules noicr_overdue and
# final_approach_overdue).
NOICR_PATIENCE = 3.0
NOICR_GRACE = 1.0  # s


def settle_time(error: float, tolerance: float, gain: float, rate: float) -> float:
    """s the regulation needs to bring an `error` [rad] within `tolerance`: at the steering bound `rate` [rad/s] while
    gain x error exceeds it, then exponentially at `gain` [1/s]."""
    linear = min(error, rate / gain)
    return max(0.0, error - linear) / rate + math.log(max(linear / tolerance, 1.0)) / gain


class NoIcrRegulation:
    """NoICR's steering regulation (open_loop.noicr_command steps it)."""

    def __init__(self):
        self.target: np.ndarray | None = None  # the steering NoICR regulates to
        self.beta: np.ndarray | None = None  # the steering NoICR has commanded (None: from the measured)
        self.landed = False  # NoICR has commanded its final step onto the target
        self.began: float | None = None  # the time of NoICR's first step
        self.limit = math.inf  # s it may last (NOICR_PATIENCE), set at its first step
        self.errors: deque[np.ndarray] = deque()  # the measured errors of the last NOICR_WINDOW

    def aim(self, target: np.ndarray | None = None, beta: np.ndarray | None = None) -> None:
        """Regulate anew to `target` from the commanded steering `beta` (None: chosen at NoICR's first step, from
        the measured angle)."""
        self.target, self.beta, self.landed = target, beta, False
        self.began, self.limit, self.errors = None, math.inf, deque()

    def chosen(self, target: np.ndarray) -> None:
        """NoICR's first step has chosen the configuration to steer to."""
        self.target = target

    def rates(self, measured: np.ndarray, tolerance: float, gain: float, period: float, t: float = 0.0,
              rate: float = math.inf) -> np.ndarray:
        """The steering rates of a step at time `t` from the `measured` steering: `gain` times the error, or the last
        step's that lands on the target once every wheel is within `tolerance` of it, at this step or on average
        over the last NOICR_WINDOW and its later half (`rate`: the steering bound, for how long NoICR may last)."""
        error = self.target - measured
        if self.began is None:
            self.began, self.errors = t, deque(maxlen=max(1, round(NOICR_WINDOW / period)))
            needed = settle_time(float(np.max(np.abs(error))), tolerance, gain, rate)
            self.limit = NOICR_PATIENCE * needed + NOICR_WINDOW + NOICR_GRACE
        self.errors.append(error)
        if np.max(np.abs(error)) <= tolerance:
            self.landed = True
            return error / period  # the last step lands exactly on the target configuration
        if len(self.errors) == self.errors.maxlen:
            window = np.asarray(self.errors)
            recent = np.mean(window[len(window) // 2:], axis=0)
            if max(np.max(np.abs(np.mean(window, axis=0))), np.max(np.abs(recent))) <= tolerance:
                self.landed = True
                return recent / period  # onto the target as far as the noisy measurements tell
        return gain * error

    def overdue(self, t: float) -> bool:
        """NoICR has lasted longer than it may (NOICR_PATIENCE): its wheels have not landed, or admit no ICR there."""
        return self.began is not None and t - self.began > self.limit

    def commanded(self, beta: np.ndarray) -> None:
        """Where this step's command tells the wheels to be at the next."""
        self.beta = beta


class MovingState:
    """Moving's state (closed_loop's command and stop decision, the FSM's activation and stop actions)."""

    def __init__(self):
        # where every wheel is commanded to be; the coordinated wheels' move only by their commanded rates
        self.beta_set: np.ndarray | None = None
        self.caught_up = None  # what CatchUp keeps once it has begun (stop_planner.Followed)
        self.joined_at = 0.0  # the reference time at which Moving began (after fsm._join_reference)
        self.rest_error = None  # the stop planner's Approach at the last step: how its predicted landing has gone
        self.hold = RuleHold()  # a stop rule's decision, held before it ends Moving
        self.moving_ended_by: str | None = None  # the rule that ended Moving
        self.nmpc_failures = 0
        self.fallback_steps = 0

    def activate(self, beta: np.ndarray) -> None:
        """Moving begins with every wheel's set-point at `beta` (copied)."""
        self.beta_set = beta.copy()

    def joined(self, clock: float) -> None:
        """Moving follows the reference from its time `clock` on (fsm._join_reference)."""
        self.joined_at = clock

    def steering_set(self, beta1: float) -> np.ndarray:
        """The set-points of this step, wheel 1's the measured angle (it is steered by omega_1, not from one)."""
        self.beta_set[0] = beta1
        return self.beta_set

    def steered(self, beta: np.ndarray) -> None:
        """Where this step's command tells every wheel to be at the next (the set-points' move by their rates)."""
        self.beta_set = beta

    def planned(self, rest_error, caught_up) -> None:
        """The stop planner's Approach and CatchUp's reference time at this step, for the next."""
        self.rest_error, self.caught_up = rest_error, caught_up

    def solved(self, ok: bool) -> None:
        """The backend has solved a step (ok) or failed."""
        self.nmpc_failures += 0 if ok else 1

    def fell_back(self) -> None:
        """A step commanded the NMPC's fallback."""
        self.fallback_steps += 1

    def ended_by(self, rule: str, unless_ended: bool = False) -> None:
        """Moving has ended by `rule` (unless_ended: only if nothing ended it before)."""
        if not unless_ended or self.moving_ended_by is None:
            self.moving_ended_by = rule

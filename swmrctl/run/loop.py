"""One tracking run: the control loop. Every step goes to the run's StepRecord (swmrctl.run.steps: what the
summary is made of, swmrctl.run.summary) and, as it happens, to a log sink (swmrctl.run.folder.LogWriter: log.csv);
the steps' objects stay in memory only when a caller asks for them (keep_rows)."""

from __future__ import annotations

import gc
import math
import signal
import threading
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from ..errors import RunFailed
from ..interfaces import Bounds, Measurement, State, Target, WheelCommand
from ..tracker import StepInfo, Tracker
from .steps import END_WINDOW, VIOLATION_TOLERANCE, StepRecord

EVENTS_KEPT = 512  # the run's first and its last events kept (RunLog.events); those between are counted



@dataclass
class StepRow:
    t: float
    info: StepInfo
    cmd: WheelCommand  # what was sent, after the safety clamp
    raw: WheelCommand  # what the controller asked for
    step_ms: float
    slip: float
    true_pose: np.ndarray | None = None  # (x, y, theta) of the base, when the target knows it


class LogSink(Protocol):
    """Where the loop writes every step as it happens (swmrctl.run.folder.LogWriter)."""

    def write(self, row: StepRow, e_p: float, e_theta: float) -> None: ...


class LogWriteFailed(RuntimeError):
    """The log could not be written (a full disk): the run stops, as for any failure while moving."""


@dataclass
class RunLog:
    period: float  # the control period [s]
    keep_rows: bool = False  # keep every StepRow in `rows` (tests, figures of one run); the summary needs none
    rows: list[StepRow] = field(default_factory=list)
    steps: StepRecord = field(init=False)
    wall_s: float = float("nan")  # wall time of the whole loop: target, tracker and log, every step
    counters: dict = field(default_factory=dict)  # the target's (Target.counters), into the summary as they are
    failure: str | None = None  # why the loop ended before the run did (the robot brought to rest)
    log_failure: str | None = None  # why log.csv holds fewer steps than were run (then the summary covers those)

    def __post_init__(self):
        self.steps = StepRecord(self.period, keep=self.keep_rows)
        # the events (t, text) in bounded memory: the first and the last EVENTS_KEPT, and how many between them
        # (a run whose solver fails at every step for an hour has an event a step)
        self._first_events: list[tuple[float, str]] = []
        self._last_events: deque[tuple[float, str]] = deque(maxlen=EVENTS_KEPT)
        self._left_out = 0
        self._left_out_from = math.nan  # the time of the first event left out

    @property
    def events(self) -> list[tuple[float, str]]:
        """The run's events in order, (t, text); beyond 2 EVENTS_KEPT, the first and the last EVENTS_KEPT with one
        event between them that says how many were left out there."""
        gap = [(self._left_out_from, f"{self._left_out} events left out (the summary keeps the first {EVENTS_KEPT} "
                                     f"and the last {EVENTS_KEPT})")] if self._left_out else []
        return self._first_events + gap + list(self._last_events)

    def _event(self, t: float, text: str) -> None:
        if len(self._first_events) < EVENTS_KEPT:
            self._first_events.append((t, text))
            return
        if len(self._last_events) == EVENTS_KEPT:
            if not self._left_out:
                self._left_out_from = self._last_events[0][0]
            self._left_out += 1
        self._last_events.append((t, text))

    def __len__(self) -> int:
        return len(self.steps)

    @property
    def violations(self) -> int:
        """Steps whose command the safety clamp had to change."""
        return int(self.steps.tally().sums["violated"])

    def add(self, row: StepRow, violated: bool, failures: int = 0, fallbacks: int = 0,
            end_window: bool = False) -> tuple[float, float]:
        """Record one step: the command `violated` the limits, the tracker counted `failures` solver failures and
        `fallbacks` fallback steps in it (`end_window`: it is in the summary's end-of-run window). Returns the step's
        (e_p, e_theta)."""
        for e in row.info.events:
            self._event(row.t, e)
        if self.keep_rows:
            self.rows.append(row)
        return self.steps.add(row, violated, failures, fallbacks, end_window)

    def truncate(self, steps: int, why: str) -> None:
        """Keep the first `steps` steps only (those log.csv holds); `why` says so in the summary."""
        if steps < len(self):
            last = self.steps.last_t(steps) if steps else -math.inf
            self.steps.truncate(steps)
            del self.rows[steps:]
            self._first_events = [(t, e) for t, e in self._first_events if t <= last]
            self._last_events = deque(((t, e) for t, e in self._last_events if t <= last), maxlen=EVENTS_KEPT)
            if not self._left_out_from <= last:  # every event left out came after the steps kept
                self._left_out, self._left_out_from = 0, math.nan
        self.log_failure = why


class LoopFailed(RunFailed):
    """The run failed while the robot moved (it was brought to rest first); `log` holds the steps so far, and
    `summary` their summary once the caller has made it; `interrupted`: by Ctrl-C, SIGTERM or SIGHUP."""

    def __init__(self, message: str, log: RunLog, interrupted: bool = False):
        super().__init__(message)
        self.log = log
        self.interrupted = interrupted
        self.summary: dict | None = None


def clamp_command(cmd: WheelCommand, u: np.ndarray, bounds: Bounds) -> tuple[WheelCommand, bool]:
    """Clip every wheel command to the hardware limits; report whether that changed anything."""
    lo_w, hi_w = bounds.steer_velocity
    lo_v, hi_v = bounds.drive_velocity
    lo_a, hi_a = bounds.drive_acceleration
    rates, drives, a = cmd.steer_rate, cmd.drive_velocity, float(u[0])
    tol = VIOLATION_TOLERANCE
    r, d = rates.tolist(), drives.tolist()  # a handful of numbers: plain floats are quicker than ufuncs
    violated = (min(r) < lo_w - tol or max(r) > hi_w + tol or min(d) < lo_v - tol
                or max(d) > hi_v + tol or a < lo_a - tol or a > hi_a + tol)
    if min(r) < lo_w or max(r) > hi_w:
        rates = np.minimum(np.maximum(rates, lo_w), hi_w)
    else:
        rates = rates.copy()
    if min(d) < lo_v or max(d) > hi_v:
        drives = np.minimum(np.maximum(drives, lo_v), hi_v)
    else:
        drives = drives.copy()
    return WheelCommand(cmd.beta.copy(), rates, drives), bool(violated)


def icr_world(tracker: Tracker, rows: list[StepRow]) -> np.ndarray:
    """(len(rows), 2): where each step's commanded wheels put the ICR in the world (seen from the step's pose
    estimate); NaN where they admit none (as Tracker.has_icr; or NoICR), or it is at infinity. The steps in one
    batch: the log's diagnostic, not the controller's (a second's worth at a time, swmrctl.run.folder.LogWriter)."""
    beta = np.array([r.cmd.beta for r in rows])
    chi = np.array([r.info.chi[:3] for r in rows])
    kin = tracker.kinematics
    twist, singular = kin.icr_twists(beta)
    tol = tracker.ctl.icr_tolerance
    admitted = (kin.misalignments(beta, twist) <= tol) & np.array([r.info.state != State.NOICR for r in rows])
    for i in np.flatnonzero(admitted & (singular[:, 1] <= tol)):  # axes on one line: the ICR the tracker picks
        twist[i] = tracker.icr_twist(beta[i])
    vx, vy, w = twist[:, 0], twist[:, 1], twist[:, 2]
    finite = np.abs(w) > 1e-9 * np.maximum(1.0, np.hypot(vx, vy))
    c, s = np.cos(chi[:, 2]), np.sin(chi[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):  # omega = 0: at infinity, NaN below
        px, py = -vy / w, vx / w  # the ICR in the body frame (as WheelKinematics.icr_point)
        world = np.column_stack([chi[:, 0] + c * px - s * py, chi[:, 1] + s * px + c * py])
    world[~(finite & admitted)] = np.nan
    return world


def run_loop(
    tracker: Tracker,
    target: Target,
    max_duration: float,
    on_step: Callable[[float, State], None] | None = None,
    realtime: bool = False,
    sink: LogSink | None = None,
    keep_rows: bool = False,
) -> RunLog:
    """Drive the target until the tracker is back at rest, every step into `sink` as it happens. Any failure
    (SIGINT, SIGTERM and SIGHUP among them) brings the robot to rest and raises LoopFailed (with the log so far)."""
    log = RunLog(tracker.period, keep_rows)
    last = _LastMeasured()
    loop_start = time.perf_counter()
    # The cyclic garbage collector would pause random control steps (the loop makes no cycles). Off for the run;
    # what exists now is frozen rather than collected (a collection of the solvers' objects takes ~0.1 s).
    gc_was_enabled = gc.isenabled()
    gc.disable()
    gc.freeze()
    with _stop_signals_interrupt():
        try:
            _steps(log, last, tracker, target, max_duration, on_step, realtime, sink)
            log.wall_s = time.perf_counter() - loop_start
            return log
        except BaseException as exc:
            log.failure = _failure_message(exc)
            if last.meas is not None:
                _rest_after_failure(log, last, tracker, target, realtime, sink, log.failure)
            log.wall_s = time.perf_counter() - loop_start
            raise LoopFailed(log.failure, log, isinstance(exc, KeyboardInterrupt)) from exc
        finally:
            log.counters = target.counters()
            gc.unfreeze()
            if gc_was_enabled:
                gc.enable()


@dataclass
class _LastMeasured:
    meas: Measurement | None = None  # the last measurement taken
    beta: np.ndarray | None = None  # the steering of the last usable measurement (what bring_to_rest holds)
    ramping: bool = False  # the failure's rest ramp is under way (a failure within it ends it: bring_to_rest)
    wall: float = 0.0  # when `meas` was taken (perf_counter)


# s: a failure this long after the last measurement (the loop stalled: a stopped process, a starved CPU) ramps the
# wheels down from rest, not from that measurement's speeds: what the wheels did since is unknown, and a driver's
# own command timeout (the MPO-700's 0.1 s) has stopped them meanwhile
STALE_MEASUREMENT = 0.1


def _steps(log: RunLog, last: _LastMeasured, tracker: Tracker, target: Target, max_duration: float, on_step,
           realtime: bool, sink: LogSink | None) -> None:
    clock = _Pace(tracker.period, realtime)
    while True:
        _one_step(log, last, tracker, target, target.measure(), on_step, sink)
        if tracker.finished:
            return
        if last.meas.t > max_duration:
            raise RunFailed(f"the robot did not come to rest within {max_duration:.0f} s")
        clock.wait()


class _Pace:
    """Keeps a real-time loop's steps on the period's grid: a step that sleeps `period` after its own work runs
    slow, and a robot would then travel further per step than the tracker integrates."""

    def __init__(self, period: float, realtime: bool):
        self.period, self.realtime = period, realtime
        self.next_step = time.perf_counter()  # when the next step is due

    def wait(self) -> None:
        if self.realtime:
            now = time.perf_counter()
            self.next_step = max(self.next_step + self.period, now - self.period)
            time.sleep(max(0.0, self.next_step - now))


def _one_step(log: RunLog, last: _LastMeasured, tracker: Tracker, target: Target, meas: Measurement, on_step,
              sink: LogSink | None) -> None:
    """Measure, step the tracker, clamp, command, record one control step."""
    truth = target.true_pose()
    last.meas, last.wall = meas, time.perf_counter()
    if np.all(np.isfinite(meas.beta)) and len(meas.beta) == tracker.n:
        last.beta = meas.beta
    failures, fallbacks = tracker.nmpc_failures, tracker.fallback_steps
    rested = bool(tracker.rests)  # (before the step: the step that comes to rest first is in the end window)
    t0 = time.perf_counter()
    raw, info = tracker.step(meas)
    cmd, violated = clamp_command(raw, info.u, tracker.robot.bounds)
    t1 = time.perf_counter()
    target.command(cmd)
    row = StepRow(meas.t, info, cmd, raw, (t1 - t0) * 1e3, target.slip, truth)
    ends = tracker.t_start is not None and meas.t >= tracker.t_start + tracker.ref.duration - END_WINDOW
    errors = log.add(row, violated, tracker.nmpc_failures - failures, tracker.fallback_steps - fallbacks,
                     ends and not rested)
    if sink is not None:
        sink.write(row, *errors)
    if on_step is not None:
        on_step(meas.t, info.state)


def _rest_after_failure(log: RunLog, last: _LastMeasured, tracker: Tracker, target: Target, realtime: bool,
                        sink: LogSink | None, why: str) -> None:
    """After a failure of the loop: the tracker's fault ramp (swmrctl.tracker.rest) brings the wheels to rest from
    their measured speeds, every step logged; a target that cannot be measured any more is ramped down from the last
    measurement. Ends with the target's own bring_to_rest, also when anything fails meanwhile."""
    if last.ramping:
        return
    last.ramping = True
    period = tracker.period
    try:
        if not tracker.finished:
            meas = last.meas
            if realtime and meas is not None and time.perf_counter() - last.wall > STALE_MEASUREMENT:
                meas = Measurement(meas.t, meas.pose, meas.beta, drive=np.zeros(tracker.n))
            tracker.fail(why, meas)
        clock = _Pace(period, realtime)
        measurable = True
        limit = last.meas.t + tracker.ramp.duration() + 2.0 + 10 * period if tracker.ramp else last.meas.t
        writing = sink if log.log_failure is None and getattr(sink, "error", None) is None else None
        while not tracker.finished and last.meas.t <= limit:
            clock.wait()
            meas = None
            if measurable:
                try:
                    meas = target.measure()
                except Exception:
                    measurable = False
            if meas is None:  # open loop: the last measurement, its time moved on, no measured drive
                prev = last.meas
                meas = Measurement(prev.t + period, prev.pose.copy(), prev.beta.copy())
            try:
                _one_step(log, last, tracker, target, meas, None, writing)
            except LogWriteFailed:
                writing = None
    except BaseException:
        pass
    finally:
        if last.beta is not None:
            target.bring_to_rest(last.beta)


@contextmanager
def _stop_signals_interrupt():
    """SIGTERM and SIGHUP end the loop as Ctrl-C does (the robot brought to rest, the run folder written; a second
    one meanwhile is ignored), unless something handles them already (the ROS targets do, from before the loop)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    heard: list[int] = []

    def interrupt(signum, frame):
        if not heard:
            heard.append(signum)
            raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = {s: signal.signal(s, interrupt) for s in (signal.SIGTERM, signal.SIGHUP)
                if signal.getsignal(s) is signal.SIG_DFL}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _failure_message(exc: BaseException) -> str:
    if isinstance(exc, RunFailed):
        return str(exc)
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted; the robot was brought to rest"
    if isinstance(exc, LogWriteFailed):
        return f"{exc}; the robot was brought to rest"
    return f"{type(exc).__name__} during the run: {exc}; the robot was brought to rest"

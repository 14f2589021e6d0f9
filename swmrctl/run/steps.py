"""What a run keeps of every control step for its summary, in bounded memory: running sums, extremes and counts,
a bounded reservoir of each timing for its percentiles, and the last WINDOW steps whole (what a log cut short by a
full disk may take back: RunLog.truncate). A run of an hour keeps what a run of a minute does (docs/files.md);
log.csv has every step, written as the run goes (swmrctl.run.folder). With `keep` (tests, the benchmark) every
step's floats are kept besides, column by column."""

from __future__ import annotations

import math
import random
from array import array
from collections import deque

import numpy as np

from ..interfaces import State
from ..kinematics import pose_errors

FLIP_THRESHOLD = 0.5  # rad in one step
END_WINDOW = 2.0  # s: the summary's end_of_run covers the reference's last seconds and what follows them
LATE_FACTOR = 1.5  # a step that comes more than this many periods after the one before is late
RESERVOIR = 16384  # timings kept for the percentiles: exact up to this many steps (3.6 min at 75 Hz), sampled beyond
WINDOW = 4096  # the last steps kept whole

STATES = tuple(State)
_CODE = {state: float(k) for k, state in enumerate(STATES)}
_MOVING = _CODE[State.MOVING]
VIOLATION_TOLERANCE = 1e-6  # beyond a limit by more than this is beyond it; a slack above it is active

# One float per step and name. drive_max, steer_max: the largest |v_iW|, |omega_i| the controller asked for;
# accel: |a|; flips: wheels told to be, at the end of the period, more than FLIP_THRESHOLD from where they were
# told to be a period before; failures, fallbacks: the tracker's solver failures and fallback steps in the step;
# x..theta_true: the pose fed to the controller and the true one (NaN: unknown); e_*: their errors against the
# step's reference pose; joint_speed: the smallest |v_iS|.
COLUMNS = ("t", "state", "violated", "flips", "failures", "fallbacks", "step_ms", "slip", "drive_max", "steer_max",
           "accel", "x", "y", "theta", "x_true", "y_true", "theta_true", "e_p", "e_theta", "e_p_true",
           "e_theta_true", "joint_speed", "slack", "stg_ms", "linearise_ms", "solve_ms")
_AT = {name: k for k, name in enumerate(COLUMNS)}


class Reservoir:
    """A uniform sample of at most `size` finite values of a stream (Vitter's algorithm R, seeded: a run's summary is
    the same every time); every value while there are no more than `size`."""

    def __init__(self, size: int = RESERVOIR, seed: int = 0):
        self.size, self.seen, self.values = size, 0, array("d")
        self._rng = random.Random(seed)

    def add(self, value: float) -> None:
        if not math.isfinite(value):
            return
        self.seen += 1
        if len(self.values) < self.size:
            self.values.append(value)
        else:
            j = self._rng.randrange(self.seen)
            if j < self.size:
                self.values[j] = value

    def copy(self) -> Reservoir:
        other = Reservoir(self.size)
        other.seen, other.values = self.seen, array("d", self.values)
        other._rng.setstate(self._rng.getstate())
        return other

    def percentile(self, q: float) -> float:
        return float(np.percentile(self.values, q)) if len(self.values) else float("nan")


def _max(a: float, b: float) -> float:
    """The larger of the running maximum `a` and `b`, a `b` that is not a number (NaN) left out."""
    return b if b > a else a


class Tally:
    """What the summary needs of a run's steps, added one at a time: a few dozen numbers and the reservoirs."""

    _SUMS = ("violated", "flips", "failures", "fallbacks")
    _MAXES = ("drive_max", "steer_max", "accel")
    _ERRORS = ("e_p", "e_theta", "e_p_true", "e_theta_true")
    _TIMES = ("stg_ms", "linearise_ms", "solve_ms")

    def __init__(self, period: float):
        self.period = period
        self.count = 0
        self.t_first = self.t_last = math.nan
        self.last: tuple = ()
        self.late = 0
        self.deadline_misses = 0  # steps whose wall time exceeded the control period
        self.states: list[State] = []  # the states the run went through, in order, one entry a visit
        self.sums = dict.fromkeys(self._SUMS, 0.0)
        self.maxes = dict.fromkeys(self._MAXES, -math.inf)
        self.slip = -math.inf
        self.moving = 0
        self.error_sums = dict.fromkeys(self._ERRORS, 0.0)
        self.error_maxes = dict.fromkeys(self._ERRORS, -math.inf)
        self.joint_speed = math.inf
        self.slack_steps = 0
        self.end_maxes: dict[str, float] | None = None  # steer_max, drive_max in the end-of-run window
        self.step_ms = Reservoir()
        self.maxes_step_ms = -math.inf
        self.phase_ms = {name: Reservoir(seed=k + 1) for k, name in enumerate(self._TIMES)}
        self.rest_ms = Reservoir(seed=9)

    def add(self, values: tuple, end_window: bool) -> None:
        at = _AT
        t = values[0]
        if self.count and t - self.t_last > LATE_FACTOR * self.period:
            self.late += 1
        if not self.count:
            self.t_first = t
        self.count += 1
        self.t_last, self.last = t, values
        state = STATES[int(values[1])]
        if not self.states or self.states[-1] is not state:
            self.states.append(state)
        for name in self._SUMS:
            self.sums[name] += values[at[name]]
        for name in self._MAXES:
            self.maxes[name] = _max(self.maxes[name], values[at[name]])
        slip = values[at["slip"]]
        if math.isfinite(slip):
            self.slip = max(self.slip, slip)
        step_ms = values[at["step_ms"]]
        self.step_ms.add(step_ms)
        self.maxes_step_ms = _max(self.maxes_step_ms, step_ms)
        if step_ms > 1e3 * self.period:
            self.deadline_misses += 1
        if end_window:
            ends = self.end_maxes or {"steer_max": -math.inf, "drive_max": -math.inf}
            self.end_maxes = {name: _max(ends[name], values[at[name]]) for name in ends}
        if values[1] == _MOVING:
            self.moving += 1
            for name in self._ERRORS:
                value = values[at[name]]
                self.error_sums[name] += value
                self.error_maxes[name] = _max(self.error_maxes[name], value)
            self.joint_speed = min(self.joint_speed, values[at["joint_speed"]])
            self.slack_steps += values[at["slack"]] > VIOLATION_TOLERANCE
            phases = [values[at[name]] for name in self._TIMES]
            for name, value in zip(self._TIMES, phases):
                self.phase_ms[name].add(value)
            self.rest_ms.add(step_ms - sum(phases))

    def copy(self) -> Tally:
        other = Tally.__new__(Tally)
        other.__dict__.update(self.__dict__)
        other.states = list(self.states)
        for name in ("sums", "maxes", "error_sums", "error_maxes"):
            setattr(other, name, dict(getattr(self, name)))
        other.end_maxes = None if self.end_maxes is None else dict(self.end_maxes)
        other.step_ms, other.rest_ms = self.step_ms.copy(), self.rest_ms.copy()
        other.phase_ms = {name: r.copy() for name, r in self.phase_ms.items()}
        return other

    def last_value(self, name: str) -> float:
        return self.last[_AT[name]]


class StepRecord:
    """The run's steps, in bounded memory: a Tally of those older than the last WINDOW, those kept whole
    (`keep`: every step's floats besides, column by column)."""

    def __init__(self, period: float, keep: bool = False):
        self.period = period
        self._done = Tally(period)  # the steps older than the window
        self._window: deque[tuple[tuple, bool]] = deque()
        self.columns = {name: array("d") for name in COLUMNS} if keep else None
        self._appenders = [column.append for column in self.columns.values()] if keep else None
        self._last_end: list[float] | None = None  # where the previous command told the wheels to be

    def __len__(self) -> int:
        return self._done.count + len(self._window)

    def add(self, row, violated: bool, failures: int, fallbacks: int, end_window: bool = False) -> tuple[float, float]:
        """Take one step (a swmrctl.run.loop.StepRow; `end_window`: it is in the summary's end-of-run window);
        returns its (e_p, e_theta), which log.csv has too."""
        info, raw = row.info, row.raw
        period, rates = self.period, raw.steer_rate.tolist()  # a handful of numbers: plain floats, no ufuncs
        end = [b + period * w for b, w in zip(raw.beta.tolist(), rates)]
        last = self._last_end
        flips = 0 if last is None else sum(abs(e - l) > FLIP_THRESHOLD for e, l in zip(end, last))
        self._last_end = end
        chi = info.chi.tolist()
        ref = info.ref_pose.tolist()
        e_p, e_theta = pose_errors(chi, ref)
        truth = row.true_pose
        e_true = (math.nan, math.nan) if truth is None else pose_errors(truth.tolist(), ref)
        truth = (math.nan,) * 3 if truth is None else truth.tolist()
        values = (
            row.t, _CODE[info.state], float(violated), flips, failures, fallbacks, row.step_ms, row.slip,
            max(map(abs, raw.drive_velocity.tolist())), max(map(abs, rates)), abs(float(info.u[0])),
            *chi[:3], *truth, e_p, e_theta, *e_true, min(map(abs, np.asarray(info.joint_speed).tolist())),
            info.slack, info.stg_ms, info.linearise_ms, info.solve_ms,
        )
        self._window.append((values, end_window))
        if len(self._window) > WINDOW:
            self._done.add(*self._window.popleft())
        if self._appenders is not None:
            for column, value in zip(self._appenders, values):
                column(value)
        return e_p, e_theta

    def tally(self) -> Tally:
        """The summary's numbers of every step taken."""
        tally = self._done.copy()
        for values, end_window in self._window:
            tally.add(values, end_window)
        return tally

    def last_t(self, steps: int) -> float:
        """The time of step `steps` - 1 (one of the window's, or the last one folded into the tally)."""
        kept = steps - self._done.count
        return self._window[kept - 1][0][0] if kept > 0 else self._done.t_last

    def truncate(self, steps: int) -> None:
        """Keep the first `steps` steps only (at least those older than the window: a log cut short by a full disk
        lags the run by a second of steps and a stop, not by WINDOW)."""
        kept = max(0, steps - self._done.count)
        while len(self._window) > kept:
            self._window.pop()
        if self.columns is not None:
            for column in self.columns.values():
                del column[steps:]

    def __getitem__(self, name: str) -> np.ndarray:
        """A column of every step (only with `keep`)."""
        return np.array(self.columns[name], dtype=float)  # a copy: the columns stay appendable

    def states(self) -> list[State]:
        return [STATES[int(code)] for code in self.columns["state"]]

    def mask(self, state: State) -> np.ndarray:
        return self["state"] == _CODE[state]

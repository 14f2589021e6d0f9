"""What a run keeps of every control step for its summary: a few floats a step (about 200 bytes, 55 MB for an
hour at 75 Hz), not the step's objects (3 KB a step); log.csv has the rest, written as the run goes
(swmrctl.run_folder)."""

from __future__ import annotations

import math
from array import array

import numpy as np

from .interfaces import State
from .kinematics import pose_errors

FLIP_THRESHOLD = 0.5  # rad in one step

STATES = tuple(State)
_CODE = {state: float(k) for k, state in enumerate(STATES)}

# One float per step and name. drive_max, steer_max: the largest |v_iW|, |omega_i| the controller asked for;
# accel: |a|; flips: wheels told to be, at the end of the period, more than FLIP_THRESHOLD from where they were
# told to be a period before; failures, fallbacks: the tracker's solver failures and fallback steps in the step;
# x..theta_true: the pose fed to the controller and the true one (NaN: unknown); e_*: their errors against the
# step's reference pose; joint_speed: the smallest |v_iS|.
COLUMNS = ("t", "state", "violated", "flips", "failures", "fallbacks", "step_ms", "slip", "drive_max", "steer_max",
           "accel", "x", "y", "theta", "x_true", "y_true", "theta_true", "e_p", "e_theta", "e_p_true",
           "e_theta_true", "joint_speed", "slack", "stg_ms", "linearise_ms", "solve_ms")


class StepRecord:
    """The per-step floats of a run, column by column (COLUMNS)."""

    def __init__(self, period: float):
        self.period = period
        self.columns = {name: array("d") for name in COLUMNS}
        self._appenders = [column.append for column in self.columns.values()]
        self._last_end: list[float] | None = None  # where the previous command told the wheels to be

    def __len__(self) -> int:
        return len(self.columns["t"])

    def add(self, row, violated: bool, failures: int, fallbacks: int) -> tuple[float, float]:
        """Take one step (a swmrctl.run.StepRow); returns its (e_p, e_theta), which log.csv has too."""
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
        for column, value in zip(self._appenders, values):
            column(value)
        return e_p, e_theta

    def truncate(self, steps: int) -> None:
        """Keep the first `steps` steps only."""
        for column in self.columns.values():
            del column[steps:]

    def __getitem__(self, name: str) -> np.ndarray:
        return np.array(self.columns[name], dtype=float)  # a copy: the columns stay appendable

    def states(self) -> list[State]:
        return [STATES[int(code)] for code in self.columns["state"]]

    def mask(self, state: State) -> np.ndarray:
        return self["state"] == _CODE[state]

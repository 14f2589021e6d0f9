"""When Moving ends, and with which gain Stopping decelerates: the stop planner.

Under Stopping's u = -K (v_1S, omega, 0) the twist decays as exp(-K t) at a fixed ICR, so the base
comes to rest after travelling one twist/K along its current arc: the predicted rest pose is
integrate_pose(pose, twist, 1/K). The planner compares it with the reference's final pose and
names the rule that fires (docs/method.md, section 3.2), asked in this order:

overrun            the reference time is beyond its duration + `overrun`
(nothing else is asked before duration - `stop_lead`)
turns_back         the state trajectory turns back, and some gain K >= k_stop lands the rest pose
                   within `stop_distance` and `stop_angle` of the final pose (K is that gain)
at_rest_on_goal    the rest pose is within those thresholds, the reference has ended and every joint
                   is slower than `stop_speed`: the NMPC has brought the base to rest there
nearest_rest       the rest pose is within the thresholds and no closer than at the previous step
closest_after_end  the reference has ended, the rest pose is outside the thresholds and farther than
                   at the previous step (the sign constraints keep the base moving: it gets no closer)

The planner is pure: it keeps nothing between steps. The caller keeps the predicted rest error it
returns and hands it back at the next step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config.robot import ControlConfig
from ..kinematics import WheelKinematics, integrate_pose, wrap_angle

OVERRUN = "overrun"
TURNS_BACK = "turns_back"
AT_REST_ON_GOAL = "at_rest_on_goal"
NEAREST_REST = "nearest_rest"
CLOSEST_AFTER_END = "closest_after_end"
STOP_RULES = (OVERRUN, TURNS_BACK, AT_REST_ON_GOAL, NEAREST_REST, CLOSEST_AFTER_END)  # in the order asked


@dataclass(frozen=True)
class StopDecision:
    rule: str  # one of STOP_RULES
    gain: float  # K of the Stopping phase it begins [1/s]


@dataclass(frozen=True)
class StopPlanner:
    """The stop rules of one run: the robot's kinematics and settings, the reference's end."""

    kinematics: WheelKinematics
    control: ControlConfig  # k_stop, stop_lead, overrun, stop_distance, stop_angle, stop_speed
    final_pose: np.ndarray  # the reference's final pose (x, y, theta)
    duration: float  # the reference's duration [s]
    deceleration: float  # what Stopping may ask of any wheel's drive [m/s^2] (the bound, shrunk)

    def decide(
        self, tau: float, pose: np.ndarray, twist: np.ndarray, turns_back: bool, rest_error: float | None
    ) -> tuple[StopDecision | None, float | None]:
        """(the decision, or None to stay in Moving; the predicted rest error to keep for the next step).

        tau: time in the reference [s]; pose: the measured pose; twist: the body twist of the estimated
        (beta_1, v_1S, omega); turns_back: the state trajectory reverses wheel 1 within the horizon;
        rest_error: what the previous step returned (None: not yet predicted).
        """
        ctl = self.control
        k_stop = self.bounded_k_stop(twist)
        if tau >= self.duration + ctl.overrun:
            return StopDecision(OVERRUN, k_stop), rest_error
        if tau < self.duration - ctl.stop_lead:
            return None, rest_error
        final = self.final_pose
        if turns_back:
            gain = self.turn_back_gain(pose, twist)
            if gain is not None:
                return StopDecision(TURNS_BACK, gain), rest_error
        rest = integrate_pose(pose, twist, 1.0 / k_stop)
        error = float(np.hypot(*(rest[:2] - final[:2])))
        previous = rest_error
        if self._on_goal(error, rest):
            if tau >= self.duration and np.max(self.kinematics.joint_speeds(twist)) < ctl.stop_speed:
                return StopDecision(AT_REST_ON_GOAL, k_stop), error
            if previous is not None and error >= previous:
                return StopDecision(NEAREST_REST, k_stop), error
            return None, error
        if tau >= self.duration and previous is not None and error > previous:
            return StopDecision(CLOSEST_AFTER_END, k_stop), error
        return None, error

    def stopping_gain(self, pose: np.ndarray, twist: np.ndarray, gain: float,
                      planned_rest: np.ndarray | None) -> tuple[float, np.ndarray]:
        """Stopping's gain at one of its steps, and the rest pose it now plans: (K, rest pose).

        The open-loop stop with K rests at integrate_pose(pose, twist, 1/K). While that stays within
        `stop_replan` of `planned_rest` (the rest pose planned so far; None: none yet, this one), K is kept: the world moves as the
        tracker's model says. Once it drifts further (the wheels lag their commands, odometry corrects the
        estimate of v_1S and omega), K is planned again from the measured pose: the K in [k_stop / 2, the
        deceleration bound] whose stop from here rests nearest the final pose.
        """
        rest = integrate_pose(pose, twist, 1.0 / gain)
        if planned_rest is None:
            return gain, rest
        if math.hypot(rest[0] - planned_rest[0], rest[1] - planned_rest[1]) <= self.control.stop_replan:
            return gain, planned_rest
        k_max = self._k_max(twist)
        if not math.isfinite(k_max):  # at rest: nothing left to plan
            return gain, rest
        k_min = 0.5 * self.control.k_stop
        return landing_gain(pose, twist, self.final_pose[:2], k_min, max(k_min, k_max))

    def _k_max(self, twist: np.ndarray) -> float:
        """The largest K under which no wheel's drive (and no joint) decelerates faster than `deceleration`:
        all of them decay as exp(-K t); inf at rest."""
        fastest = self._fastest_drive(twist)
        return self.deceleration / fastest if fastest > 0 else math.inf

    def bounded_k_stop(self, twist: np.ndarray) -> float:
        """k_stop, or less when its open-loop stop from `twist` would decelerate a wheel's drive (and v_1S: the input
        a = -K v_1S) faster than `deceleration`: at 0.53 m/s the default k_stop = 1/s asked the MPO-700 for
        a = -0.53 m/s² against its 0.5 m/s² bound."""
        return min(self.control.k_stop, self._k_max(twist))

    def _on_goal(self, error: float, rest: np.ndarray) -> bool:
        """A rest pose `error` away from the final pose is within stop_distance and stop_angle of it."""
        ctl = self.control
        return error <= ctl.stop_distance and abs(wrap_angle(rest[2] - self.final_pose[2])) <= ctl.stop_angle

    def turn_back_gain(self, pose: np.ndarray, twist: np.ndarray) -> float | None:
        """The gain K >= k_stop (as bounded by `bounded_k_stop`) whose open-loop stop comes to rest nearest the
        final pose, if it is close enough.

        Asked when Algorithm 1's state trajectory reverses wheel 1 within the horizon: near the end
        of a reference that the base does not follow exactly, its feedback asks the base to turn back
        at walking pace. The NMPC cannot follow that (the sign constraints forbid v_1S = 0, where
        H(chi) is singular), and as the base slows down its problem degenerates: the wheels' steering
        rates grow as the joints slow and the SQP needs many iterations. Stopping from here instead
        with K raised so that the base comes to rest on the final pose ends the run where it should,
        without the NMPC's last, least regular second. K is bounded so that no wheel's drive (and no
        joint) decelerates faster than `deceleration`. None: no such K puts the rest pose within
        stop_distance and stop_angle (Moving goes on).
        """
        final = self.final_pose
        k_min = self.bounded_k_stop(twist)
        reach = math.hypot(twist[0], twist[1]) / k_min  # the longest stop: the arc is no longer than this
        if math.hypot(pose[0] - final[0], pose[1] - final[1]) > reach + self.control.stop_distance:
            return None  # far from the final pose: no search on every step of a long turn-back
        fastest = self._fastest_drive(twist)
        k_max = max(k_min, self.deceleration / fastest) if fastest > 0 else k_min
        gain, rest = landing_gain(pose, twist, final[:2], k_min, k_max)
        error = float(np.hypot(*(rest[:2] - final[:2])))
        return gain if self._on_goal(error, rest) else None

    def _fastest_drive(self, twist: np.ndarray) -> float:
        """A bound on every wheel's |v_iW| under the twist: |v_iS + d omega| <= |p_dot_iS| + d |omega|."""
        return float(np.max(self.kinematics.joint_speeds(twist))) + self.kinematics.d * abs(float(twist[2]))

    def safe_gain(self, twist: np.ndarray, k_cap: float) -> float:
        """The largest K <= k_cap whose open-loop stop decelerates no wheel's drive faster than `deceleration`.

        Under u = -K (v_1S, omega, 0) every v_iW decays as exp(-K t): its deceleration is largest at the start,
        K |v_iW|. The safety stop of a run without Stopping uses it (k_cap: one control period's worth, 1/T).
        """
        fastest = self._fastest_drive(twist)
        return min(k_cap, self.deceleration / fastest) if fastest > 0 else k_cap


def landing_gain(
    pose: np.ndarray, twist: np.ndarray, target_xy: np.ndarray, k_min: float, k_max: float
) -> tuple[float, np.ndarray]:
    """Gain K in [k_min, k_max] whose open-loop stop comes to rest nearest target_xy; (K, rest pose).

    Under u = -K (v_1S, omega, 0) the twist decays as exp(-K t) at a fixed ICR, so the base comes to
    rest after travelling one twist/K along its current arc: the rest pose is integrate_pose(pose,
    twist, h) with h = 1/K. The distance to the target is searched over h on a grid, then refined
    between the best point's neighbours.
    """
    def distance(h: float) -> float:
        rest = integrate_pose(pose, twist, h)
        return math.hypot(rest[0] - target_xy[0], rest[1] - target_xy[1])

    h = np.geomspace(1.0 / k_max, 1.0 / k_min, 17) if k_max > k_min else np.array([1.0 / k_min])
    d = [distance(x) for x in h]
    i = int(np.argmin(d))
    best_h = float(h[i])
    if h.size > 1:
        lo, hi = h[max(i - 1, 0)], h[min(i + 1, h.size - 1)]
        x, fx = bounded_minimum(distance, float(lo), float(hi), xatol=1e-9)
        if fx < d[i]:
            best_h = x
    return 1.0 / best_h, integrate_pose(pose, twist, best_h)


def bounded_minimum(f, a: float, b: float, xatol: float, max_evaluations: int = 500) -> tuple[float, float]:
    """(x, f(x)) at a local minimum of f on [a, b]: Brent's method (golden sections and parabolic steps).

    The steps of scipy.optimize.minimize_scalar(method="bounded") one by one, so that the results are
    the same to the last bit, without importing scipy.optimize (~0.4 s) in the middle of a run.
    """
    sqrt_eps = math.sqrt(2.2e-16)
    golden_mean = 0.5 * (3.0 - math.sqrt(5.0))
    fulc = a + golden_mean * (b - a)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    fx = f(xf)
    evaluations = 1
    ffulc = fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = sqrt_eps * abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while abs(xf - xm) > tol2 - 0.5 * (b - a):
        golden = True
        if abs(e) > tol1:  # try a parabola through the three best points
            golden = False
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r, e = e, rat
            if abs(p) < abs(0.5 * q * r) and p > q * (a - xf) and p < q * (b - xf):
                rat = (p + 0.0) / q
                x = xf + rat
                if (x - a) < tol2 or (b - x) < tol2:
                    rat = tol1 * (1.0 if xm - xf >= 0.0 else -1.0)
            else:
                golden = True
        if golden:
            e = (a - xf) if xf >= xm else (b - xf)
            rat = golden_mean * e
        x = xf + (1.0 if rat >= 0.0 else -1.0) * max(abs(rat), tol1)
        fu = f(x)
        evaluations += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if fu <= fnfc or nfc == xf:
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif fu <= ffulc or fulc == xf or fulc == nfc:
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = sqrt_eps * abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if evaluations >= max_evaluations:
            break
    return xf, fx

"""When Moving ends, and with which gain Stopping decelerates: the stop planner.

Under Stopping's u = -K (v_1S, omega, 0) the twist decays as exp(-K t) at a fixed ICR, and Stopping ends
once every joint is slower than `stop_speed`: the base comes to rest after travelling twist/K along its
current arc, less the tail below stop_speed, so the predicted rest pose is integrate_pose(pose, twist,
(1 - stop_speed / the fastest joint's speed) / K) (`rest_pose`). The rest pose is compared with the
reference's final pose as a pose: the *landing error* is the distance in (x, y, l theta), l =
stop_distance / stop_angle (`landing_error`), and at every step the planner takes the gain K in
[k_stop, the deceleration bound] whose rest pose has the least landing error (`landing_gain`). It is *on
the goal* when within `stop_distance` and `stop_angle` of the final pose. The planner names the rule that
fires (docs/method.md, section 3.2), asked in this order:

overrun            the reference time is beyond its duration + `overrun` (K = k_stop)
(nothing else is asked before duration - `stop_lead`)
turns_back         the state trajectory turns back, and the landing rest pose is on the goal
at_rest_on_goal    the rest pose is on the goal, the reference has ended and every joint is slower than
                   `stop_speed`: the NMPC has brought the base to rest there
nearest_rest       the rest pose is on the goal and its landing error has risen `stop_margin` above the
                   least it has been since it came on the goal (measurement noise makes it jitter)
closest_after_end  the reference has ended, the rest pose is not on the goal and its landing error has
                   risen `stop_margin` above the least since (the sign constraints keep the base moving)
crawling           the rest pose is not on the goal and a joint has slowed below `crawl_speed` (half the sign
                   constraints' epsilon): the NMPC's model degenerates there (its steering rates grow without
                   bound as the joints slow), and the base is not going to land

K never exceeds the control rate 1/T: Stopping's speed falls by (1 - K T) a period.

The planner is pure: it keeps nothing between steps. The caller keeps the `Approach` it returns (the
least landing error of the current approach) and hands it back at the next step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from ..config.robot import ControlConfig
from ..kinematics import WheelKinematics, integrate_pose, pose_step, wrap_angle
from .nearest import pose_distances

OVERRUN = "overrun"
TURNS_BACK = "turns_back"
AT_REST_ON_GOAL = "at_rest_on_goal"
NEAREST_REST = "nearest_rest"
CLOSEST_AFTER_END = "closest_after_end"
CRAWLING = "crawling"
# CatchUp: a heading error of 1 rad weighs as this many robot sizes (the largest |S_i|), and the reference's
# remaining stretch decelerates at this fraction of the drives' deceleration bound (docs/method.md, 3.2)
CATCH_UP_HEADING = 3.0
CATCH_UP_BRAKING = 0.5
TABLE_POINTS = 801  # CatchUp's table of the reference's last 2 stop_lead seconds
# CatchUp gives up (the clock's time from then on) once its followed time has moved on by less than STALL_RATE
# times the clock over STALL_WINDOW s of the clock: the base does not progress along the reference it follows
STALL_WINDOW = 1.0
STALL_RATE = 0.1
STOP_RULES = (OVERRUN, TURNS_BACK, AT_REST_ON_GOAL, NEAREST_REST, CLOSEST_AFTER_END, CRAWLING)  # in the order asked


@dataclass(frozen=True)
class StopDecision:
    rule: str  # one of STOP_RULES
    gain: float  # K of the Stopping phase it begins [1/s]


@dataclass(frozen=True)
class Approach:
    """How the predicted landing has gone since the rest pose came on the goal, or since the reference ended
    (with the rest pose off it): the least landing error of that stretch."""

    least: float  # m
    on_goal: bool
    ended: bool

    def risen(self, error: float, on_goal: bool, ended: bool, margin: float) -> bool:
        """Within the same stretch, `error` is `margin` or more above the least."""
        return (on_goal, ended) == (self.on_goal, self.ended) and error >= self.least + margin

    def then(self, error: float, on_goal: bool, ended: bool) -> Approach:
        """This approach after a step with landing error `error`."""
        if (on_goal, ended) != (self.on_goal, self.ended):
            return Approach(error, on_goal, ended)
        return Approach(min(self.least, error), on_goal, ended)


@dataclass(frozen=True)
class StopPlanner:
    """The stop rules of one run: the robot's kinematics and settings, the reference's end."""

    kinematics: WheelKinematics
    control: ControlConfig  # k_stop, stop_lead, overrun, stop_distance, stop_angle, stop_speed
    final_pose: np.ndarray  # the reference's final pose (x, y, theta)
    duration: float  # the reference's duration [s]
    deceleration: float  # what Stopping may ask of any wheel's drive [m/s^2] (the bound, shrunk)
    crawl_speed: float = 0.0  # m/s: off the goal, Moving ends once a joint is slower than this (0: never)

    def decide(
        self, tau: float, pose: np.ndarray, twist: np.ndarray, turns_back: bool, approach: Approach | None,
        clock: float | None = None,
    ) -> tuple[StopDecision | None, Approach | None]:
        """(the decision, or None to stay in Moving; the approach to keep for the next step).

        tau: time in the reference [s] (the one the NMPC follows: CatchUp's); pose: the measured pose; twist: the
        body twist of the estimated (beta_1, v_1S, omega); turns_back: the state trajectory reverses wheel 1 within
        the horizon; approach: what the previous step returned (None: not yet predicted); clock: the clock's
        reference time, which the overrun counts (default tau).
        """
        ctl = self.control
        k_stop = self.bounded_k_stop(twist)
        if (tau if clock is None else clock) >= self.duration + ctl.overrun:
            return StopDecision(OVERRUN, k_stop), approach
        if tau < self.duration - ctl.stop_lead:
            return None, approach
        if turns_back:
            gain = self.turn_back_gain(pose, twist)
            if gain is not None:
                return StopDecision(TURNS_BACK, gain), approach
        gain, rest = self.landing(pose, twist, k_stop)
        error = self.landing_error(rest)
        on_goal, ended = self.on_goal(rest), tau >= self.duration
        risen = approach is not None and approach.risen(error, on_goal, ended, ctl.stop_margin)
        kept = Approach(error, on_goal, ended) if approach is None else approach.then(error, on_goal, ended)
        if on_goal:
            if ended and self.kinematics.fastest_joint_speed(twist) < ctl.stop_speed:
                return StopDecision(AT_REST_ON_GOAL, gain), kept
            if risen:
                return StopDecision(NEAREST_REST, gain), kept
            return None, kept
        if ended and risen:
            return StopDecision(CLOSEST_AFTER_END, gain), kept
        if self.kinematics.slowest_joint_speed(twist) < self.crawl_speed:
            return StopDecision(CRAWLING, gain), kept
        return None, kept

    def stopping_gain(self, pose: np.ndarray, twist: np.ndarray, gain: float,
                      planned_rest: np.ndarray | None) -> tuple[float, np.ndarray]:
        """Stopping's gain at one of its steps, and the rest pose it now plans: (K, rest pose).

        The open-loop stop with K rests at rest_pose(pose, twist, K). While that stays within `stop_replan` of
        `planned_rest` (the rest pose planned so far; None: none yet, this one), K is kept: the world moves as
        the tracker's model says. Once it drifts further (the wheels slip or do not follow their commands), K is
        planned again from the measured pose: the K in [k_stop / 2, the deceleration bound] whose stop from
        here lands nearest the final pose.
        """
        rest = self.rest_pose(pose, twist, gain)
        if planned_rest is None:
            return gain, rest
        if math.hypot(rest[0] - planned_rest[0], rest[1] - planned_rest[1]) <= self.control.stop_replan:
            return gain, planned_rest
        if self._tail(twist) <= 0.0:  # slower than stop_speed: Stopping ends here, nothing left to plan
            return gain, rest
        return self.landing(pose, twist, 0.5 * self.control.k_stop)

    def rest_pose(self, pose: np.ndarray, twist: np.ndarray, gain: float) -> np.ndarray:
        """Where Stopping with gain K brings the base to rest from `pose` at `twist`: it travels twist/K along
        its arc less the tail below stop_speed, at which Stopping ends (rule at_rest)."""
        return integrate_pose(pose, twist, self._tail(twist) / gain)

    def landing(self, pose: np.ndarray, twist: np.ndarray, k_min: float) -> tuple[float, np.ndarray]:
        """(K, rest pose): the gain K in [k_min, K_max] (_k_max; k_min itself no more than K_max) whose stop rests
        with the least landing error; k_min when Stopping would end at once."""
        k_max = self._k_max(twist)
        k_min = min(k_min, k_max)  # never beyond the deceleration bound
        tail = self._tail(twist)
        if tail <= 0.0:  # slower than stop_speed: Stopping would end at once, the base rests here
            return k_min, np.array(pose, dtype=float)
        return landing_gain(pose, twist, self.final_pose, k_min, k_max, self._heading_weight(), tail)

    def landing_error(self, rest: np.ndarray) -> float:
        """The distance of a rest pose from the final pose in (x, y, l theta), l = stop_distance / stop_angle."""
        final = self.final_pose
        return math.hypot(rest[0] - final[0], rest[1] - final[1],
                          self._heading_weight() * math.remainder(rest[2] - final[2], 2.0 * math.pi))

    def _heading_weight(self) -> float:
        """l [m/rad]: a heading error of stop_angle weighs as much as a position error of stop_distance."""
        return self.control.stop_distance / self.control.stop_angle

    def _tail(self, twist: np.ndarray) -> float:
        """The fraction of twist/K that Stopping travels before every joint is slower than stop_speed
        (the speeds decay alike, so: 1 - stop_speed / the fastest joint's speed; 0 at or below it)."""
        fastest = self.kinematics.fastest_joint_speed(twist)
        return max(0.0, 1.0 - self.control.stop_speed / fastest) if fastest > 0 else 0.0

    def _k_max(self, twist: np.ndarray) -> float:
        """The largest K under which no wheel's drive (and no joint) decelerates faster than `deceleration` (all
        of them decay as exp(-K t)), and at most the control rate: Stopping's speed falls by (1 - K T) a period,
        which a larger K would turn round (it did: K = 157 1/s, 45 m/s^2, near rest)."""
        return self.safe_gain(twist, self.control.rate_hz)

    def bounded_k_stop(self, twist: np.ndarray) -> float:
        """k_stop, or less when its open-loop stop from `twist` would decelerate a wheel's drive (and v_1S: the input
        a = -K v_1S) faster than `deceleration`: at 0.53 m/s the default k_stop = 1/s asked the MPO-700 for
        a = -0.53 m/s² against its 0.5 m/s² bound."""
        return min(self.control.k_stop, self._k_max(twist))

    def on_goal(self, rest: np.ndarray) -> bool:
        """A rest pose within stop_distance and stop_angle of the final pose."""
        ctl, final = self.control, self.final_pose
        return (math.hypot(rest[0] - final[0], rest[1] - final[1]) <= ctl.stop_distance
                and abs(wrap_angle(rest[2] - final[2])) <= ctl.stop_angle)

    def turn_back_gain(self, pose: np.ndarray, twist: np.ndarray) -> float | None:
        """The gain K >= k_stop (as bounded by `bounded_k_stop`) whose open-loop stop lands nearest the final pose,
        if it lands on the goal.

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
        gain, rest = self.landing(pose, twist, k_min)
        return gain if self.on_goal(rest) else None

    def fastest_drive(self, twist: np.ndarray) -> float:
        """A bound on every wheel's |v_iW| under the twist: |v_iS + d omega| <= |p_dot_iS| + d |omega|."""
        return self.kinematics.fastest_joint_speed(twist) + self.kinematics.d * abs(float(twist[2]))

    def safe_gain(self, twist: np.ndarray, k_cap: float) -> float:
        """The largest K <= k_cap whose open-loop stop decelerates no wheel's drive faster than `deceleration`.

        Under u = -K (v_1S, omega, 0) every v_iW decays as exp(-K t): its deceleration is largest at the start,
        K |v_iW|. The safety stop of a run without Stopping uses it (k_cap: one control period's worth, 1/T).
        """
        fastest = self.fastest_drive(twist)
        return min(k_cap, self.deceleration / fastest) if fastest > 0 else k_cap


class Followed(NamedTuple):
    """What CatchUp keeps from a Moving step to the next once it has begun."""

    time: float  # the reference time followed
    since_clock: float  # the clock's time at which the stall check's window began ...
    since_time: float  # ... and the followed time then
    given_up: bool = False  # the followed time stalled: the clock's time to the end of Moving


@dataclass(frozen=True)
class CatchUp:
    """The reference clock of a base that has fallen behind its reference near the end (docs/method.md, 3.2).

    A reference faster than the wheels leaves the base behind at its end, and the reference then rests on its
    final pose: the NMPC brakes towards it at the bound, the state trajectory's feedback (underdamped at the
    shipped gains) overshoots in heading, and a base slowed far off the goal degenerates (the coordinating
    functions' steering rates grow as its joints slow) until `closest_after_end` or `crawling` ends Moving 4-9 cm
    off. So, from stop_lead before the end, once the reference pose nearest the base (in (x, y, l theta), l the
    landing's heading weight times `heading_scale`) lies more than `behind` seconds back in the reference, the
    NMPC follows the reference from that nearest time on instead of the clock's, never going back, and at a rate
    of the reference's time (<= 1) at which the reference's remaining stretch decelerates to rest at no more than
    `braking` m/s^2 in that metric: the base catches up with a reference it can follow down to the final pose, and
    the stop rules then land it on the goal as on a feasible reference.
    """

    sample: Callable  # the reference at times: (poses, their rates, their second derivatives)
    duration: float  # s
    lead: float  # s: catching up is asked no earlier than this before the reference's end (stop_lead)
    behind: float  # s: how far back the nearest reference time must lie for the catch-up to begin
    heading_weight: float  # m/rad of the metric (x, y, l theta)
    braking: float  # m/s^2: the reference's remaining stretch decelerates to rest at no more than this

    def __post_init__(self):
        # the reference's last 2 stop_lead seconds (the only ones clock searches), tabulated once: times, poses, the
        # length of the reference from each to its end and its speed there, in the metric (x, y, l theta)
        times = np.linspace(max(0.0, self.duration - 2.0 * self.lead), self.duration, TABLE_POINTS)
        poses, rates, _ = self.sample(times)
        step = np.diff(poses, axis=0)
        step[:, 2] *= self.heading_weight
        pieces = np.sqrt(np.sum(step * step, axis=1))
        remaining = np.concatenate([np.cumsum(pieces[::-1])[::-1], [0.0]])
        speed = np.sqrt(rates[:, 0] ** 2 + rates[:, 1] ** 2 + (self.heading_weight * rates[:, 2]) ** 2)
        object.__setattr__(self, "_table", (times, poses, remaining, speed))

    def clock(self, tau: float, pose: np.ndarray, engaged: Followed | None,
              floor: float = 0.0) -> tuple[float, float, Followed | None]:
        """(the reference time the NMPC follows, the rate of that time, what to keep for the next step).

        tau: the clock's reference time; engaged: what the previous step kept (None: not caught up yet, the
        clock's time at rate 1); floor: the reference time at which Moving began (fsm._join_reference).

        It does not begin where the nearest time is the floor: a base beside the stretch before the reference time
        at which the NMPC began to follow it has not fallen behind a reference that ran away (it started off the
        reference's start). A followed time that stalls (less than STALL_RATE of the clock over STALL_WINDOW) gives the catch-up up for
        the rest of Moving: a base beside a slow stretch of the reference (off the start of a short path, or beside
        its last centimetres with its heading off) had the reference held nearest it while it crawled, and nothing
        moved on until the overrun (0.14-0.75 m off); following the clock, it was tracked or the stop rules landed
        it."""
        end = self.duration
        if engaged is not None and engaged.given_up:
            return tau, 1.0, engaged
        if engaged is None and (tau < end - self.lead or tau <= 0.0):
            return tau, 1.0, None
        lo = max(0.0, floor, tau - self.lead) if engaged is None else engaged.time
        hi = max(lo, min(tau, end))
        nearest = self._nearest(pose, lo, hi)
        if engaged is None and (hi - nearest <= self.behind or (nearest <= floor and floor > 0.0)):
            return tau, 1.0, None  # following closely (past the end, the reference rests at its end), or off its start
        if nearest >= end:
            return end, 1.0, Followed(end, tau, end)
        kept = Followed(nearest, tau, nearest) if engaged is None else engaged._replace(time=nearest)
        if tau - kept.since_clock >= STALL_WINDOW:
            if nearest - kept.since_time < STALL_RATE * (tau - kept.since_clock):
                return tau, 1.0, kept._replace(given_up=True)
            kept = Followed(nearest, tau, nearest)
        return nearest, self._rate(nearest), kept

    def _distances(self, poses: np.ndarray, pose: np.ndarray) -> np.ndarray:
        return pose_distances(poses, pose, self.heading_weight)

    def _nearest(self, pose: np.ndarray, lo: float, hi: float) -> float:
        """The reference time in [lo, hi] whose pose is nearest `pose`: the nearest of the table's points in [lo, hi],
        then a grid of 21 between its neighbours and hi (one call of the reference; a tie with hi taken as hi)."""
        if hi <= lo:
            return hi
        times, poses = self._table[0], self._table[1]
        first, last = np.searchsorted(times, lo), np.searchsorted(times, hi, side="right")
        if last - first >= 1:
            i = first + int(np.argmin(self._distances(poses[first:last], pose)))
            a, b = max(lo, times[max(i - 1, 0)]), min(hi, times[min(i + 1, times.size - 1)])
        else:
            a, b = lo, hi
        grid = np.append(np.linspace(a, b, 21), hi)
        d = self._distances(self.sample(grid)[0], pose)
        j = int(np.argmin(d))
        return hi if d[-1] <= d[j] + 1e-9 else float(grid[j])

    def _rate(self, t: float) -> float:
        """The rate (<= 1) at which the reference's stretch from t to its end, of length s in the metric, ends at
        rest at `braking` from its speed v at t: sqrt(2 braking s) / v (s and v interpolated in the table)."""
        times, _, remaining, speeds = self._table
        length, speed = float(np.interp(t, times, remaining)), float(np.interp(t, times, speeds))
        feasible = math.sqrt(2.0 * self.braking * length)
        return 1.0 if speed <= feasible else feasible / speed

def landing_gain(
    pose: np.ndarray, twist: np.ndarray, target: np.ndarray, k_min: float, k_max: float,
    heading_weight: float = 0.0, tail: float = 1.0,
) -> tuple[float, np.ndarray]:
    """Gain K in [k_min, k_max] whose open-loop stop comes to rest nearest `target`; (K, rest pose).

    Under u = -K (v_1S, omega, 0) the twist decays as exp(-K t) at a fixed ICR, so the base comes to
    rest after travelling `tail` times twist/K along its current arc: the rest pose is integrate_pose(pose,
    twist, tail h) with h = 1/K. The distance to the target, (x, y) or with heading_weight > 0 (x, y,
    heading_weight theta) of the target pose (x, y, theta), is searched over h on a grid, then refined
    between the best point's neighbours.
    """
    px, py, th = (float(v) for v in pose)
    vx, vy, w = (float(v) for v in twist)
    tx, ty = float(target[0]), float(target[1])
    tth = float(target[2]) if heading_weight else 0.0  # a target of (x, y) alone has no heading
    c, s = math.cos(th), math.sin(th)

    def distance(h: float) -> float:  # of integrate_pose(pose, twist, tail * h), in plain floats
        rx, ry, rth = pose_step(px, py, th, c, s, vx, vy, w, tail * h)
        if heading_weight:
            return math.hypot(rx - tx, ry - ty, heading_weight * math.remainder(rth - tth, 2.0 * math.pi))
        return math.hypot(rx - tx, ry - ty)

    if k_max > k_min:  # 17 points, geometrically spaced from 1/k_max to 1/k_min
        shortest, ratio = 1.0 / k_max, k_max / k_min
        h = [shortest * ratio ** (j / 16) for j in range(16)] + [1.0 / k_min]
    else:
        h = [1.0 / k_min]
    d = [distance(v) for v in h]
    i = min(range(len(h)), key=d.__getitem__)
    best_h = h[i]
    if len(h) > 1:
        lo, hi = h[max(i - 1, 0)], h[min(i + 1, len(h) - 1)]
        x, fx = bounded_minimum(distance, lo, hi, xatol=1e-9)
        if fx < d[i]:
            best_h = x
    return 1.0 / best_h, integrate_pose(pose, twist, tail * best_h)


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

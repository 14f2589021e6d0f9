"""The final approach: from a rest pose off the final pose, one move along a fixed ICR onto it.

The open-loop stop has one degree of freedom, its gain K: it sets how far along the arc of the moment the base
comes to rest, not the heading it has there. A Moving that ends a little off in position *and* heading (wheels
that lag their commands leave the base behind its reference) lands where the arc allows. At rest the pose
error has three degrees of freedom, and one fixed-ICR motion has as many: any rigid displacement of the plane is
a rotation about one point (or a translation), so the base can be carried from its rest pose onto the final
pose by steering its wheels to that point's ICR (NoICR, at rest), accelerating along it (Starting) and stopping
with the landing gain (Stopping). `plan` chooses the move; the FSM's `final_approach*` rules carry it out
(`wanted`, `begin`, `start`, `stop_gain`, `stop`).

A wheel whose steering joint lies on that ICR could not roll (kinematics.icr_on_joint); the move is then a
translation onto the final position, and the heading is left to the next approach (a rotation, whose ICR is
the base's own origin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kinematics import WheelKinematics, pose_errors, twist_between


@dataclass(frozen=True)
class FinalApproach:
    """One move of the final approach."""

    twist: np.ndarray  # the body twist that carries the rest pose onto `target` in unit time
    beta: np.ndarray  # the wheel angles of its ICR, each the branch (mod pi) nearest the wheels' at rest
    target: np.ndarray  # the final pose, or its position with the rest pose's heading (a translation)
    length: float  # how far the fastest steering joint travels in the move [m]


def plan(kinematics: WheelKinematics, pose: np.ndarray, final: np.ndarray, beta: np.ndarray) -> FinalApproach | None:
    """The move from `pose` (at rest, wheels at `beta`) onto `final`; None when the base is on it already or no
    fixed-ICR move can be made (every candidate's ICR on a steering joint)."""
    pose = np.asarray(pose, dtype=float)
    for target in (np.asarray(final, dtype=float), np.array([final[0], final[1], pose[2]], dtype=float)):
        twist = twist_between(pose, target)
        length = kinematics.fastest_joint_speed(twist)
        if length <= 0.0 or kinematics.icr_on_joint(twist):
            continue
        return FinalApproach(twist, kinematics.steering_for(twist, beta), target, length)
    return None


# ------------------------------------------------------------------ what the FSM's rules ask and do
# Functions of the tracker (as open_loop's commands are), which keeps the run's state: final_approach (the move
# under way), approaches (how many begun), rests ((time, pose) at the end of every Stopping).
def wanted(tr, step) -> FinalApproach | None:
    """At rest after Stopping: the move from the measured pose, or None when the base is within approach_distance
    and approach_angle of the final pose, farther than goal_distance or goal_angle (a run that has not tracked
    its reference is not rescued), out of approaches, or no move can be made. Asked once per step."""
    if not step.approach_asked:
        step.approach_asked = True
        ctl, meas, final = tr.ctl, step.meas, tr.ref.final_pose()
        e_p, e_theta = pose_errors(meas.pose, final)
        off = e_p > ctl.approach_distance or e_theta > ctl.approach_angle
        near = e_p <= ctl.goal_distance and e_theta <= ctl.goal_angle
        if off and near and tr.approaches < ctl.approach_attempts:
            step.approach = plan(tr.kinematics, meas.pose, final, meas.beta)
    return step.approach


def stop_gain(tr, step) -> float | None:
    """In the move's Starting: K of the stop that lands nearest the final pose once the longest one (K_stop) would
    carry the base past it; None: accelerate on. Whatever the pose says (wheels that do not follow, a slipping
    base), the base is never sped up beyond twice what the planned move needs (the fastest joint travels L in it:
    k_stop L + stop_speed), nor a drive beyond half its bound: it stops there."""
    if not step.gain_asked:
        step.gain_asked = True
        twist = tr.estimate.twist(tr.held_beta[0])
        k_min = tr.planner.bounded_k_stop(twist)
        gain, _ = tr.planner.landing(step.meas.pose, twist, k_min)
        needed = tr.ctl.k_stop * tr.final_approach.length + tr.ctl.stop_speed
        fast = (tr.kinematics.fastest_joint_speed(twist) >= 2.0 * needed
                or tr.planner.fastest_drive(twist) >= 0.5 * tr.drive_hi)
        step.approach_gain = gain if gain > k_min or fast else None
    return step.approach_gain


def begin(tr, step) -> None:
    """At rest off the final pose -> NoICR: the wheels are steered to the move's ICR."""
    move = wanted(tr, step)
    tr.approach_begins(step.meas, move)
    tr.noicr.aim(move.beta, tr.held_beta.copy())  # NoICR steers on from where Stopping held the wheels
    e_p, e_theta = pose_errors(step.meas.pose, tr.ref.final_pose())
    step.events.append(f"final approach {tr.approaches}: {1e3 * e_p:.1f} mm / {1e3 * e_theta:.1f} mrad off")


def give_up(tr, step) -> None:
    """The move's NoICR has not landed the wheels on its ICR within its time (phases.NOICR_PATIENCE): the run ends at
    rest where the base is (within goal_distance and goal_angle: wanted), the wheels where they are."""
    step.events.append(f"final approach {tr.approaches}: not within {tr.ctl.noicr_tolerance:g} rad of its ICR "
                       f"after {tr.noicr.limit:.1f} s")
    tr.finish(step.meas)


def start(tr, step) -> None:
    """Ready -> Starting along the move's ICR: the steering held at its angles, the fastest joint accelerating at
    a_init."""
    move = tr.final_approach
    v1 = tr.kinematics.v1s(move.twist, move.beta[0])  # not 0: the ICR is on no steering joint
    tr.phase.start(move.beta, float(move.twist[2] / v1), 1.0 if v1 > 0 else -1.0, tr.ctl.a_init * abs(v1) / move.length)


def stop(tr, step) -> None:
    """The move's Starting -> Stopping with the landing gain."""
    tr.stop_here(step, stop_gain(tr, step))

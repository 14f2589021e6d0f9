"""What the open-loop states command (Sect. III): the base at rest, or rolling along a fixed ICR; no NMPC.

NoICR     every wheel steered towards the reference's start configuration (start_configuration), base at rest
          (or a final approach's ICR)
Ready     rest: steering held, no drive
Starting  along the held steering, u = (a_sign a, a_sign a kappa, 0), a = start_accel (a_init but in a final approach)
Stopping  along the held steering, u = (-K v_1S, -K omega, 0), K the stop planner's (re-planned at every step)

Each command is a function of the tracker, whose run state it reads and updates (as the FSM's actions do),
and of the step; it returns the wheel command and the step's StepInfo.
"""

from __future__ import annotations

import numpy as np

from ..interfaces import State, WheelCommand
from ..kinematics import WheelKinematics
from ..reference_table import TabulatedReference
from .fsm import Step


def reference_twist_body(ref: TabulatedReference, pose: np.ndarray) -> np.ndarray:
    """Direction in which the reference leaves its start, in the body frame of a robot at `pose`."""
    d = ref.start_direction()
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])


def start_configuration(kinematics: WheelKinematics, ref: TabulatedReference, pose: np.ndarray,
                        beta_now: np.ndarray) -> np.ndarray:
    """Wheel angles realising the reference's ICR at its start, each the nearest (mod pi) to beta_now."""
    twist = reference_twist_body(ref, pose)
    if kinematics.icr_on_joint(twist):
        # The reference's ICR sits on a steering joint, so that wheel could never start
        # rolling: start by translating along the reference's direction instead.
        twist = np.array([twist[0], twist[1], 0.0]) if np.hypot(twist[0], twist[1]) > 1e-9 else np.array([1.0, 0, 0])
    return kinematics.steering_for(twist, beta_now)


def fixed_icr_command(tr, beta: np.ndarray) -> tuple[WheelCommand, np.ndarray]:
    """Wheel commands at a fixed ICR: steering held at beta, each wheel rolling with its joint's speed v_iS
    for the estimated v_1S and omega; and those speeds."""
    twist = tr.estimate.twist(beta[0])
    drive, speed = tr.kinematics.drive_velocities(twist, beta)
    return WheelCommand(beta.copy(), np.zeros(tr.n), drive), speed


def noicr_command(tr, step: Step):
    """Steer every wheel towards the target at noicr_gain times its measured error, each period's command starting
    where the previous one told the wheel to be (tr.noicr_beta; from the measured angle when NoICR began). A
    position taken from the measurement instead would be stale by the command's latency, or noisy: a drive that
    tracks the commanded position would pull the wheels back or shake them while the drives roll by the full
    rate, and turn the base (MuJoCo, one period of latency: 47 mrad as two wheels steered 0.7 rad in place)."""
    meas = step.meas
    reg = tr.noicr
    if reg.target is None:
        reg.chosen(tr.start_configuration(meas.pose, meas.beta))
    beta = meas.beta if reg.beta is None else reg.beta
    rates = reg.rates(meas.beta, tr.ctl.noicr_tolerance, tr.ctl.noicr_gain, tr.period, meas.t,
                      min(-tr.steer_lo, tr.steer_hi))
    rates = np.clip(rates, tr.steer_lo, tr.steer_hi)
    # Base at rest: each wheel centre circles its joint, v_iW = d * omega_i (Sect. II-B).
    cmd = WheelCommand(beta.copy(), rates, tr.kinematics.d * rates)
    reg.commanded(beta + tr.period * rates)
    return cmd, tr.step_info(State.NOICR, step, np.zeros(3), np.zeros(tr.n), float("nan"))


def ready_command(tr, step: Step):
    beta = step.meas.beta
    info = tr.step_info(State.READY, step, np.zeros(3), np.zeros(tr.n), tr.kinematics.curvature(beta))
    return WheelCommand.rest(beta), info


def starting_command(tr, step: Step):
    cmd, speed = fixed_icr_command(tr, tr.held_beta)
    a = tr.a_sign * tr.start_accel
    u = np.array([a, a * tr.kappa, 0.0])
    info = tr.step_info(State.STARTING, step, u, speed, tr.kappa)
    tr.estimate.integrate(u)
    return cmd, info


def stopping_command(tr, step: Step):
    cmd, speed = fixed_icr_command(tr, tr.held_beta)
    est = tr.estimate
    gain, rest = tr.planner.stopping_gain(step.meas.pose, est.twist(tr.held_beta[0]), tr.stop_gain, tr.stop_rest)
    u = np.array([-gain * est.v, -gain * est.omega, 0.0])
    info = tr.step_info(State.STOPPING, step, u, speed, tr.kappa)
    est.integrate(u)
    tr.phase.stopped(gain, rest)
    return cmd, info

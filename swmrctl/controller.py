"""Everything symbolic the tracker needs for one robot, built (and compiled) once, never per step."""

from __future__ import annotations

import casadi as ca
import numpy as np

import solvers

from .compiled import fast
from .kinematics import WheelKinematics
from .model import SwmrModel
from .nmpc import Nmpc
from .ocp import OCP, OcpSettings
from .state_trajectory import state_trajectory_function, step_preparation_function


class Controller:
    def __init__(self, robot, solver: str = solvers.DEFAULT):
        self.robot = robot
        self.period = 1.0 / robot.control.rate_hz
        self.kinematics = WheelKinematics(robot.positions, robot.caster_offset)
        self.model = SwmrModel(self.kinematics)
        self.size = float(np.max(np.hypot(*self.kinematics.positions.T)))
        nm = robot.nmpc
        self.ocp = OCP(
            self.model,
            OcpSettings(
                horizon=nm.horizon,
                dt=nm.dt,
                control_period=self.period,
                w_state=tuple(nm.w_state),
                w_input=tuple(nm.w_input),
                slack_penalty=nm.slack_penalty,
                bound_margin=nm.bound_margin,
                sign_epsilon=nm.sign_epsilon,
            ),
            robot.bounds,
        )
        ctl = robot.control
        # Algorithm 1 (symbolic); the control loop calls it inside the compiled step preparation
        self.state_trajectory = state_trajectory_function(self.model, nm.horizon, nm.dt, ctl.kp, ctl.kd, ctl.dls_damping)
        preparation = fast(step_preparation_function(self.state_trajectory, nm.horizon, self.model.n))
        self._moving_commands = fast(self._moving_command_function())
        self.backend = solvers.create(solver, self.ocp)
        self.nmpc = Nmpc(self.ocp, self.backend, preparation, self.period)

    def _moving_command_function(self) -> ca.Function:
        """(chi, u, s, beta_set) -> [beta_i, omega_i, v_iW, v_iS of every wheel], stacked.

        The wheel commands of one control period (SwmrModel.wheel_command_function) for wheels whose
        steering set-points are beta_set (wheel 1's is chi's beta_1). Each commanded angle is its
        set-point, never the coordinated angle itself: the set-points move only by the commanded
        rates, so no measurement can make a commanded angle jump. A coordinated wheel whose set-point
        is off its coordinated angle (lag, clamping, an estimate that moved) is steered back at up to
        half the error per period (the drive follows: v_iW carries d * omega_i), toward that angle on
        the set-point's continuous branch. The correction never takes a steering rate or a drive
        velocity the NMPC kept within the robot's limits out of them.
        """
        n, d = self.model.n, self.model.d
        chi, u = ca.SX.sym("chi", 6), ca.SX.sym("u", 3)
        s, setpoint = ca.SX.sym("s", n), ca.SX.sym("beta_set", n)
        beta, rates, drive, speed = self.model.wheel_command_function(self.period)(chi, u, s)
        offset = ca.atan2(ca.sin(beta - setpoint), ca.cos(beta - setpoint))
        limits = self.robot.bounds
        lowest, highest = limits.steer_velocity[0] - rates, limits.steer_velocity[1] - rates
        if d > 0:
            lowest = ca.fmax(lowest, (limits.drive_velocity[0] - drive) / d)
            highest = ca.fmin(highest, (limits.drive_velocity[1] - drive) / d)
        # (0 lies in [lowest, highest] whenever the NMPC's own commands are within the limits)
        # Below start_speed a joint's coordinated angle is ill-conditioned (its sensitivity to the estimate
        # of v_1S and omega grows as 1/|v_iS|), and a misaligned wheel slips only by |v_iS| sin(error):
        # the gain falls with the joint speed, so the steering rate answers an estimate error alike at
        # any joint speed.
        gain = self.beta_gain * ca.fmin(1, ca.fabs(speed) / self.robot.control.start_speed)
        correction = ca.fmin(ca.fmax(gain * offset, ca.fmin(lowest, 0)), ca.fmax(highest, 0))
        correction = ca.vertcat(0, correction[1:])
        out = ca.vertcat(setpoint, rates + correction, drive + d * correction, speed)
        return ca.Function("moving_commands", [chi, u, s, setpoint], [out],
                           ["chi", "u", "s", "beta_set"], ["wheels"])

    @property
    def beta_gain(self) -> float:
        """Per-second gain that steers a coordinated wheel back onto its coordinated angle."""
        return 0.5 / self.period

    def moving_commands(self, chi, u, signs, beta_set):
        """(beta_i, commanded omega_i, v_iW, v_iS) of every wheel for one control period, fresh arrays."""
        out = self._moving_commands(chi, u, signs, beta_set)[0].copy()
        n = self.model.n
        return out[:n], out[n:2 * n], out[2 * n:3 * n], out[3 * n:]

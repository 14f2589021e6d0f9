"""Everything symbolic the tracker needs for one robot, built (and compiled) once, never per step."""

from __future__ import annotations

import numpy as np

import solvers

from .compiled import fast
from .model import Geometry, SwmrModel
from .nmpc import Nmpc
from .ocp import OCP, Bounds, OcpSettings
from .state_trajectory import state_trajectory_function


class Controller:
    # Smallest singular value of the no-lateral-slip constraints below which the wheel axes are
    # taken to meet in one point (the ICR exists).
    icr_tolerance = 1e-3

    def __init__(self, robot, solver: str = solvers.DEFAULT):
        self.robot = robot
        self.period = 1.0 / robot.control.rate_hz
        self.model = SwmrModel(Geometry(np.asarray(robot.positions, float), robot.caster_offset))
        self.size = float(np.max(np.hypot(*self.model.geometry.positions.T)))
        nm = robot.nmpc
        limits = robot.limits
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
            Bounds(tuple(limits.drive_velocity), tuple(limits.drive_acceleration), tuple(limits.steer_velocity)),
        )
        ctl = robot.control
        stg = fast(state_trajectory_function(self.model, nm.horizon, nm.dt, ctl.kp, ctl.kd, ctl.dls_damping))
        self._wheel_commands = fast(self.model.wheel_command_function(self.period))
        self.backend = solvers.create(solver, self.ocp)
        self.nmpc = Nmpc(self.ocp, self.backend, stg, self.period)

    def wheel_commands(self, chi, u, signs):
        """(beta_i, commanded omega_i, v_iW, v_iS) of every wheel for one control period."""
        return [o.copy() for o in self._wheel_commands(chi, u, signs)]

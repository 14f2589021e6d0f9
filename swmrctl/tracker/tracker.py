"""The tracker: one control step turns a Measurement into a WheelCommand (Sect. III).

NoICR     the wheels admit no ICR: regulate the steering to the start configuration, base at rest
Ready     an ICR exists and the base is at rest; a trajectory is available -> Starting
Starting  accelerate open loop along the fixed ICR, u = (a_init, a_init * kappa, 0), until every
          steering joint moves at start_speed or more -> Moving (branch signs s_i fixed here)
Moving    state trajectory generation + NMPC, until a stop rule fires -> Stopping
Stopping  decelerate open loop along the fixed ICR, u = (-K v_1S, -K omega, 0), until every joint
          speed is below stop_speed -> Ready (the run is over), or, at rest off the final pose, -> NoICR for a
          final approach (final_approach.py): its ICR, Ready, Starting, Stopping onto the final pose

When the state changes is the FSM's (its rule table, fsm.rule_table), when Moving ends the stop planner's,
v_1S and omega the estimator's (ReducedState); what the open-loop states command is open_loop's, what Moving
commands closed_loop's. This class holds the run's state (in parts, phases.py, each changed through its
methods; their fields keep the tracker's names), answers the FSM's guards, runs its actions and steps it. Who is in charge in Moving is chosen once, when the tracker is made (`moving`): the NMPC, the
state trajectory alone (baselines.dfl) or a twist follower (baselines.kinematic), each with its rule table.
The tracker knows nothing of the target.
"""

from __future__ import annotations

import numpy as np

from ..baselines import CONTROLLERS
from ..baselines.dfl import StateTrajectoryLaw
from ..baselines.kinematic import TwistFollower
from ..controller import Controller
from ..interfaces import Measurement, State, WheelCommand
from ..nmpc import ReferenceJointSpeeds
from ..reference_table import TabulatedReference
from ..trajectory import Reference
from . import closed_loop, final_approach, fsm, open_loop
from .fsm import StepInfo
from .phases import Alias, MovingState, NoIcrRegulation, OpenLoopPhase
from .reduced_state import ReducedState
from .rest import FAULT, FaultStop, command_fault, measurement_fault, ramp_step
from .stop_planner import CATCH_UP_BRAKING, CATCH_UP_HEADING, CatchUp, StopDecision, StopPlanner

# what every state but Moving commands (open_loop's), and Moving's, by who is in charge in it
_OPEN_LOOP_COMMANDS = {State.NOICR: open_loop.noicr_command, State.READY: open_loop.ready_command,
                       State.STARTING: open_loop.starting_command, State.STOPPING: open_loop.stopping_command}
_MOVING_COMMANDS = {"kinematic": closed_loop.following_command, "dfl": closed_loop.nmpc_command,
                    "nmpc": closed_loop.nmpc_command}


class Tracker:
    # the run's state in parts (phases.py), their fields under the tracker's names
    t_start, held_beta, kappa, a_sign, start_accel = (Alias("phase") for _ in range(5))
    stop_gain, stop_rest, stopping_steps = (Alias("phase") for _ in range(3))
    noicr_target, noicr_beta, landed = Alias("noicr", "target"), Alias("noicr", "beta"), Alias("noicr", "landed")
    beta_set, caught_up, rest_error, hold = (Alias("moving_state") for _ in range(4))
    moving_ended_by, nmpc_failures, fallback_steps = (Alias("moving_state") for _ in range(3))
    # rad: Ready starts only when every wheel is this close (mod pi) to the reference's start configuration;
    # otherwise the wheels are steered into it first (NoICR). Well above the joint encoders' noise.
    start_tolerance = 0.05

    def __init__(self, controller: Controller, reference: Reference, *, moving: str = "nmpc",
                 without: frozenset[str] = frozenset()):
        """moving: who is in charge in Moving, one of baselines.CONTROLLERS; without: the FSM's states removed
        (fsm.ABLATIONS). Raises ValueError for a combination that has no rule table."""
        if moving not in CONTROLLERS:
            raise ValueError(f"unknown controller '{moving}'; choose one of {', '.join(CONTROLLERS)}")
        self.moving = moving
        self.without = frozenset(without)
        self.rules = fsm.rule_table(kinematic=moving == "kinematic", without=self.without)
        self.c = controller
        self.robot = controller.robot
        self.ref = TabulatedReference(reference)  # sampled at the N+1 nodes every period: keep it cheap
        self.ref_joint_speeds = ReferenceJointSpeeds(self.ref, controller.kinematics)  # the sign constraints' margins
        self.kinematics = controller.kinematics
        self.n = controller.kinematics.n
        self.period = controller.period
        self.ctl = self.robot.control
        inner = self.robot.bounds.shrunk(self.robot.nmpc.bound_margin)
        self.steer_lo, self.steer_hi = inner.steer_velocity
        self.drive_hi = min(-inner.drive_velocity[0], inner.drive_velocity[1])
        lo, hi = inner.drive_acceleration
        self.deceleration = min(-lo, hi)  # what a stop may ask of any wheel's drive [m/s^2]
        # crawling: not in the run without Starting, whose Moving begins at rest (the paper's ablation: the NMPC fails)
        crawl = 0.0 if fsm.STARTING in self.without else 0.5 * self.robot.nmpc.sign_epsilon
        self.planner = StopPlanner(self.kinematics, self.ctl, self.ref.final_pose(), self.ref.duration, min(-lo, hi),
                                   crawl_speed=crawl)
        # the NMPC's reference clock near the end for a base that has fallen behind (not in the ablations)
        self.catch_up = None if self.without or moving != "nmpc" else CatchUp(
            self.ref.sample, self.ref.duration, self.ctl.stop_lead, controller.ocp.settings.dt,
            CATCH_UP_HEADING * controller.size, CATCH_UP_BRAKING * min(-lo, hi))
        self.estimate = ReducedState(self.kinematics, self.period)
        self.node_times = controller.ocp.settings.dt * np.arange(controller.ocp.N + 1)  # the NMPC's, from a step
        self._commands = {**_OPEN_LOOP_COMMANDS, State.MOVING: _MOVING_COMMANDS[moving]}
        # what solves a prepared Moving step: the NMPC, or Algorithm 1's first input alone
        self.law = StateTrajectoryLaw(controller.ocp) if moving == "dfl" else controller.nmpc
        self.follower = TwistFollower(self.kinematics, self.robot.bounds, self.ctl.kp, self.period)
        # the run's state
        self.state: State | None = None
        self.finished = False  # Stopping has ended: Ready for good
        self.phase = OpenLoopPhase(self.ctl.a_init, self.ctl.k_stop)
        self.noicr = NoIcrRegulation()
        self.moving_state = MovingState()
        self.final_approach: final_approach.FinalApproach | None = None  # the move under way
        self.approaches = 0  # final approaches begun
        self.rests: list[tuple[float, np.ndarray]] = []  # (time, pose) at the end of every Stopping phase
        # faults (rest.py): why the run stopped, the ramp that brings the wheels to rest, what it starts from
        self.faults = FaultStop(self.kinematics, self.robot.bounds, self.deceleration, self.period)

    # ------------------------------------------------------------------ queries
    fault = Alias("faults", "why")  # why the run stopped (a fault), else None
    ramp = Alias("faults", "ramp")  # the fault's rest ramp (rest.RestRamp), once a fault began one

    def reference_time(self, t: float) -> float:
        return 0.0 if self.t_start is None else t - self.t_start

    def start_configuration(self, pose: np.ndarray, beta_now: np.ndarray) -> np.ndarray:
        """Wheel angles realising the reference's ICR at its start, each the nearest (mod pi) to now."""
        return open_loop.start_configuration(self.kinematics, self.ref, pose, beta_now)

    def has_icr(self, beta: np.ndarray) -> bool:
        return self.kinematics.has_icr(beta, self.ctl.icr_tolerance)

    def usable_icr(self, beta: np.ndarray, pose: np.ndarray | None = None) -> bool:
        """The wheels admit an ICR that is not on a steering joint (a wheel there could not start)."""
        return self.has_icr(beta) and not self.kinematics.icr_on_joint(self.icr_twist(beta, pose))

    def icr_twist(self, beta: np.ndarray, pose: np.ndarray | None = None) -> np.ndarray:
        """The wheels' ICR as a unit body twist: of those they admit (two wheels on one line of axes admit every
        point of it), the one nearest a translation the way the reference leaves its start, seen from `pose`
        (default: the reference's start pose)."""
        toward = open_loop.reference_twist_body(self.ref, self.ref.start_pose() if pose is None else pose)
        toward[2] = 0.0
        return self.kinematics.icr_twist_toward(beta, toward, self.ctl.icr_tolerance)

    def in_start_configuration(self, meas: Measurement) -> bool:
        """A usable ICR, and every wheel within start_tolerance (mod pi) of the reference's start configuration."""
        if not self.usable_icr(meas.beta, meas.pose):
            return False
        start = self.start_configuration(meas.pose, meas.beta)
        return float(np.max(np.abs(start - meas.beta))) <= self.start_tolerance

    def open_loop_speeds(self) -> np.ndarray:
        """v_iS of every wheel, rolling along the held steering with the estimated v_1S and omega."""
        return open_loop.fixed_icr_command(self, self.held_beta)[1]

    def stop_decision(self, step: fsm.Step) -> StopDecision | None:
        """The stop planner's decision at a Moving step, held (closed_loop.stop_decision)."""
        return closed_loop.stop_decision(self, step)

    def nmpc_result(self, step: fsm.Step):
        """The backend's solution at a Moving step (closed_loop.nmpc_result)."""
        return closed_loop.nmpc_result(self, step)

    def follower_at_rest(self) -> bool:
        """The kinematic baseline's last commanded twist moves every joint slower than stop_speed."""
        return self.follower.at_rest(self.ctl.stop_speed)

    # ------------------------------------------------------------------ actions (the FSM's rules call them)
    def prepare_start(self, meas: Measurement) -> None:
        """Ready -> Starting: accelerate the way the reference moves (rotation weighed by the robot's size)."""
        twist = self.icr_twist(meas.beta, meas.pose)
        ref = open_loop.reference_twist_body(self.ref, meas.pose)
        weights = np.array([1.0, 1.0, self.c.size**2])
        a_sign = 1.0 if float(np.sum(weights * twist * ref)) >= 0 else -1.0
        v1 = self.kinematics.v1s(twist, meas.beta[0])
        # a_init accelerates v_1S, whose sign is wheel 1's rolling sense; the reference starts with Starting
        self.phase.start(meas.beta, float(twist[2] / v1), a_sign * np.sign(v1), self.ctl.a_init, meas.t + self.period)

    def begin_stopping(self, step: fsm.Step, rule: str, gain: float) -> None:
        """Moving -> Stopping by `rule`, with the steering held where it is and gain K = `gain`."""
        self.moving_state.ended_by(rule)
        self.phase.hold(step.meas.beta)
        self.stop_here(step, gain)

    def stop_here(self, step: fsm.Step, gain: float) -> None:
        """Stopping begins at this step with gain K = `gain`, the steering held at held_beta."""
        if gain != self.ctl.k_stop:
            step.events.append(f"stop gain K = {gain:.2f} 1/s")
        rest = self.planner.rest_pose(step.meas.pose, self.estimate.twist(self.held_beta[0]), gain)
        self.phase.stop(gain, self.estimate.curvature(), rest)

    def came_to_rest(self, meas: Measurement, pose: np.ndarray | None = None) -> None:
        """Stopping has ended at this step: the estimate at rest, the rest pose (default: the measured) kept (rests)."""
        self.estimate.come_to_rest()
        self.rests.append((meas.t, meas.pose.copy() if pose is None else np.array(pose, dtype=float)))

    def finish(self, meas: Measurement, pose: np.ndarray | None = None) -> None:
        """Stopping has ended and no final approach follows: the run is over (pose: came_to_rest's)."""
        self.came_to_rest(meas, pose)
        self.final_approach = None
        self.finished = True

    def approach_begins(self, meas: Measurement, move: final_approach.FinalApproach) -> None:
        """At rest off the final pose (came_to_rest), the final approach `move` begins."""
        self.came_to_rest(meas)
        self.final_approach = move
        self.approaches += 1

    # ------------------------------------------------------------------ the step
    def step(self, meas: Measurement) -> tuple[WheelCommand, StepInfo]:
        """One control step. The measurement, the estimate, the reference and the command are checked first and
        last: a fault (rest.py) ends the run with the wheels ramped down from their measured speeds."""
        if self.ramp is None:
            why = measurement_fault(meas, self.n)
            if why is None:
                self.estimate.clock(meas.t)  # the estimate catches up with a late step's input
                if self.state is not None:  # (no estimate before the first step)
                    why = self.faults.estimated(self.planner.fastest_drive(self.estimate.twist(float(meas.beta[0]))))
            if why is None:
                cmd, info = fsm.run_step(self, fsm.Step(meas))
                why = command_fault(cmd, info.u, info.ref_pose, self.robot.bounds)
                if why is None:
                    if self.ramp is None:  # (a rule may have begun one: no plan left)
                        self.faults.commanded(meas, cmd)
                    return cmd, info
            self.fail(why, meas)
        return ramp_step(self, meas)

    def fail(self, why: str, meas: Measurement | None = None) -> None:
        """A fault: Stopping with the wheels ramped down (rest.FaultStop) from `meas`'s measured drive velocities
        (the last command's where it measures none or is unusable), the steering held as last measured. A second
        fault while ramping is recorded, the ramp kept."""
        if not self.faults.begin(why, meas):
            return
        self.moving_state.ended_by(FAULT, unless_ended=True)
        self.phase.fault(self.ramp.beta)
        self.state = State.STOPPING

    def command(self, step: fsm.Step) -> tuple[WheelCommand, StepInfo]:
        """What the current state commands for this step (open_loop's or closed_loop's command; after a fault, the
        rest ramp's)."""
        if self.ramp is not None:
            return ramp_step(self, step.meas, step)
        return self._commands[self.state](self, step)

    def chi(self, meas: Measurement) -> np.ndarray:
        """The reduced state (x, y, theta, beta_1, v_1S, omega): the measured pose and beta_1, the estimate."""
        return np.array([meas.pose[0], meas.pose[1], meas.pose[2], meas.beta[0], self.estimate.v, self.estimate.omega])

    def step_info(self, state: State, step: fsm.Step, u, speed, kappa: float) -> StepInfo:
        """The step's report, the reference sampled at the step's time."""
        meas = step.meas
        ref_pose = self.ref.sample(self.reference_time(meas.t))[0]
        return StepInfo(state, self.chi(meas), np.asarray(u, float), np.asarray(speed, float), ref_pose, kappa,
                        events=step.events, rules=step.rules)

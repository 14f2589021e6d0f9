"""Steering chatter under odometry feedback, and a start outside the reference's start configuration (issue 16).

The ideal simulator measures the exact state and takes steering *rates*. The MPO-700's driver (and
hw/fake_drive.py) takes steering *positions*, reached at the end of the control period, and publishes joint
states at 100 Hz that the 75 Hz loop reads as they were last sampled; the pose comes from wheel odometry.
`SampledDrive` is that drive, in process and deterministic: with it the old tracker chattered (each coordinated
wheel commanded to the coordinated angle of the odometry-corrected state at low joint speed, plus half its error
again through the rates, so the wheels jumped; the drive's caster compensation then missed, odometry measured a
twist that was not there, and the corrected (v_1S, omega) moved the coordinated angles further).
"""

from pathlib import Path

import numpy as np
import pytest
import yaml

from hw.fake_robot import DRIVER_LIMITS
from hw.sim import SimOptions, Simulator
from swmrctl.scenario import build_scenario
from swmrctl.estimation import WheelOdometry
from swmrctl.interfaces import State, Target, WheelCommand
from swmrctl.kinematics import WheelKinematics, wrap_angle
from swmrctl.run.loop import run_loop
from swmrctl.run.summary import summarize

from conftest import FULL_RUN, ROOT, run_in_sim, with_approaches


FROM_ZERO = ["Ready", "NoICR", "Ready", "Starting", "Moving", "Stopping", "Ready"]


class SampledDrive(Target):
    """The driver of hw/fake_drive.py without DDS: steering positions, 100 Hz joint states held, odometry.

    A command is taken `delay` s after it was sent, at the driver's next tick; every tick steers each wheel
    at the rate that reaches the commanded position (the short way) when the control period ends, and
    publishes a joint state stamped `phase + k / rate`.
    """

    def __init__(self, robot, pose, beta, delay: float, phase: float, rate: float = 100.0):
        geometry = WheelKinematics(robot.positions, robot.caster_offset)
        self.h, self.period = 1.0 / rate, 1.0 / robot.control.rate_hz
        self.delay, self.phase = delay, phase
        self.drive = Simulator(geometry, DRIVER_LIMITS, self.h, pose, beta)
        self.odometry = WheelOdometry(geometry, pose)
        self.target_beta = np.array(beta, float)
        self.target_drive = np.zeros(len(beta))
        self.deadline = 0.0
        self.pending = None
        self.t, self.k = 0.0, 0
        self._publish()

    def _publish(self) -> None:
        d = self.drive
        self.odometry.update(self.phase + self.k * self.h, wrap_angle(d.beta), d.steer_rate.copy(),
                             d.drive_velocity.copy())

    def _run_until(self, t_end: float) -> None:
        while self.phase + (self.k + 1) * self.h <= t_end:
            now = self.phase + (self.k + 1) * self.h
            if self.pending is not None and self.pending[0] <= now:
                _, position, self.target_drive = self.pending
                self.pending = None
                self.target_beta = self.drive.beta + wrap_angle(position - self.drive.beta)
                self.deadline = now + self.period
            rate = (self.target_beta - self.drive.beta) / max(self.deadline - now, self.h)
            self.drive.command(WheelCommand(self.drive.beta.copy(), rate, self.target_drive))
            self.k += 1
            self._publish()

    def measure(self):
        return self.odometry.measurement(self.t)

    def command(self, cmd: WheelCommand) -> None:
        # what hw/mpo700.py sends: each steering joint at the angle it is to reach at the period's end
        self._run_until(self.t + self.delay)
        self.pending = (self.t + self.delay, cmd.beta + cmd.steer_rate * self.period, cmd.drive_velocity.copy())
        self.t += self.period
        self._run_until(self.t)

    @property
    def slip(self) -> float:
        return self.odometry.slip


def turning_line(tmp_path: Path, **extra) -> str:
    """The issue's line with a constant turn rate: 3.16 m in 16 s, heading turning at 0.35 rad/s."""
    data = {"name": "turning-line", "path": {"type": "line", "from": [0.0, 0.0], "to": [3.0, 1.0]},
            "orientation": {"mode": "rate", "rate": 0.35}, "timing": {"duration": 16.0, "profile": "smooth"},
            **extra}
    path = tmp_path / "turning-line.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def line_from_zero(tmp_path: Path) -> str:
    data = yaml.safe_load((ROOT / "trajectories" / "line.yaml").read_text())
    data["start_steering"] = [0.0, 0.0, 0.0, 0.0]  # parallel (an ICR at infinity), 1.54 rad off the line
    path = tmp_path / "line-from-zero.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def run_sampled(trajectory: str, beta=None, delay: float = 0.001, phase: float = 0.008):
    scenario = build_scenario("mpo700", trajectory, "clarabel-rti")
    beta = scenario.start_beta if beta is None else np.asarray(beta, float)
    target = SampledDrive(scenario.robot, scenario.reference.start_pose(), beta, delay, phase)
    tracker = scenario.tracker
    log = run_loop(tracker, target, scenario.reference.duration + 30.0, keep_rows=True)
    return scenario, log, summarize(log, tracker, {})


def coordinated_steps(scenario, log) -> np.ndarray:
    """|change| of every coordinated wheel's commanded angle between consecutive Moving commands."""
    beta = np.array([r.cmd.beta for r in log.rows if r.info.state == State.MOVING])
    return np.abs(np.diff(beta[:, 1:], axis=0))


@pytest.mark.parametrize("delay, phase", [(0.001, 0.008), (0.009, 0.008)])
def test_no_steering_chatter_against_a_sampling_position_drive(tmp_path, delay, phase):
    """The old tracker: 131 and 70 flips (consecutive commands up to 3.0 and 4.5 rad apart), 2-4 clamped steps."""
    scenario, log, summary = run_sampled(turning_line(tmp_path), delay=delay, phase=phase)
    assert summary["fsm_states"] == with_approaches(FULL_RUN, summary)
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["bounds"]["violations"] == 0
    assert summary["final"]["e_p"] < 0.01
    assert summary["tracking"]["e_p_max"] < 0.05
    # By construction: a coordinated wheel's commanded angle moves only by its (bounded) commanded rate.
    top = scenario.robot.bounds.steer_velocity[1] * scenario.controller.period
    assert coordinated_steps(scenario, log).max() <= top + 1e-9


def test_commanded_angles_ignore_an_odometry_jump_at_low_joint_speed(tmp_path):
    """The mechanism itself, one step: at walking pace a jump of the odometry-corrected omega moves the
    coordinated angles far, and the old tracker commanded them; the commanded angle is now the set-point."""
    scenario, log, _ = run_sampled(turning_line(tmp_path), delay=0.003, phase=0.004)
    tracker = scenario.tracker
    # Replay a Moving step near the end, where the joints are slow, with and without a twist error.
    rows = [r for r in log.rows if r.info.state == State.MOVING]
    slow = min(rows[len(rows) // 2:], key=lambda r: float(np.min(np.abs(r.info.joint_speed))))
    chi, u = slow.info.chi, slow.info.u
    signs = tracker.c.nmpc.signs
    setpoint = slow.cmd.beta
    period, top = tracker.period, scenario.robot.bounds.steer_velocity[1]
    moved = chi.copy()
    moved[5] -= 0.03  # the odometry corrections of omega in one step seen in the old chatter: up to 0.028 rad/s
    for state in (chi, moved):
        beta, rates, drive, _ = tracker.c.moving_commands(state, u, signs, setpoint)
        np.testing.assert_array_equal(beta, setpoint)
        assert np.all(np.abs(rates) <= top + 1e-9)
        assert np.all(np.abs(drive) <= scenario.robot.bounds.drive_velocity[1] + 1e-9)
    coordinated = np.array(tracker.c.model.wheel_quantities(moved, u, signs)[0]).ravel()
    # ill-conditioned: 0.03 rad/s of omega moves a coordinated angle by 0.3 rad here (the old tracker commanded it)
    assert np.max(np.abs(wrap_angle(coordinated - setpoint))) > 0.2


def test_the_sim_with_lag_and_noise_has_no_flips_on_the_turning_line(tmp_path):
    trajectory = turning_line(tmp_path)
    sim = SimOptions(steer_lag=0.05, drive_lag=0.05, latency_steps=1, noise_steering=0.002, noise_drive=0.005, seed=1)
    scenario, log, summary = run_in_sim("mpo700", trajectory, sim=sim)
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["bounds"]["violations"] == 0
    top = scenario.robot.bounds.steer_velocity[1] * scenario.controller.period
    assert coordinated_steps(scenario, log).max() <= top + 1e-9


# ------------------------------------------------------------------ a start outside the start configuration


def test_wheels_off_the_start_configuration_are_steered_into_it_first(tmp_path):
    """All wheels at 0 rad on the line (it runs 1.54 rad off the robot's front): the old tracker started along
    x and turned the wheels under way (0.062 m largest error in the ideal simulator)."""
    scenario, log, summary = run_in_sim("mpo700", line_from_zero(tmp_path))
    assert summary["fsm_states"] == FROM_ZERO
    assert any(e["event"] == "start configuration needed" for e in summary["events"])
    regulating = [r for r in log.rows if r.info.state == State.NOICR]
    for r in regulating:
        np.testing.assert_allclose(r.info.chi[:3], log.rows[0].info.chi[:3], atol=1e-12)  # the base waits
    start = next(r for r in log.rows if r.info.state == State.STARTING)
    wanted = scenario.tracker.start_configuration(start.info.chi[:3], start.cmd.beta)
    np.testing.assert_allclose(start.cmd.beta, wanted, atol=scenario.tracker.start_tolerance)
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["bounds"]["violations"] == 0
    assert summary["tracking"]["e_p_max"] < 0.02
    assert summary["final"]["e_p"] < 0.005


def test_line_from_zero_against_a_sampling_position_drive(tmp_path):
    """The issue's 22-309 flips: the old tracker here gave 218 flips, 7 clamped steps, 1.26 m largest error."""
    _, _, summary = run_sampled(line_from_zero(tmp_path), beta=np.zeros(4), delay=0.006, phase=0.008)
    assert summary["fsm_states"] == FROM_ZERO
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["bounds"]["violations"] == 0
    assert summary["tracking"]["e_p_max"] < 0.05
    assert summary["final"]["e_p"] < 0.02


def test_a_base_that_crawls_off_the_goal_stops_instead_of_flipping(tmp_path):
    """A six-wheeled base up to 0.45 m wide on the quick slalom (faster than its drives allow): near the end
    the base slowed to 1-2 mm/s off the goal, the NMPC's problem degenerated (slack 10.8, curvature 3 -> 20 1/m)
    and asked for 11 steering flips and 2 clamped commands. The stop planner's `crawling` then ended Moving there,
    1.0 cm / 48 mrad off; since a base behind its reference at the end catches up (stop_planner.CatchUp) it does
    not crawl at all (slowest joint 31 mm/s) and lands on the final pose."""
    from conftest import invoke, shipped_data, write_yaml

    robot = shipped_data("robot", "duo2")  # the MPO-700's limits and control, no hardware section
    robot["name"] = "six"
    robot["wheels"] = [{"x": 0.0200, "y": 0.2701}, {"x": -0.2340, "y": 0.4003}, {"x": -0.0966, "y": -0.3884},
                       {"x": 0.0153, "y": -0.3807}, {"x": 0.3117, "y": 0.0458}, {"x": 0.1343, "y": 0.2120}]
    robot["caster_offset"] = 0.0331
    out = tmp_path / "run"
    result = invoke("track", "-q", "--robot", str(write_yaml(tmp_path, "six.yaml", robot)),
                    "--trajectory", "quick-slalom", "--out", str(out))
    summary = yaml.safe_load((out / "summary.json").read_text())
    assert result.exit_code == 0 and summary["moving_ended_by"] != "crawling", result.output
    assert summary["singularity"]["min_joint_speed"] >= summary["singularity"]["sign_epsilon"]
    assert summary["final"]["e_p"] <= 0.01 and summary["final"]["e_theta"] <= 0.01
    assert summary["singularity"]["steering_flips"] == 0 and summary["bounds"]["violations"] == 0

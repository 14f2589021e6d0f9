"""The wheel-level simulator: rigid-body fit, slip, clamping, lag, latency, noise."""

import numpy as np
import pytest

from hw.sim import SimOptions, Simulator
from swmrctl.interfaces import Bounds, WheelCommand
from swmrctl.kinematics import WheelKinematics, integrate_pose

POSITIONS = np.array([[0.24, -0.19], [0.24, 0.19], [-0.24, 0.19], [-0.24, -0.19]])
D = 0.045
LIMITS = Bounds((-0.9, 0.9), (-0.5, 0.5), (-2.0, 2.0))
PERIOD = 1 / 75


def consistent_command(twist, beta_rates=None):
    """Wheel commands of a rigid body twist (v_x, v_y, omega): each wheel along its joint's velocity."""
    vx, vy, w = twist
    b, a = POSITIONS[:, 0], POSITIONS[:, 1]
    joint = np.column_stack([vx - w * a, vy + w * b])
    beta = np.arctan2(joint[:, 1], joint[:, 0])
    rates = np.zeros(4) if beta_rates is None else beta_rates
    drive = np.hypot(joint[:, 0], joint[:, 1]) + D * (w + rates)
    return WheelCommand(beta, rates, drive)


def make_sim(beta, options=SimOptions()):
    return Simulator(WheelKinematics(POSITIONS, D), LIMITS, PERIOD, np.zeros(3), beta, options)


def test_consistent_wheels_move_the_base_by_their_twist_without_slip():
    twist = np.array([0.3, 0.1, 0.4])
    cmd = consistent_command(twist)
    sim = make_sim(cmd.beta)
    sim.command(cmd)
    assert sim.slip < 1e-12
    np.testing.assert_allclose(sim.pose, integrate_pose(np.zeros(3), twist, PERIOD), atol=1e-14)
    assert sim.measure().t == pytest.approx(PERIOD)


def test_inconsistent_wheels_show_slip():
    cmd = consistent_command(np.array([0.3, 0.0, 0.0]))
    cmd.drive_velocity[2] += 0.05  # one wheel faster than the others
    sim = make_sim(cmd.beta)
    sim.command(cmd)
    assert sim.slip > 0.01


def test_commands_are_clamped_to_hardware_limits():
    sim = make_sim(np.zeros(4))
    sim.command(WheelCommand(np.zeros(4), np.full(4, 5.0), np.full(4, 3.0)))
    assert sim.clamped
    np.testing.assert_allclose(sim.steer_rate, 2.0)
    np.testing.assert_allclose(sim.beta, 2.0 * PERIOD)


def test_base_at_rest_while_wheels_turn_in_place():
    """NoICR motion: v_iW = d * omega_i keeps every contact point still (Sect. II-B)."""
    rates = np.array([1.0, -0.5, 0.3, 2.0])
    sim = make_sim(np.array([0.3, -0.5, 1.0, 0.2]))
    for _ in range(10):
        sim.command(WheelCommand(sim.beta.copy(), rates, D * rates))
    np.testing.assert_allclose(sim.pose, 0.0, atol=1e-15)
    assert sim.slip < 1e-12


def test_steering_lag_delays_the_wheels():
    options = SimOptions(steer_lag=0.1)
    sim = make_sim(np.zeros(4), options)
    sim.command(WheelCommand(np.zeros(4), np.ones(4), np.zeros(4) + D))
    assert 0 < sim.beta[0] < PERIOD  # an ideal drive would have turned by exactly one period
    assert sim.substeps == 10


def test_latency_applies_commands_late():
    sim = make_sim(np.zeros(4), SimOptions(latency_steps=2))
    cmd = consistent_command(np.array([0.5, 0.0, 0.0]))
    sim.command(cmd)
    sim.command(cmd)
    np.testing.assert_allclose(sim.pose, 0.0)
    sim.command(cmd)
    assert sim.pose[0] == pytest.approx(0.5 * PERIOD)


def test_measurement_noise_is_seeded():
    a = make_sim(np.zeros(4), SimOptions(noise_position=0.01, seed=3)).measure()
    b = make_sim(np.zeros(4), SimOptions(noise_position=0.01, seed=3)).measure()
    c = make_sim(np.zeros(4), SimOptions(noise_position=0.01, seed=4)).measure()
    np.testing.assert_array_equal(a.pose, b.pose)
    assert not np.allclose(a.pose, c.pose)
    assert make_sim(np.zeros(4)).measure().pose.tolist() == [0.0, 0.0, 0.0]


def test_the_true_pose_is_logged_beside_the_noisy_estimate(tmp_path):
    from swmrctl.scenario import build_scenario, make_target, run_into
    from swmrctl.run.folder import RunFolder
    from swmrctl.run.log_schema import TRUE_POSE_COLUMNS, read_log

    scenario = build_scenario("mpo700", "line", "clarabel-rti")
    target = make_target("sim", scenario, sim=SimOptions(noise_position=0.002, seed=3))
    folder = RunFolder(tmp_path)
    folder.check()
    log, summary = run_into(folder, scenario, target, "clarabel-rti", "sim", keep_rows=True)
    truth = np.array([r.true_pose for r in log.rows])
    measured = np.array([r.info.chi[:3] for r in log.rows])
    assert 0.5e-3 < np.std(measured[:, 0] - truth[:, 0]) < 4e-3  # the estimate is noisy, the truth is not
    assert summary["tracking_true"]["e_p_avg"] != summary["tracking"]["e_p_avg"]
    assert summary["final_true"]["e_p"] <= 0.02
    _, columns = read_log(tmp_path / "log.csv", 4)
    header = (tmp_path / "log.csv").read_text().splitlines()[0].split(",")
    assert tuple(header[-3:]) == TRUE_POSE_COLUMNS
    np.testing.assert_allclose(columns["x_true"], truth[:, 0], atol=1e-9)

"""Closed loop: FSM + NMPC (clarabel-rti) on the wheel-level simulator, the guarantees of issue 2."""

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import yaml

from swmrctl.app import TrackOptions, build_scenario, execute, make_target
from swmrctl.run import clamp_command
from swmrctl.tracker import State

ROOT = Path(__file__).resolve().parents[1]
PAPER = ["quick-slalom", "slalom", "circle-tangent", "circle-inward"]
FEASIBLE = ["slalom", "circle-tangent", "circle-inward"]
FULL_RUN = ["Ready", "Starting", "Moving", "Stopping", "Ready"]


@lru_cache(maxsize=None)
def run(robot: str, trajectory: str):
    scenario = build_scenario(robot, trajectory, "clarabel-rti")
    target = make_target("sim", scenario, TrackOptions(robot, trajectory, "clarabel-rti", "sim", None, False))
    log, summary = execute(scenario, target, "clarabel-rti", "sim")
    return scenario, log, summary


def noicr_trajectory(tmp_dir: Path) -> str:
    data = yaml.safe_load((ROOT / "trajectories" / "circle-tangent.yaml").read_text())
    data["name"] = "circle-no-icr"
    data["start_steering"] = [0.3, -0.5, 1.0, 0.2]  # these wheel axes have no common point
    path = tmp_dir / "circle-no-icr.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.fixture(scope="module")
def noicr_run(tmp_path_factory):
    return run("mpo700", noicr_trajectory(tmp_path_factory.mktemp("noicr")))


def assert_guarantees(summary):
    assert summary["fsm_states"] == FULL_RUN
    assert summary["bounds"]["violations"] == 0
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["singularity"]["min_joint_speed"] > 0
    assert summary["final"]["e_p"] < 0.02
    assert summary["solver_failures"] == 0


@pytest.mark.parametrize("trajectory", PAPER)
def test_paper_trajectories_on_mpo700(trajectory):
    _, _, summary = run("mpo700", trajectory)
    assert_guarantees(summary)
    limits = summary["limits"]
    assert summary["bounds"]["drive_velocity_max_abs"] <= limits["drive_velocity"][1] + 1e-6
    assert summary["bounds"]["steer_velocity_max_abs"] <= limits["steer_velocity"][1] + 1e-6
    assert summary["bounds"]["drive_acceleration_max_abs"] <= limits["drive_acceleration"][1] + 1e-6
    if trajectory in FEASIBLE:
        assert summary["tracking"]["e_p_avg"] < 0.005
        assert summary["tracking"]["e_theta_avg"] < 0.005


def test_quick_slalom_runs_into_the_driving_velocity_bound():
    _, _, summary = run("mpo700", "quick-slalom")
    assert summary["bounds"]["drive_velocity_max_abs"] >= 0.95 * 0.9
    assert summary["bounds"]["violations"] == 0


@pytest.mark.parametrize("robot", ["tri3", "duo2"])
@pytest.mark.parametrize("trajectory", ["circle-tangent", "slalom"])
def test_three_and_two_wheel_robots(robot, trajectory):
    _, _, summary = run(robot, trajectory)
    assert_guarantees(summary)
    assert summary["tracking"]["e_p_avg"] < 0.005


def test_start_without_icr_regulates_the_wheels_first(noicr_run):
    _, log, summary = noicr_run
    assert summary["fsm_states"] == ["NoICR"] + FULL_RUN
    noicr = [r for r in log.rows if r.info.state == State.NOICR]
    assert len(noicr) > 10
    start = log.rows[0].info.chi[:3]
    first_ready = next(r for r in log.rows if r.info.state == State.READY)
    for r in noicr + [first_ready]:
        np.testing.assert_allclose(r.info.chi[:3], start, atol=1e-12)  # the base does not move
    assert summary["bounds"]["violations"] == 0
    assert summary["final"]["e_p"] < 0.02


def all_runs(noicr_run):
    runs = [run("mpo700", t) for t in PAPER]
    runs += [run(r, t) for r in ("tri3", "duo2") for t in ("circle-tangent", "slalom")]
    return runs + [noicr_run]


def test_wheel_commands_are_always_icr_consistent(noicr_run):
    for _, log, summary in all_runs(noicr_run):
        assert summary["slip_max"] < 1e-6, summary["trajectory"]
        assert max(r.slip for r in log.rows) < 1e-6


def rigid_twist(scenario, cmd):
    """Body twist satisfying every wheel's rolling and no-lateral-slip equation (they must agree)."""
    pos, d = scenario.robot.positions, scenario.robot.caster_offset
    rows, rhs = [], []
    for (b, a), beta, rate, drive in zip(pos, cmd.beta, cmd.steer_rate, cmd.drive_velocity):
        c, s = np.cos(beta), np.sin(beta)
        rows += [[c, s, -a * c + b * s + d], [-s, c, b * c + a * s]]
        rhs += [drive - d * rate, 0.0]
    A, y = np.array(rows), np.array(rhs)
    twist = np.linalg.lstsq(A, y, rcond=None)[0]
    assert np.max(np.abs(A @ twist - y)) < 1e-9  # the logged commands are those of one rigid body
    return twist


def test_logged_pose_follows_from_previous_pose_and_logged_wheel_commands(noicr_run):
    for scenario, log, _ in all_runs(noicr_run):
        period = scenario.controller.period
        for prev, cur in zip(log.rows[::7], log.rows[1::7]):
            vx, vy, w = rigid_twist(scenario, prev.cmd)
            x, y, th = prev.info.chi[:3]
            substeps = 200
            h = period / substeps
            for _ in range(substeps):  # plain midpoint integration, independent of the simulator's
                thm = th + 0.5 * h * w
                x += h * (np.cos(thm) * vx - np.sin(thm) * vy)
                y += h * (np.sin(thm) * vx + np.cos(thm) * vy)
                th += h * w
            np.testing.assert_allclose(cur.info.chi[:3], [x, y, th], atol=1e-9)


def test_nothing_commanded_exceeds_the_limits(noicr_run):
    for scenario, log, _ in all_runs(noicr_run):
        lim = scenario.robot.limits
        for r in log.rows:
            assert np.all(np.abs(r.cmd.drive_velocity) <= lim.drive_velocity[1] + 1e-9)
            assert np.all(np.abs(r.cmd.steer_rate) <= lim.steer_velocity[1] + 1e-9)


def test_clamp_counts_only_real_excess():
    from hw.base import WheelCommand
    from swmrctl.ocp import Bounds

    lim = Bounds((-0.9, 0.9), (-0.5, 0.5), (-2.0, 2.0))
    cmd = WheelCommand(np.zeros(2), np.array([2.0 + 5e-7, -1.0]), np.array([0.3, -0.9]))
    _, violated = clamp_command(cmd, np.zeros(3), lim)
    assert not violated
    sent, violated = clamp_command(WheelCommand(np.zeros(2), np.array([2.5, 0]), np.zeros(2)), np.zeros(3), lim)
    assert violated and sent.steer_rate[0] == 2.0

"""The physics target: the model of any robot file, rigid-body motion as the kinematics says, odometry from its
joint states, integrator settings that would fake slip, and closed-loop tracking with three robots."""

import json
import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="target mujoco needs the package mujoco (pip install 'swmrctl[mujoco]')")

from typer.testing import CliRunner  # noqa: E402

from hw.mjcf import Physics, build_mjcf, start_qpos  # noqa: E402
from hw.mujoco_sim import MujocoOptions, MujocoSim  # noqa: E402
from swmrctl.cli import app  # noqa: E402
from swmrctl.config import load_robot, robot_from_dict  # noqa: E402
from swmrctl.interfaces import WheelCommand  # noqa: E402
from swmrctl.kinematics import integrate_pose  # noqa: E402

PERIOD = 1 / 75
MPO700 = load_robot("mpo700")


def wheel_command(robot, twist, rates=None) -> WheelCommand:
    """The wheels of a rigid-body twist (v_x, v_y, omega): each along its joint's velocity, v_iW = v_iS + d(omega
    + omega_i)."""
    b, a = robot.positions[:, 0], robot.positions[:, 1]
    vx, vy, w = twist
    joint = np.column_stack([vx - w * a, vy + w * b])
    rates = np.zeros(robot.n) if rates is None else np.asarray(rates, float)
    beta = np.arctan2(joint[:, 1], joint[:, 0])
    return WheelCommand(beta, rates, np.hypot(joint[:, 0], joint[:, 1]) + robot.caster_offset * (w + rates))


def open_loop(direction, speed, duration, physics=Physics(), robot=MPO700, accel=0.5):
    """Drive the twist `direction` * v(t), v ramped at `accel` up to `speed` and back to 0 within `duration`, at a
    fixed ICR. Returns the commands' exact pose, the true poses per period, the rms contact-point slip, and the
    largest odometry error (|dx|, |dy|, |dtheta|)."""
    beta = wheel_command(robot, direction).beta
    sim = MujocoSim(robot, PERIOD, np.zeros(3), beta, MujocoOptions(), physics)
    pose = np.zeros(3)
    truth, slip, odometry = [], [], []
    for k in range(int(round(duration / PERIOD)) + 30):  # 30 periods at rest at the end
        t = k * PERIOD
        v = max(0.0, min(speed, accel * t, accel * (duration - t - PERIOD)))
        twist = np.asarray(direction, float) * v
        sim.measure()
        odometry.append(np.abs(sim.odometry.pose - sim.true_pose()))
        cmd = wheel_command(robot, twist)
        sim.command(WheelCommand(beta, cmd.steer_rate, cmd.drive_velocity))
        pose = integrate_pose(pose, twist, PERIOD)
        truth.append(sim.true_pose())
        slip.append(sim.wheel_slip.copy())
    return pose, np.array(truth), float(np.sqrt(np.mean(np.square(slip)))), np.max(odometry, axis=0)


# ------------------------------------------------------------------------------------------- the model


@pytest.mark.parametrize("name", ["duo2", "tri3", "mpo700"])
def test_model_of_every_shipped_robot_compiles_with_its_wheels_beside_the_steering_axes(name):
    robot = load_robot(name)
    model = mujoco.MjModel.from_xml_string(build_mjcf(robot, PERIOD))
    assert model.nu == 2 * robot.n
    assert model.opt.timestep == pytest.approx(PERIOD / 10)
    data = mujoco.MjData(model)
    beta = np.linspace(-2.0, 2.5, robot.n)
    pose = (0.3, -0.2, 0.7)
    data.qpos[:] = start_qpos(model, robot, pose, beta)
    mujoco.mj_forward(model, data)
    d, th = robot.caster_offset, pose[2]
    for i, (s, angle) in enumerate(zip(robot.positions, beta), start=1):
        c, sn = math.cos(th), math.sin(th)
        steer = np.array(pose[:2]) + [c * s[0] - sn * s[1], sn * s[0] + c * s[1]]
        # p_iW = p_iS + R(theta + beta_i) (0, -d): beside the axis, along the axle
        expected = steer + d * np.array([math.sin(th + angle), -math.cos(th + angle)])
        centre = data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"wheel_{i}")]
        np.testing.assert_allclose(centre[:2], expected, atol=1e-12)
        assert centre[2] == pytest.approx(robot.wheel_radius)


def test_a_robot_on_one_line_of_wheels_stands_and_masses_come_from_the_robot_file():
    data = {"name": "pair", "wheels": [{"x": 0.0, "y": 0.3}, {"x": 0.0, "y": -0.3}], "caster_offset": 0.03,
            "wheel_radius": 0.07, "limits": {"drive_velocity": 1.0, "drive_acceleration": 0.5, "steer_velocity": 2.0},
            "mass": {"base": 40.0, "module": 1.5, "wheel": 1.0}}
    robot = robot_from_dict(data)
    model = mujoco.MjModel.from_xml_string(build_mjcf(robot, PERIOD, Physics(payload_mass=10.0)))
    assert sum(model.body_mass) == pytest.approx(40.0 + 2 * (1.5 + 1.0) + 10.0)
    sim = MujocoSim(robot, PERIOD, np.zeros(3), np.zeros(2))
    for _ in range(75):
        sim.measure()
        sim.command(WheelCommand.rest(np.zeros(2)))
    assert np.max(np.abs(sim.true_pose())) < 1e-5  # neither tipped over nor crept


def floor_loads(sim) -> dict[str, float]:
    """The normal force [N] on every geom touching the floor."""
    loads = {}
    for i in range(sim.data.ncon):
        force = np.zeros(6)
        mujoco.mj_contactForce(sim.model, sim.data, i, force)
        loads[mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_GEOM, sim.data.contact[i].geom2)] = float(force[0])
    return loads


@pytest.mark.parametrize("offset", [(0.1, 0.0, 0.0), (0.1, 0.05, 0.2)])
def test_a_two_wheeled_base_tracks_with_a_payload_ahead_of_its_middle(tmp_path, offset):
    """duo2's ball supports beside the line of its wheels: stiff ones took 86 % of the weight, and 80 kg 10 cm
    forward lifted the rear wheel off the floor; the base spun round on the front wheel and ended 2.1 m / 2.6 rad
    from where its odometry said. Softer and farther out they leave both wheels on the floor."""
    robot = load_robot("duo2")
    options = MujocoOptions(payload_mass=80.0, payload_offset=offset)
    sim = MujocoSim(robot, PERIOD, np.zeros(3), np.full(2, -1.5), options)
    for _ in range(75):
        sim.measure()
        sim.command(WheelCommand.rest(np.full(2, -1.5)))
    loads = floor_loads(sim)
    assert sum(loads.values()) == pytest.approx(9.81 * sum(sim.model.body_mass), rel=0.01)
    assert loads.get("wheel_1", 0.0) > 0 and loads.get("wheel_2", 0.0) > 0
    result = CliRunner().invoke(app, ["track", "-q", "--target", "mujoco", "--robot", "duo2", "--trajectory",
                                      "quick-slalom", "--mujoco-payload", "80", "--mujoco-payload-offset",
                                      *map(str, offset), "--out", str(tmp_path / "run")])
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert result.exit_code == 0, result.output
    assert summary["final_true"]["e_p"] < 0.01 and summary["tracking_true"]["e_p_avg"] < 0.005


def test_a_run_whose_true_pose_ends_off_the_goal_fails_however_well_the_odometry_says_it_ended(tmp_path):
    """A two-wheeled base with 150 kg 15 cm ahead of its wheels' midpoint rests on its front wheel and the supports
    (a rigid chassis on supports beside its middle is a seesaw): the rear wheel lifts, the wheels slip and the base
    turns round while the wheel odometry, which cannot see slip, lands on the goal."""
    result = CliRunner().invoke(app, ["track", "-q", "--target", "mujoco", "--robot", "duo2", "--trajectory", "line",
                                      "--mujoco-payload", "150", "--mujoco-payload-offset", "0.15", "0", "0.2",
                                      "--out", str(tmp_path / "run")])
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["final"]["e_p"] < 0.01 and summary["final_true"]["e_p"] > 0.5
    assert result.exit_code == 1 and not summary["result"]["ok"]
    assert any("true pose ended" in why and "slipped" in why for why in summary["result"]["reasons"]), result.output


# ------------------------------------------------------------------- rigid-body motion, open loop


def test_straight_line_moves_the_base_as_the_commands_say():
    pose, truth, slip, odometry = open_loop((1.0, 0.0, 0.0), 0.5, 5.0)
    assert pose[0] == pytest.approx(2.0, abs=0.01)
    assert np.hypot(*(truth[-1, :2] - pose[:2])) < 1e-3  # within 1 mm over 2 m
    assert abs(truth[-1, 2]) < 1e-4
    assert slip < 3e-4
    assert odometry[0] < 5e-4 and odometry[1] < 5e-4 and odometry[2] < 5e-4


def test_rotation_in_place_keeps_the_centre_and_the_rate():
    pose, truth, slip, odometry = open_loop((0.0, 0.0, 1.0), 0.5, 5.0)
    assert np.max(np.hypot(truth[:, 0], truth[:, 1])) < 5e-4  # the centre does not drift
    assert abs(truth[-1, 2] - pose[2]) < 5e-4 * abs(pose[2])  # rate within 0.05 %
    assert slip < 3e-4
    assert odometry[2] < 5e-4 and max(odometry[:2]) < 5e-4


def test_arc_about_a_fixed_icr_keeps_its_radius():
    # ICR 1 m to the left of the base: v_x = 0.3 m/s, omega = 0.3 rad/s, one full turn
    pose, truth, slip, _ = open_loop((1.0, 0.0, 1.0), 0.3, 2 * math.pi / 0.3 + 1.0)
    x, y = truth[:, 0], truth[:, 1]
    fit, *_ = np.linalg.lstsq(np.column_stack([2 * x, 2 * y, np.ones_like(x)]), x * x + y * y, rcond=None)
    centre = fit[:2]
    radius = math.sqrt(fit[2] + centre @ centre)
    assert radius == pytest.approx(1.0, abs=5e-4)  # the circle the base traced
    assert np.max(np.abs(np.hypot(x - centre[0], y - centre[1]) - radius)) < 5e-4  # and it is one
    assert np.hypot(centre[0], centre[1] - 1.0) < 1e-3  # about the commanded ICR (the start shifts it a little)
    assert np.hypot(*(truth[-1, :2] - pose[:2])) < 2e-3 and truth[-1, 2] == pytest.approx(pose[2], abs=2e-3)
    assert slip < 3e-4


def test_steering_in_place_with_the_drive_compensation_leaves_the_base_at_rest():
    """v_iW = d * omega_i keeps every contact point still while the wheels turn (and without it the base moves)."""
    def drift(compensate: bool) -> float:
        sim = MujocoSim(MPO700, PERIOD, np.zeros(3), np.zeros(4))
        rates = np.array([2.0, -2.0, 2.0, -2.0])
        largest = 0.0
        for _ in range(150):
            meas = sim.measure()
            sim.command(WheelCommand(meas.beta, rates, MPO700.caster_offset * rates * compensate))
            largest = max(largest, float(np.hypot(*sim.true_pose()[:2])))
        if compensate:  # the steering follows its rate (without the compensation the wheels scrub and lag)
            assert sim.measure().beta == pytest.approx(rates * 2.0, abs=0.02)
        return largest

    assert drift(True) < 5e-4
    assert drift(False) > 5e-3


def test_implicit_integration_would_fake_slip_where_ours_rolls_cleanly():
    """Implicit-in-velocity integration makes the contact creep while the drive torque changes: the straight line's
    contact points slip ten times more and the odometry, which assumes rolling, drifts."""
    _, _, slip, odometry = open_loop((1.0, 0.0, 0.0), 0.5, 5.0, Physics(integrator="implicitfast"))
    assert slip > 3e-4 and odometry[0] > 5e-4  # fails the rolling checks above
    _, _, slip, odometry = open_loop((1.0, 0.0, 0.0), 0.5, 5.0, Physics(integrator="Euler"))
    assert slip < 3e-4 and odometry[0] < 5e-4


# ------------------------------------------------------------------------------------ closed loop


@pytest.mark.parametrize("robot", ["mpo700", "tri3", "duo2"])
def test_track_on_mujoco_follows_the_line_and_stops_on_its_end(robot, tmp_path):
    out = tmp_path / robot
    result = CliRunner().invoke(app, ["track", "--target", "mujoco", "--robot", robot, "--trajectory", "line",
                                      "--out", str(out), "-q"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["target"] == "mujoco"
    assert summary["bounds"]["violations"] == 0
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["final_true"]["e_p"] <= 0.02 and summary["final_true"]["e_theta"] <= 0.02
    assert summary["tracking_true"]["e_p_avg"] < 0.005
    # The speed figures are reported (and printed by `track`), not a goal of this test: beside two CPU-bound
    # processes on 2 cores even the processor-time factor fell below 20 (three failures at load 3-4)
    physics = summary["physics"]
    assert all(math.isfinite(physics[k]) and physics[k] > 0 for k in ("speed_factor", "cpu_speed_factor",
                                                                        "run_speed_factor"))
    header = (out / "log.csv").read_text().splitlines()[0].split(",")
    assert header[-3:] == ["x_true", "y_true", "theta_true"]


def test_mujoco_options_are_checked(tmp_path):
    def run(*args):
        return CliRunner().invoke(app, ["track", "--out", str(tmp_path / "x"), "-q", *args])

    assert run("--mujoco-payload", "10").exit_code == 2  # not the physics target
    assert run("--target", "mujoco", "--mujoco-steering", "torque").exit_code == 2
    assert run("--target", "mujoco", "--steer-lag", "0.05").exit_code == 2
    assert run("--target", "mujoco", "--mujoco-friction", "0").exit_code == 2
    assert not (tmp_path / "x").exists()

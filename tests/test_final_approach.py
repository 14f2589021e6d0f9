"""The final approach (swmrctl/tracker/final_approach.py; docs/method.md, section 4): a base at rest off its final
pose is carried onto it along the one ICR that joins the two poses, on any wheel layout, ideal or with lag and
noise, without a flip or a command beyond the limits."""

import numpy as np
import pytest

from hw.sim import SimOptions, Simulator
from swmrctl.config import load_robot, load_trajectory
from swmrctl.controller import Controller
from swmrctl.interfaces import State
from swmrctl.kinematics import WheelKinematics, integrate_pose, pose_errors
from swmrctl.run.loop import run_loop
from swmrctl.run.summary import summarize
from swmrctl.tracker import Tracker
from swmrctl.tracker.final_approach import plan
from swmrctl.trajectory import build_reference

from conftest import shipped_data, write_yaml


def random_robot(rng, n):
    """n wheels 0.2-0.45 m out at spread angles, a random caster offset (the MPO-700's limits and control)."""
    angles = np.sort(rng.uniform(0, 2 * np.pi, n)) + np.arange(n) * 0.3
    radii = rng.uniform(0.2, 0.45, n)
    return [{"x": float(r * np.cos(a)), "y": float(r * np.sin(a))} for r, a in zip(radii, angles)], rng.uniform(0, 0.06)


def robot_file(folder, name, wheels, offset, **control):
    data = shipped_data("robot", "duo2")
    data["name"], data["wheels"], data["caster_offset"] = name, wheels, float(offset)
    data["control"].update(control)
    return load_robot(str(write_yaml(folder, f"{name}.yaml", data)))


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_the_move_carries_the_rest_pose_onto_the_final_pose_along_an_icr_of_the_wheels(n):
    rng = np.random.default_rng(n)
    for _ in range(30):
        wheels, offset = random_robot(rng, n)
        kin = WheelKinematics([[w["x"], w["y"]] for w in wheels], offset)
        final = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-4, 4)])
        pose = final + np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.05)])
        beta = rng.uniform(-3, 3, n)
        move = plan(kin, pose, final, beta)
        np.testing.assert_allclose(integrate_pose(pose, move.twist, 1.0), move.target, atol=1e-12)
        np.testing.assert_array_equal(move.target, final)  # one move, position and heading
        np.testing.assert_allclose(kin.lateral_matrix(move.beta) @ move.twist, 0.0, atol=1e-12)
        assert np.all(np.abs(move.beta - beta) <= np.pi / 2 + 1e-12)
    assert plan(kin, final, final, beta) is None  # on it already


def test_an_icr_on_a_steering_joint_makes_the_move_a_translation():
    kin = WheelKinematics([[0.3, 0.0], [-0.15, 0.26], [-0.15, -0.26]], 0.04)
    final = np.array([1.0, 2.0, 0.5])
    # the rest pose rotated by 20 mrad about wheel 1's joint: the rotation's ICR is that joint
    joint = np.array([1.0 + 0.3 * np.cos(0.5), 2.0 + 0.3 * np.sin(0.5)])
    turn = -0.02
    c, s = np.cos(turn), np.sin(turn)
    rest_origin = joint + np.array([[c, -s], [s, c]]) @ (final[:2] - joint)
    pose = np.array([*rest_origin, final[2] + turn])
    move = plan(kin, pose, final, np.zeros(3))
    np.testing.assert_allclose(move.target, [final[0], final[1], pose[2]])  # the heading is left to the next move
    assert move.twist[2] == 0.0 and not kin.icr_on_joint(move.twist)


def stopped_off_the_goal(robot, offset, options=SimOptions()):
    """The tracker at the end of a Stopping that came to rest at the line's final pose moved by `offset` (in its
    body frame), run to its end in the simulator; (tracker, summary, true final pose)."""
    controller = Controller(robot, "clarabel-rti")
    tracker = Tracker(controller, build_reference(load_trajectory("line")))
    final = tracker.ref.final_pose()
    c, s = np.cos(final[2]), np.sin(final[2])
    pose = final + np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1], offset[2]])
    beta = np.zeros(tracker.n)
    tracker.state, tracker.t_start, tracker.held_beta = State.STOPPING, -tracker.ref.duration, beta.copy()
    tracker.stopping_steps = 1  # Stopping's second step: at rest, the exit rules are asked
    target = Simulator(tracker.kinematics, robot.bounds, tracker.period, pose, beta, options)
    log = run_loop(tracker, target, 60.0)
    return tracker, summarize(log, tracker, {}), target.pose


@pytest.mark.parametrize("n, offset", [
    (2, (0.008, -0.004, 0.015)),
    (3, (-0.02, 0.01, -0.03)),
    (4, (0.0, 0.0, 0.04)),  # a rotation in place: its ICR the base's origin
    (5, (0.03, 0.0, 0.0)),  # a translation
    (6, (0.004, 0.012, -0.01)),
])
def test_a_base_at_rest_off_the_goal_is_moved_onto_it(tmp_path, n, offset):
    rng = np.random.default_rng(100 + n)
    robot = robot_file(tmp_path, f"random{n}", *random_robot(rng, n))
    for options in (SimOptions(), SimOptions(steer_lag=0.05, drive_lag=0.05, latency_steps=1, noise_steering=0.002,
                                             noise_drive=0.005, seed=n)):
        tracker, summary, truth = stopped_off_the_goal(robot, offset, options)
        final, ctl = summary["final"], robot.control
        assert final["e_p"] <= ctl.approach_distance and final["e_theta"] <= ctl.approach_angle, (options, final)
        assert 1 <= summary["final_approaches"] <= ctl.approach_attempts
        assert summary["first_rest"]["e_p"] == pytest.approx(np.hypot(offset[0], offset[1]), abs=1e-9)
        assert summary["bounds"]["violations"] == 0 and summary["singularity"]["steering_flips"] == 0
        assert summary["fsm_states"][:4] == ["NoICR", "Ready", "Starting", "Stopping"]  # at rest: NoICR at once
        e_p, e_theta = pose_errors(truth, tracker.ref.final_pose())
        assert e_p <= 0.01 and e_theta <= 0.01  # the truth: odometry's drift over a few centimetres


def test_no_approach_within_its_tolerance_beyond_the_goal_or_when_switched_off(tmp_path):
    wheels, offset = random_robot(np.random.default_rng(7), 3)
    robot = robot_file(tmp_path, "random3", wheels, offset)
    off = robot_file(tmp_path, "random3-off", wheels, offset, approach_attempts=0)
    for rb, rest in ((robot, (0.003, 0.002, 0.004)), (robot, (0.06, 0.0, 0.0)), (robot, (0.0, 0.0, 0.06)),
                     (off, (0.008, 0.0, 0.02))):
        tracker, summary, _ = stopped_off_the_goal(rb, rest)
        assert summary["final_approaches"] == 0 and summary["fsm_states"] == ["Ready"]
        assert summary["final"]["e_p"] == pytest.approx(np.hypot(rest[0], rest[1]), abs=1e-9)
        assert summary["final"]["e_theta"] == pytest.approx(abs(rest[2]), abs=1e-9)
        assert tracker.finished and tracker.final_approach is None



HARSH = dict(steer_lag=0.1, drive_lag=0.1, latency_steps=2, noise_position=0.001, noise_heading=0.002,
             noise_steering=0.005, noise_drive=0.01)


@pytest.mark.parametrize("n, seed", [(6, 1), (8, 2)])
def test_a_final_approach_under_steering_noise_five_times_noicr_tolerance_ends(tmp_path, n, seed):
    """The campaign's class B: with 5 mrad of steering noise (noicr_tolerance 1 mrad) no step had every wheel of a
    6- or 8-wheeled base within the tolerance, and the final approach's NoICR steered on until the run's time ran
    out (60 s and more). Now its NoICR lands on the mean error, the move is made, and the run ends at rest on the
    goal within a few seconds."""
    rng = np.random.default_rng(200 + n)
    robot = robot_file(tmp_path, f"random{n}", *random_robot(rng, n))
    tracker, summary, truth = stopped_off_the_goal(robot, (0.002, 0.0, 0.017), SimOptions(**HARSH, seed=seed))
    ctl = robot.control
    assert summary["fault"] is None and tracker.finished, summary["events"]
    assert 1 <= summary["final_approaches"] <= ctl.approach_attempts
    assert summary["duration_s"] <= 15.0  # NoICR 1-4 s, the move 1-2 s, each approach
    final = summary["final"]
    assert final["e_p"] <= ctl.approach_distance and final["e_theta"] <= ctl.approach_angle, summary["events"]
    assert summary["bounds"]["violations"] == 0 and summary["singularity"]["steering_flips"] == 0
    e_p, e_theta = pose_errors(truth, tracker.ref.final_pose())
    assert e_p <= 0.01 and e_theta <= 0.01


def test_noicr_to_the_start_configuration_lands_under_the_same_noise(tmp_path):
    """The same test of NoICR before a run: an 8-wheeled base whose wheels stand 0.3 rad off the start configuration,
    with the harsh condition's lag, latency and 5 mrad of steering noise, reaches Starting within the time its
    regulation needs (it had waited for a step with all 8 wheels within 1 mrad: one in 10^6)."""
    robot = robot_file(tmp_path, "random8", *random_robot(np.random.default_rng(208), 8))
    controller = Controller(robot, "clarabel-rti")
    tracker = Tracker(controller, build_reference(load_trajectory("line")))
    pose = tracker.ref.start_pose()
    beta = tracker.start_configuration(pose, np.zeros(tracker.n)) + 0.3
    target = Simulator(tracker.kinematics, robot.bounds, tracker.period, pose, beta, SimOptions(**HARSH, seed=3))
    states = []
    while tracker.state is not State.STARTING and target.t < 10.0:
        cmd, info = tracker.step(target.measure())
        target.command(cmd)
        states.append(info.state)
    assert tracker.state is State.STARTING and tracker.fault is None
    assert State.NOICR in states  # (parallel wheels admit an ICR: Ready first, then start_configuration_needed)
    assert target.t <= tracker.noicr.limit  # within its bound: NoICR was not ended by noicr_overdue

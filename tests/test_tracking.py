"""Closed loop: FSM + NMPC (clarabel-rti) on the wheel-level simulator, the guarantees of issue 2."""

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from hw.sim import SimOptions
from swmrctl.interfaces import Bounds, Measurement, State, WheelCommand
from swmrctl.run.loop import RunLog, StepRow, clamp_command
from swmrctl.run.summary import summarize
from swmrctl.tracker import Tracker

from conftest import FULL_RUN, PAPER, run_in_sim, shipped_data, write_file, write_yaml

FEASIBLE = ["slalom", "circle-tangent", "circle-inward"]
# The stop rule that ends each paper trajectory's Moving: in the ideal simulator the predicted landing gets better
# until Algorithm 1 turns the base back in the reference's last second (the quick slalom's base leads its reference)
MOVING_ENDED_BY = {"quick-slalom": "turns_back", "slalom": "turns_back", "circle-tangent": "turns_back",
                   "circle-inward": "turns_back"}


@lru_cache(maxsize=None)
def run(robot: str, trajectory: str):
    """(scenario, log, summary) of the default tracker (clarabel-rti) in the simulator, once per pair."""
    return run_in_sim(robot, trajectory)


def noicr_trajectory(tmp_dir: Path) -> str:
    data = shipped_data("trajectory", "circle-tangent")
    data["name"] = "circle-no-icr"
    data["start_steering"] = [0.3, -0.5, 1.0, 0.2]  # these wheel axes have no common point
    return str(write_yaml(tmp_dir, "circle-no-icr.yaml", data))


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
    assert summary["result"] == {"ok": True, "reasons": [], "completed": True}


# Every shipped trajectory on every shipped robot; circle-fast, faster than every shipped robot's wheels, ends on its
# goal on all four since the base catches up (test_catch_up).
SHIPPED_RUNS = [(robot, trajectory) for robot in ("mpo700", "tri3", "duo2", "swerve3")
                for trajectory in (*PAPER, "lemniscate", "line")] + [("mpo700", "circle-fast")]


@pytest.mark.parametrize("robot, trajectory", SHIPPED_RUNS)
def test_every_shipped_robot_tracks_every_shipped_trajectory(robot, trajectory):
    """Exit 0 means tracked (issue 16): each of these ends within 2.3 mm and 0.019 rad of its final pose, with no
    flip, no clamp, no solver failure."""
    _, _, summary = run(robot, trajectory)
    assert summary["result"] == {"ok": True, "reasons": [], "completed": True}, summary["result"]


@pytest.mark.parametrize("trajectory", PAPER)
def test_paper_trajectories_on_mpo700(trajectory):
    _, _, summary = run("mpo700", trajectory)
    assert_guarantees(summary)
    assert summary["moving_ended_by"] == MOVING_ENDED_BY[trajectory]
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
    # The run ends when the reference does (9 s), on the final pose.
    assert summary["duration_s"] < 9.0 + 0.5
    assert summary["final"]["e_p"] < 0.005


def test_a_state_trajectory_that_turns_back_ends_in_a_stop_on_the_final_pose():
    """The quick slalom's base leads its reference at the end, so Algorithm 1 starts to reverse it."""
    scenario, log, summary = run("mpo700", "quick-slalom")
    stopping = [r for r in log.rows if r.info.state == State.STOPPING]
    first = stopping[0]
    assert any("turns back" in e for e in first.info.events)
    tau = first.t - scenario.tracker.t_start
    assert tau < scenario.reference.duration - 0.3  # well before the reference ends, at walking pace
    gain = scenario.tracker.stop_gain
    assert gain > scenario.robot.control.k_stop
    assert summary["final"]["e_p"] < 0.002 and summary["final"]["e_theta"] < 0.002
    # The raised gain asks no wheel to decelerate faster than the drive acceleration limit.
    a_max = scenario.robot.limits.drive_acceleration[1]
    period = 1.0 / scenario.robot.control.rate_hz
    drives = np.array([r.cmd.drive_velocity for r in stopping])
    assert np.max(np.abs(np.diff(drives, axis=0))) / period <= a_max
    assert max(abs(r.info.u[0]) for r in stopping) <= a_max
    # The NMPC never had to follow the reversal: the steering stayed calm to the end.
    assert summary["bounds"]["steer_velocity_max_abs"] < 0.5 * scenario.robot.limits.steer_velocity[1]
    assert summary["singularity"]["steering_flips"] == 0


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


def test_the_summary_of_a_run_that_never_reached_moving_names_no_stop_rule(noicr_run):
    scenario = noicr_run[0]
    tracker = Tracker(scenario.controller, scenario.reference)
    log = RunLog(tracker.period)
    for k in range(3):
        meas = Measurement(k * tracker.period, scenario.start_pose, np.array([0.3, -0.5, 1.0, 0.2]))
        cmd, info = tracker.step(meas)
        log.add(StepRow(meas.t, info, cmd, cmd, 0.0, 0.0), violated=False)
    summary = summarize(log, tracker, {})
    assert summary["fsm_states"] == ["NoICR"] and summary["moving_ended_by"] is None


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
    lim = Bounds((-0.9, 0.9), (-0.5, 0.5), (-2.0, 2.0))
    cmd = WheelCommand(np.zeros(2), np.array([2.0 + 5e-7, -1.0]), np.array([0.3, -0.9]))
    _, violated = clamp_command(cmd, np.zeros(3), lim)
    assert not violated
    sent, violated = clamp_command(WheelCommand(np.zeros(2), np.array([2.5, 0]), np.zeros(2)), np.zeros(3), lim)
    assert violated and sent.steer_rate[0] == 2.0


@pytest.fixture(scope="module")
def path_variants(tmp_path_factory):
    """One trajectory for every path type and orientation mode of a trajectory file not shipped as such."""
    d = tmp_path_factory.mktemp("paths")
    t = np.linspace(0.0, 16.0, 161)
    tau = t / 16.0
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)  # at rest, without acceleration, at both ends
    x, y = 2.0 * s, 0.4 * np.sin(np.pi * s)
    theta = 0.3 * s
    rows = "\n".join(f"{a:.6f},{b:.6f},{c:.6f},{e:.6f}" for a, b, c, e in zip(t, x, y, theta))
    write_file(d, "arc.csv", "t,x,y,theta\n" + rows + "\n")
    timing = {"duration": 20.0, "profile": "smooth", "ramp": 4.0}
    return {
        "waypoints-rate": str(write_yaml(d, "wp.yaml", {
            "name": "wp", "path": {"type": "waypoints", "points": [[0, 0], [1, 0.4], [2, 0], [3, -0.4]]},
            "orientation": {"mode": "rate", "rate": 0.05}, "timing": timing})),
        "samples-own-heading": str(write_yaml(d, "samples.yaml", {
            "name": "samples", "path": {"type": "samples", "file": "arc.csv"}})),
        "circle-outward": str(write_yaml(d, "out.yaml", {
            "name": "circle-out", "path": {"type": "circle", "center": [0, 1], "radius": 1.0,
                                           "start_angle_deg": -90, "turns": -0.5},
            "orientation": {"mode": "outward"}, "timing": timing})),
        "line-constant": str(write_yaml(d, "line.yaml", {
            "name": "line-const", "path": {"type": "line", "from": [0, 0], "to": [1.5, 0.5]},
            "orientation": {"mode": "tangent"}, "timing": {"duration": 8.0, "profile": "constant"}})),
        "lemniscate": "lemniscate",
        "line-fixed": "line",
    }


@pytest.mark.parametrize("variant", ["waypoints-rate", "samples-own-heading", "circle-outward",
                                     "line-constant", "lemniscate", "line-fixed"])
def test_every_path_type_and_orientation_mode_is_tracked(path_variants, variant):
    _, log, summary = run("mpo700", path_variants[variant])
    assert summary["fsm_states"] == FULL_RUN
    assert summary["bounds"]["violations"] == 0
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["final"]["e_p"] < 0.02
    assert summary["slip_max"] < 1e-6
    if variant != "line-constant":  # a reference that starts at full speed is first caught up with
        assert summary["tracking"]["e_p_avg"] < 0.005


@pytest.mark.parametrize("options", [
    SimOptions(steer_lag=0.05, drive_lag=0.05), SimOptions(latency_steps=1),
    SimOptions(noise_position=0.001, noise_heading=0.002, noise_steering=0.002, seed=1),
], ids=["lag", "latency", "noise"])
def test_non_ideal_simulator_still_tracks(options):
    _, _, summary = run_in_sim("mpo700", "circle-tangent", sim=options)
    assert summary["fsm_states"][-4:] == FULL_RUN[1:]
    assert summary["bounds"]["violations"] == 0
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["tracking"]["e_p_avg"] < 0.005
    assert summary["final"]["e_p"] < 0.02


def test_branch_correction_under_lag_stays_within_the_limits():
    """With lagging drives the coordinated wheels fall behind their angles near the driving bound; steering
    them back must not ask for more than the limits (it did: 28 clamped steps on the quick slalom)."""
    _, _, summary = run_in_sim("mpo700", "quick-slalom", "daqp-rti",
                                sim=SimOptions(steer_lag=0.05, drive_lag=0.05, latency_steps=1))
    assert summary["bounds"]["violations"] == 0
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["final"]["e_p"] < 0.02


def test_the_stop_lands_under_lag_latency_and_odometry_from_noisy_joints():
    """The open-loop stop alone ended this run 12.9 cm / 0.134 rad off: odometry pulled the estimate of v_1S
    towards the lagging wheels and the stop decayed at about 0.68 K. Stopping re-plans K once its rest drifts."""
    from swmrctl.scenario import build_scenario, execute, make_target

    scenario = build_scenario("mpo700", "circle-tangent", "clarabel-rti")
    options = SimOptions(steer_lag=0.05, drive_lag=0.05, latency_steps=1, noise_steering=0.002, noise_drive=0.005,
                         seed=1)
    _, summary = execute(scenario, make_target("sim", scenario, sim=options), "clarabel-rti", "sim")
    assert summary["moving_ended_by"] == "nearest_rest"
    assert summary["final"]["e_p"] <= 0.01 and summary["final"]["e_theta"] <= 0.01
    assert summary["final_true"]["e_p"] <= 0.03 and summary["final_true"]["e_theta"] <= 0.03
    assert summary["bounds"]["violations"] == 0 and summary["singularity"]["steering_flips"] == 0


def test_a_stop_at_speed_keeps_the_drive_acceleration_bound(tmp_path):
    """Issue 16: the quarter turn of the watchdog tests (0.53 m/s when the nearest-rest rule ends Moving) stopped
    with k_stop = 1/s, a = -0.534 m/s² against the MPO-700's 0.5: 5 clamped steps. Stopping's K is bounded."""
    quarter_turn = {"name": "quarter-turn", "orientation": {"mode": "tangent"},
                    "path": {"type": "circle", "center": [0.0, 0.8], "radius": 0.8, "start_angle_deg": -90,
                             "turns": 0.25},
                    "timing": {"duration": 5.0, "profile": "smooth", "ramp": 2.0}}
    _, _, summary = run_in_sim("mpo700", str(write_yaml(tmp_path, "quarter-turn.yaml", quarter_turn)))
    # (with the rule hold of issue 25 nearest_rest no longer fires at 0.53 m/s: the run goes on and ends by
    # turns_back at 0.13 m/s, 5 micrometres off; stopping_gain's bound at speed: test_stop_planner)
    assert summary["moving_ended_by"] in ("nearest_rest", "turns_back")
    assert summary["bounds"]["violations"] == 0
    assert summary["bounds"]["drive_acceleration_max_abs"] <= summary["limits"]["drive_acceleration"][1]
    assert summary["final"]["e_p"] < 0.01 and summary["final"]["e_theta"] < 0.02


def test_a_reference_that_starts_slower_than_starting_hands_over_is_joined_without_a_singularity(tmp_path):
    """A smooth profile with a long ramp (a random reference of the campaign, docs/campaign.md classes A and A2) moves
    its joints at 0.1-0.3 sign_epsilon when Starting hands over at start_speed: the base was ahead and faster,
    Algorithm 1 slowed it towards rest and the sign margins, which followed Algorithm 1's trajectory, let a joint
    stop in Moving (1e-4 m/s): 28 rad/s of steering asked, a fault, exit 1. Now Moving joins the reference where
    every joint moves at epsilon, and the sign constraints keep the joints there."""
    path = write_yaml(tmp_path, "slow-start.yaml", {
        "name": "slow-start", "path": {"type": "lemniscate", "center": [0.0, 0.0], "size": 0.4703, "loops": 1.0},
        "orientation": {"mode": "rate", "rate": -0.082278},
        "timing": {"duration": 24.648, "profile": "smooth", "ramp": 5.811}})
    scenario, log, summary = run_in_sim("mpo700", str(path))
    assert summary["result"] == {"ok": True, "reasons": [], "completed": True}
    assert summary["bounds"]["violations"] == 0 and summary["singularity"]["steering_flips"] == 0
    assert summary["slack_steps"] == 0  # no sign constraint (nor bound) needed its slack
    events = [e["event"] for e in summary["events"]]
    assert any(e.startswith("the reference starts slower than the base: its clock moved on by") for e in events)
    epsilon = scenario.robot.nmpc.sign_epsilon
    moving = [row for row in log.rows if row.info.state == State.MOVING]
    for row in moving:  # every joint well above rest in Moving, but where the reference comes to rest at its end
        if row.t < moving[-1].t - 2.0:
            assert np.min(np.abs(row.info.joint_speed)) >= 0.5 * epsilon, row.t

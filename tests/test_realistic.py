"""The stop lands under lag, latency and noise (issue 13, item 3; docs/method.md, sections 3.3 and 4).

With 50 ms steering and drive lag, one period of latency and odometry from noisy joint states, every run is to
end within 1 cm / 0.01 rad of its final pose by the estimate and within 3 cm / 0.03 rad by the truth, with no
violation and no steering flip; in MuJoCo (its own servo dynamics, latency and the same noise) likewise; and
steering noise at rest must not send a robot that stands in its start configuration into NoICR.
"""

import numpy as np
import pytest

from hw.sim import SimOptions
from swmrctl.scenario import build_scenario, execute, make_target
from swmrctl.interfaces import Measurement, State
from swmrctl.tracker import Tracker

NOISE_STEERING, NOISE_DRIVE = 0.002, 0.005


def realistic(seed: int) -> SimOptions:
    return SimOptions(steer_lag=0.05, drive_lag=0.05, latency_steps=1, noise_steering=NOISE_STEERING,
                      noise_drive=NOISE_DRIVE, seed=seed)


def run(robot: str, trajectory: str, target: str = "sim", **options) -> dict:
    scenario = build_scenario(robot, trajectory, "clarabel-rti")
    if target == "mujoco":
        from hw.mujoco_sim import MujocoOptions

        made = make_target("mujoco", scenario, mujoco=MujocoOptions(**options))
    else:
        made = make_target("sim", scenario, sim=options.get("sim", SimOptions()))
    return execute(scenario, made, "clarabel-rti", target)[1]


def assert_lands(summary: dict) -> None:
    final, truth = summary["final"], summary["final_true"]
    assert final["e_p"] <= 0.01 and final["e_theta"] <= 0.01, final
    assert truth["e_p"] <= 0.03 and truth["e_theta"] <= 0.03, truth
    assert summary["bounds"]["violations"] == 0
    assert summary["singularity"]["steering_flips"] == 0


@pytest.mark.parametrize("robot, trajectory, seed", [
    ("mpo700", "quick-slalom", 1),  # was 19.7 cm / 0.14 rad off: the estimate's leak braked at 0.7 of the bound
    ("mpo700", "lemniscate", 1),  # was 14 mrad off in heading: the stop's landing ignored the heading
    ("tri3", "circle-inward", 1),  # was 6 cm off, 29 violations
    ("duo2", "circle-inward", 2),  # started along a random ICR of its two collinear axes: flips, 0.6 m off
    ("duo2", "quick-slalom", 1),  # was 4.9 cm / 56 mrad off, flips and a violation
])
def test_the_stop_lands_under_lag_latency_and_noise(robot, trajectory, seed):
    summary = run(robot, trajectory, sim=realistic(seed))
    assert_lands(summary)
    assert summary["fsm_states"][0] == "Ready"  # no NoICR at rest from the steering noise


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_heading_the_stop_could_not_land_is_approached(seed):
    """tri3 on the quick slalom, whose reference asks its drives for more than their bound: with 50 ms of lag the
    stop's fixed arc rests 7.5 mm / 15 mrad off (Moving ends 18 mrad behind), and the final approach carries the
    base from there onto the final pose along the one ICR that joins them."""
    summary = run("tri3", "quick-slalom", sim=realistic(seed))
    assert summary["first_rest"]["e_theta"] > 0.01  # where the stop rested
    assert_lands(summary)
    assert summary["final_approaches"] >= 1 and summary["result"]["ok"]
    events = [e["event"] for e in summary["events"]]
    assert "at rest off the final pose: final approach" in events


def test_the_ideal_simulator_lands_on_the_final_pose():
    """Where the world does what the tracker says, the stop lands where it was planned: the prediction knows
    that Stopping ends at stop_speed, and the landing weighs the heading (was 1.8 mm / 18.3 mrad off)."""
    summary = run("mpo700", "slalom")
    assert summary["final"]["e_p"] <= 0.0005 and summary["final"]["e_theta"] <= 0.0005, summary["final"]
    assert summary["bounds"]["violations"] == 0 and summary["singularity"]["steering_flips"] == 0


def test_the_stop_lands_in_mujoco_with_latency_and_noise():
    pytest.importorskip("mujoco", reason="target mujoco needs the package mujoco (pip install 'swmrctl[mujoco]')")
    summary = run("mpo700", "quick-slalom", "mujoco", latency_steps=1, noise_steering=NOISE_STEERING,
                  noise_drive=NOISE_DRIVE, seed=1)
    assert_lands(summary)
    assert summary["fsm_states"][0] == "Ready"


def test_the_estimate_integrates_what_was_applied_whatever_lagging_wheels_measure():
    """v_1S and omega are the state the commands are made from: odometry of wheels that lag them by 50 ms must
    not pull them back (the old blend did: every acceleration, the braking of the quick slalom and Stopping's
    decay came out at about 0.7 of what was applied)."""
    scenario = build_scenario("mpo700", "line", "clarabel-rti")
    tr, pose, beta = scenario.tracker, scenario.start_pose, scenario.start_beta
    tr.step(Measurement(0.0, pose, beta, np.zeros(3)))  # Ready
    assert tr.state == State.STARTING
    t, v = 0.0, []
    for _ in range(10):
        t += tr.period
        _, info = tr.step(Measurement(t, pose, beta, np.zeros(3)))  # the wheels have not moved yet
        assert info.state == State.STARTING
        v.append(tr.estimate.v)
    np.testing.assert_allclose(np.diff(v), tr.a_sign * tr.ctl.a_init * tr.period, rtol=1e-12)


@pytest.mark.parametrize("robot, trajectory", [("mpo700", "circle-inward"), ("mpo700", "quick-slalom"),
                                               ("tri3", "circle-inward")])
def test_steering_noise_at_rest_does_not_send_the_start_configuration_into_noicr(robot, trajectory):
    """Every wheel off its start angle by up to three noise deviations, in every combination of signs:
    the wheels still admit an ICR and the run starts."""
    scenario = build_scenario(robot, trajectory, "clarabel-rti")
    n = scenario.robot.n
    for k in range(2**n):
        signs = np.array([1.0 if k >> i & 1 else -1.0 for i in range(n)])
        beta = scenario.start_beta + 3 * NOISE_STEERING * signs
        tracker = Tracker(scenario.controller, scenario.reference)
        _, info = tracker.step(Measurement(0.0, scenario.start_pose, beta))
        assert info.rules == ["initial_icr", "trajectory_available"], (signs, info.rules)

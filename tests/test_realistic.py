"""The stop lands under lag, latency and noise (issue 13, item 3; docs/method.md, sections 3.3 and 4).

With 50 ms steering and drive lag, one period of latency and odometry from noisy joint states, every run is to
end within 1 cm / 0.01 rad of its final pose by the estimate and within 3 cm / 0.03 rad by the truth, with no
violation and no steering flip; in MuJoCo (its own servo dynamics, latency and the same noise) likewise; and
steering noise at rest must not send a robot that stands in its start configuration into NoICR.
"""

import numpy as np
import pytest

from hw.sim import SimOptions
from swmrctl.app import build_scenario, execute, make_target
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

"""Wheel odometry from joint states: exact for rigid motions, continuous steering, and the simulator's noisy path."""

from __future__ import annotations

import numpy as np
import pytest

from hw.sim import SimOptions, Simulator
from swmrctl.config import load_robot
from swmrctl.estimation import OdometryUntrusted, StampCheck, WheelOdometry
from swmrctl.interfaces import WheelCommand
from swmrctl.kinematics import WheelKinematics, integrate_pose

ROBOT = load_robot("mpo700")
KINEMATICS = WheelKinematics(ROBOT.positions, ROBOT.caster_offset)
H = 0.01


def wheel_states(twist):
    """Steering angles and driving velocities of wheels that roll without slip under a body twist."""
    vx, vy, w = twist
    joint = np.column_stack([vx - w * KINEMATICS.a, vy + w * KINEMATICS.b])  # velocity of each S_i
    beta = np.arctan2(joint[:, 1], joint[:, 0])
    drive = np.hypot(joint[:, 0], joint[:, 1]) + KINEMATICS.d * w  # v_iW = v_iS + d (omega + omega_i), omega_i = 0
    return beta, drive


@pytest.mark.parametrize("twist", [(0.5, 0.0, 0.0), (0.2, -0.1, 0.0), (0.3, 0.1, 0.4), (0.0, 0.0, 0.8)])
def test_rigid_motion_is_integrated_exactly(twist):
    beta, drive = wheel_states(np.array(twist, float))
    odometry = WheelOdometry(KINEMATICS, (1.0, 2.0, 0.3))
    for k in range(101):
        odometry.update(k * H, beta, np.zeros(4), drive)
    meas = odometry.measurement(1.0)
    np.testing.assert_allclose(meas.pose, integrate_pose(np.array([1.0, 2.0, 0.3]), np.array(twist), 1.0), atol=1e-9)
    np.testing.assert_allclose(meas.twist, twist, atol=1e-12)
    assert odometry.slip < 1e-12


def test_steering_is_unwrapped_onto_a_continuous_branch():
    odometry = WheelOdometry(KINEMATICS, (0.0, 0.0, 0.0))
    angles = np.linspace(3.0, 3.4, 9)  # crosses pi; the driver reports it modulo one turn
    for k, angle in enumerate(angles):
        reported = (angle + np.pi) % (2 * np.pi) - np.pi
        odometry.update(k * H, np.full(4, reported), np.full(4, 0.4 / (8 * H)), np.zeros(4))
    np.testing.assert_allclose(odometry.measurement(0.0).beta, angles[-1], atol=1e-12)


def test_no_measurement_before_the_first_joint_state():
    with pytest.raises(RuntimeError):
        WheelOdometry(KINEMATICS, (0.0, 0.0, 0.0)).measurement(0.0)


def drive_straight(options: SimOptions, steps: int = 75):
    sim = Simulator(KINEMATICS, ROBOT.bounds, 1 / 75, (0.0, 0.0, 0.0), np.zeros(4), options)
    meas = sim.measure()
    for _ in range(steps):
        sim.command(WheelCommand(np.zeros(4), np.zeros(4), np.full(4, 0.3)))
        meas = sim.measure()
    return sim, meas


def test_simulator_without_noise_reports_the_true_state():
    sim, meas = drive_straight(SimOptions())
    assert meas.twist is None
    np.testing.assert_array_equal(meas.pose, sim.pose)


def test_simulator_with_noise_measures_through_odometry():
    sim, meas = drive_straight(SimOptions(noise_drive=1e-12))
    assert meas.twist is not None and meas.twist[0] == pytest.approx(0.3)
    np.testing.assert_allclose(meas.pose, sim.pose, atol=1e-9)
    sim, meas = drive_straight(SimOptions(noise_drive=0.01, noise_steering=0.002, seed=1))
    assert meas.pose[0] == pytest.approx(sim.pose[0], abs=0.01)  # drifts, as odometry does
    assert meas.pose[0] != sim.pose[0]


# --------------------------------------------------------------------------- the joint states' stamps (issue 16 §3)

NOW = 1.7e9  # s, ROS time: the system clock


def odometry_of_stamps(stamps, every=H, check=None):
    """Odometry driving at 0.5 m/s along x, fed joint states stamped `stamps` (offsets from NOW), one taken every
    `every` s of the clock, through `check` if given (as a ROS target does): (pose x, check)."""
    beta, drive = wheel_states(np.array([0.5, 0.0, 0.0]))
    odometry = WheelOdometry(KINEMATICS, (0.0, 0.0, 0.0))
    for k, offset in enumerate(stamps):
        clock = NOW + k * every
        if check is None or check.accept(NOW + offset, clock):
            odometry.update(NOW + offset, beta, np.zeros(4), drive)
    return odometry.pose[0], check


def fresh_check(limit=10):
    return StampCheck(tolerance=0.05, max_interval=0.1, limit=limit, window=1.0)


@pytest.mark.parametrize("fault,bad_stamp", [
    ("one hour ago", lambda k: k * H - 3600.0),  # a clock step back, a second publisher, a replayed bag
    ("zero", lambda k: -NOW),
    ("one hour ahead", lambda k: k * H + 3600.0),
    ("out of order", lambda k: k * H - 0.5),
])
def test_a_burst_of_bad_stamps_is_rejected_counted_and_never_integrated(fault, bad_stamp):
    """Issue 16: one burst stamped an hour ago made the pose jump 36.7 m, a zero stamp 14.9 m."""
    good = [k * H for k in range(100)]
    stamps = good[:50] + [bad_stamp(k) for k in range(50, 55)] + good[55:]
    unchecked, _ = odometry_of_stamps(stamps)
    checked, check = odometry_of_stamps(stamps, check=fresh_check())
    assert abs(unchecked - 0.5 * 0.99) > 0.04  # without the check the pose is thrown (or loses the burst's travel)
    assert checked == pytest.approx(0.5 * 0.99, abs=1e-6)  # the burst's interval bridged by the next good stamp
    assert check.rejected == 5 and check.accepted == 95
    assert check.counters()["rejected_stamps"] == 5


def test_an_interval_is_trusted_only_as_far_as_the_arrival_times_bear_it_out():
    # Each stamp within the clock's tolerance, but the second 0.07 s after the first, arriving 0.01 s after it.
    check = fresh_check(limit=1000)
    assert check.accept(NOW - 0.04, NOW)
    assert not check.accept(NOW + 0.03, NOW + 0.01)
    assert check.reasons == {"interval longer than its arrival interval": 1}
    assert check.accept(NOW + 0.02, NOW + 0.02)


def test_joint_states_queued_behind_a_late_step_are_integrated_and_nothing_older():
    """A step 0.25 s late takes 25 joint states at once: the older ones waited in the reader (their age is the
    step's lateness), only the newest is held to the clock; a stamp older than the lateness is still rejected."""
    check = fresh_check(limit=1000)
    assert check.accept(NOW, NOW)
    late = NOW + 0.25
    batch = [NOW + k * 0.01 for k in range(1, 26)]
    assert not check.accept(batch[0], late)  # alone, 0.24 s behind the clock
    assert all(check.accept(stamp, late, queued=k < len(batch) - 1) for k, stamp in enumerate(batch))
    assert check.accepted == 26
    check = fresh_check(limit=1000)
    assert check.accept(NOW, NOW)
    assert not check.accept(NOW + 0.005 - 3600.0, late, queued=True)  # out of order
    check = fresh_check(limit=1000)
    assert not check.accept(NOW - 0.3, NOW, queued=True)  # nothing accepted yet: no lateness to allow for
    assert check.reasons == {"behind the clock": 1}


def test_too_many_rejected_stamps_or_a_gap_make_the_odometry_untrusted():
    check = fresh_check(limit=10)
    assert check.accept(NOW, NOW)
    for k in range(1, 11):
        assert not check.accept(NOW - 3600.0, NOW + k * H)
    with pytest.raises(OdometryUntrusted, match="11 joint states' stamps rejected within 1 s"):
        check.accept(NOW - 3600.0, NOW + 11 * H)
    check = fresh_check()
    assert check.accept(NOW, NOW)
    with pytest.raises(OdometryUntrusted, match="stamps jump 0.120 s .* the odometry has a gap"):
        check.accept(NOW + 0.12, NOW + 0.12)
    # Rejections spread out do not add up: one every 0.6 s for 6 s, at most 2 within any 1 s window, limit 2.
    check = fresh_check(limit=2)
    for k in range(600):
        assert check.accept(NOW + k * H, NOW + k * H)
        if k % 60 == 0:
            assert not check.accept(0.0, NOW + k * H)
    assert check.rejected == 10 and check.reasons == {"zero": 10}

"""WheelKinematics: forward and inverse kinematics of the wheels, the ICR tests, and the SE(2) helpers."""

import math

import numpy as np
import pytest

from swmrctl.kinematics import WheelKinematics, integrate_pose, twist_between, wrap_angle

MPO700 = np.array([[0.24, -0.19], [0.24, 0.19], [-0.24, 0.19], [-0.24, -0.19]])
D = 0.045


def random_wheels(rng, n):
    """n steering joints at distinct random places around the base's origin."""
    angles = np.sort(rng.uniform(0, 2 * np.pi, n)) + np.arange(n) * 0.1
    radii = rng.uniform(0.15, 0.45, n)
    return WheelKinematics(np.column_stack([radii * np.cos(angles), radii * np.sin(angles)]), rng.uniform(0.0, 0.06))


def random_twist(rng):
    return np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), rng.uniform(-1.5, 1.5)])


def steering_for(kin, twist, rng=None):
    """Wheel angles that realise a twist, each on a random branch (beta or beta + pi) when rng is given."""
    joint = kin.joint_velocities(twist)
    beta = np.arctan2(joint[:, 1], joint[:, 0])
    if rng is not None:
        beta = beta + np.pi * rng.integers(0, 2, kin.n)
    return beta


def coordinated(seed, n, count=10):
    """Random wheels, a random twist, and wheel angles that realise it (each on a random branch)."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        kin = random_wheels(rng, n)
        twist = random_twist(rng)
        yield kin, twist, steering_for(kin, twist, rng)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_forward_inverts_inverse_on_random_twists(n):
    rng = np.random.default_rng(n)
    for kin, twist, beta in coordinated(100 + n, n, count=20):
        rates = rng.normal(size=n)
        drive, speed = kin.drive_velocities(twist, beta)
        # a steering wheel's centre moves by d * omega_i on top: v_iW = v_iS + d (omega + omega_i)
        fitted, slip = kin.fit_twist(beta, rates, drive + kin.d * rates)
        np.testing.assert_allclose(fitted, twist, atol=1e-10)
        assert slip < 1e-10
        np.testing.assert_allclose(np.abs(speed), kin.joint_speeds(twist), atol=1e-12)
        np.testing.assert_allclose(drive, speed + kin.d * twist[2], atol=1e-15)


def test_slip_is_zero_for_a_rigid_motion_and_positive_otherwise():
    kin = WheelKinematics(MPO700, D)
    twist = np.array([0.3, 0.1, 0.4])
    beta = steering_for(kin, twist)
    drive, _ = kin.drive_velocities(twist, beta)
    _, slip = kin.fit_twist(beta, np.zeros(4), drive)
    assert slip < 1e-12
    faster = drive.copy()
    faster[2] += 0.05  # one wheel rolls faster than the others
    _, slip = kin.fit_twist(beta, np.zeros(4), faster)
    assert slip > 0.01
    askew = beta.copy()
    askew[1] += 0.2  # one wheel steered off the common ICR
    _, slip = kin.fit_twist(askew, np.zeros(4), drive)
    assert slip > 0.01


def test_wheels_turning_in_place_leave_the_base_at_rest():
    """v_iW = d * omega_i is the drive of a wheel whose joint stands still (NoICR)."""
    kin = WheelKinematics(MPO700, D)
    rates = np.array([1.0, -0.5, 0.3, 2.0])
    twist, slip = kin.fit_twist(np.array([0.3, -0.5, 1.0, 0.2]), rates, D * rates)
    np.testing.assert_allclose(twist, 0.0, atol=1e-15)
    assert slip < 1e-15


def test_lateral_rows_of_the_wheel_equations_are_the_lateral_matrix():
    kin = WheelKinematics(MPO700, D)
    beta = np.array([0.3, -0.5, 1.0, 0.2])
    np.testing.assert_array_equal(kin.wheel_equations(beta)[4:], kin.lateral_matrix(beta))


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_reduced_state_and_v1s_are_inverse(n):
    rng = np.random.default_rng(10 + n)
    for _ in range(10):
        kin = random_wheels(rng, n)
        beta_1, v, omega = rng.uniform(-3, 3), rng.uniform(-0.8, 0.8), rng.uniform(-1, 1)
        twist = kin.twist_from_reduced(beta_1, v, omega)
        assert twist[2] == omega
        assert kin.v1s(twist, beta_1) == pytest.approx(v, abs=1e-12)
        joint_1 = kin.joint_velocities(twist)[0]  # S_1 moves along wheel 1's rolling direction
        np.testing.assert_allclose(joint_1, v * np.array([math.cos(beta_1), math.sin(beta_1)]), atol=1e-12)
        beta = np.full(n, beta_1)
        assert kin.drive_velocities(twist, beta)[1][0] == pytest.approx(v, abs=1e-12)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_coordinated_wheels_have_the_icr_of_their_twist(n):
    for kin, twist, beta in coordinated(20 + n, n):
        null, residual = kin.icr_twist(beta)
        assert residual < 1e-9 and kin.has_icr(beta, 1e-6)
        assert abs(abs(null @ twist) - np.linalg.norm(twist)) < 1e-9  # the same twist up to scale
        icr = kin.icr_point(twist)
        for (b, a), angle in zip(kin.positions, beta):  # every wheel axis passes through the ICR
            assert abs((icr - np.array([b, a])) @ np.array([np.cos(angle), np.sin(angle)])) < 1e-9


def test_inconsistent_wheels_have_no_icr():
    kin = WheelKinematics(MPO700, D)
    beta = np.array([0.3, -0.5, 1.0, 0.2])
    twist, residual = kin.icr_twist(beta)
    assert residual > 1e-2
    worst = kin.misalignment(beta, twist)
    assert worst > 0.1
    assert not kin.has_icr(beta, 1e-3)
    assert not kin.has_icr(beta, np.nextafter(worst, 0.0))
    assert kin.has_icr(beta, worst)  # the tolerance is on the wheels' angles, inclusive


def test_misalignment_is_the_largest_wheel_angle_off_the_twist_mod_pi():
    kin = WheelKinematics(MPO700, D)
    twist = np.array([0.2, 0.1, 0.4])
    beta = steering_for(kin, twist)
    assert kin.misalignment(beta, twist) < 1e-12
    assert kin.misalignment(beta + np.array([0.0, np.pi, 0.0, -np.pi]), twist) < 1e-9  # turned round: same axis
    off = beta + np.array([0.0, 0.004, -0.007, 0.002])
    assert kin.misalignment(off, twist) == pytest.approx(0.007, rel=1e-9)
    # a wheel whose joint the twist leaves at rest fits any angle
    b1, a1 = MPO700[0]
    about_joint_1 = np.array([a1, -b1, 1.0])
    beta = steering_for(kin, about_joint_1)
    beta[0] = 1.234
    assert kin.misalignment(beta, about_joint_1) < 1e-9
    # in one batch (the log's ICR column), row by row the same; a twist that moves no joint: 0
    batch = kin.misalignments(np.array([off, beta, off]), np.array([twist, about_joint_1, np.zeros(3)]))
    np.testing.assert_allclose(batch, [0.007, 0.0, 0.0], rtol=1e-9, atol=1e-9)


def test_collinear_axes_start_along_the_wanted_icr_whatever_the_noise():
    """Two wheels across the line joining them admit every ICR on that line; steering noise made the smallest
    singular vector any of them (duo2 started circle-inward at a random curvature). Of those they admit, the
    twist nearest the wanted one is taken; wheels that admit one ICR keep it."""
    kin = WheelKinematics(np.array([[0.25, 0.0], [-0.25, 0.0]]), D)
    wanted = np.array([0.0, 1.0, -1.0]) / np.sqrt(2.0)  # sideways, turning about (1, 0)
    rng = np.random.default_rng(3)
    for _ in range(50):
        beta = np.pi / 2 + rng.normal(0.0, 0.002, 2)
        twist = kin.icr_twist_toward(beta, wanted, 0.015)
        assert kin.misalignment(beta, twist) <= 0.015
        np.testing.assert_allclose(twist, wanted, atol=0.01)
    four = WheelKinematics(MPO700, D)
    beta = steering_for(four, np.array([0.2, 0.1, 0.4]))
    null, _ = four.icr_twist(beta)
    assert abs(abs(four.icr_twist_toward(beta, wanted, 0.015) @ null) - 1.0) < 1e-12


def test_two_wheels_always_have_an_icr():
    kin = WheelKinematics(np.array([[0.25, 0.0], [-0.25, 0.0]]), D)
    for beta in ([0.3, -1.2], [1.0, 1.0], [0.0, np.pi / 2]):
        assert kin.has_icr(np.array(beta), 1e-12)


def test_parallel_wheels_put_the_icr_at_infinity():
    kin = WheelKinematics(MPO700, D)
    beta = np.full(4, 0.3)
    twist, residual = kin.icr_twist(beta)
    assert residual < 1e-12 and kin.has_icr(beta, 1e-9)
    assert abs(twist[2]) < 1e-12  # a pure translation, along the wheels
    assert abs(twist[0] * math.sin(0.3) - twist[1] * math.cos(0.3)) < 1e-12
    assert kin.icr_point(twist) is None
    assert kin.curvature(beta) == pytest.approx(0.0, abs=1e-12)
    assert not kin.icr_on_joint(twist)
    # a wheel turned round (beta + pi) rolls along the same line
    assert kin.curvature(beta + np.array([0, np.pi, 0, np.pi])) == pytest.approx(0.0, abs=1e-12)


def test_icr_on_a_steering_joint():
    kin = WheelKinematics(MPO700, D)
    b2, a2 = MPO700[1]
    about_joint_2 = np.array([a2, -b2, 1.0])  # rotation about S_2: (v_x, v_y) = omega (a_2, -b_2)
    np.testing.assert_allclose(kin.icr_point(about_joint_2), [b2, a2], atol=1e-15)
    assert kin.joint_speeds(about_joint_2)[1] < 1e-15
    assert kin.icr_on_joint(about_joint_2)
    assert kin.icr_on_joint(np.array([a2, -b2 + 1e-5, 1.0]))  # within 1e-3 of the fastest joint's speed
    assert not kin.icr_on_joint(np.array([a2, -b2 + 0.01, 1.0]))
    assert not kin.icr_on_joint(np.array([0.0, 0.0, 1.0]))  # about the centre, between the joints
    beta = steering_for(kin, np.array([MPO700[0, 1], -MPO700[0, 0], 1.0]))  # rotation about S_1
    beta[0] = 0.7  # any angle fits the wheel whose joint is the ICR
    assert kin.has_icr(beta, 1e-9)
    assert kin.curvature(beta) == float("inf")  # wheel 1 cannot roll


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_curvature_against_the_closed_form(n):
    """1/kappa = (b_1 - c_x) sin(beta_1) - (a_1 - c_y) cos(beta_1), (c_x, c_y) the ICR."""
    for kin, twist, beta in coordinated(30 + n, n):
        cx, cy = kin.icr_point(twist)
        b1, a1 = kin.positions[0]
        inverse = (b1 - cx) * math.sin(beta[0]) - (a1 - cy) * math.cos(beta[0])
        assert 1.0 / kin.curvature(beta) == pytest.approx(inverse, rel=1e-9)
        # and omega / v_1S of the twist itself
        assert kin.curvature(beta) == pytest.approx(twist[2] / kin.v1s(twist, beta[0]), rel=1e-9)


def test_icr_point_of_a_rotation():
    np.testing.assert_allclose(WheelKinematics.icr_point(np.array([0.2, -0.4, 0.5])), [0.8, 0.4])
    assert WheelKinematics.icr_point(np.array([0.2, -0.4, 1e-12])) is None


def test_positions_must_be_pairs():
    with pytest.raises(ValueError):
        WheelKinematics(np.zeros((3, 3)), D)


def test_wrap_angle_is_in_the_half_open_interval():
    angles = np.linspace(-20, 20, 4001)
    wrapped = wrap_angle(angles)
    assert np.all(wrapped > -np.pi) and np.all(wrapped <= np.pi)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(angles), atol=1e-12)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert wrap_angle(0.5) == pytest.approx(0.5)


@pytest.mark.parametrize("twist", [(0.5, 0.0, 0.0), (0.2, -0.1, 0.0), (0.3, 0.1, 0.4), (0.0, 0.0, 0.8), (0.1, 0, 1e-8)])
def test_integrate_pose_is_the_flow_of_a_constant_twist(twist):
    twist = np.array(twist)
    pose = np.array([1.0, 2.0, 0.3])
    once = integrate_pose(pose, twist, 1.0)
    twice = integrate_pose(integrate_pose(pose, twist, 0.4), twist, 0.6)
    np.testing.assert_allclose(once, twice, atol=1e-12)
    fine = pose
    for _ in range(10000):  # Euler with small steps converges to the exponential
        c, s = math.cos(fine[2]), math.sin(fine[2])
        fine = fine + 1e-4 * np.array([c * twist[0] - s * twist[1], s * twist[0] + c * twist[1], twist[2]])
    np.testing.assert_allclose(once, fine, atol=1e-4)


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_fit_twist_is_the_least_squares_fit_of_the_wheel_equations(n):
    """The closed form through the normal equations is the least-squares twist of `wheel_equations` and its
    largest residual, for wheels whose states no rigid motion explains (slip) too."""
    rng = np.random.default_rng(20 + n)
    for _ in range(50):
        kin = random_wheels(rng, n)
        beta, rates, drive = rng.uniform(-4, 4, n), rng.normal(size=n), rng.normal(size=n)
        M = kin.wheel_equations(beta)
        rhs = np.concatenate([drive - kin.d * rates, np.zeros(n)])
        expected = np.linalg.lstsq(M, rhs, rcond=None)[0]
        twist, slip = kin.fit_twist(beta, rates, drive)
        np.testing.assert_allclose(twist, expected, rtol=1e-9, atol=1e-11)
        assert slip == pytest.approx(float(np.abs(M @ expected - rhs).max()), rel=1e-9, abs=1e-11)
        twist_l, slip_l = kin.fit_twist(list(beta), list(rates), list(drive))  # any sequence of numbers
        np.testing.assert_array_equal(twist_l, twist)
        assert slip_l == slip


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_icr_twists_of_a_batch_are_each_rows_icr_twist(n):
    rng = np.random.default_rng(30 + n)
    kin = random_wheels(rng, n)
    betas = rng.uniform(-4, 4, (20, n))
    betas[0] = steering_for(kin, np.array([0.3, 0.1, 0.4]))  # one with an ICR (residual 0)
    twists, singular = kin.icr_twists(betas)
    for beta, twist, residual in zip(betas, twists, singular[:, 2]):
        one, res = kin.icr_twist(beta)
        np.testing.assert_array_equal(twist, one)
        assert residual == res


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_misalignments_of_a_batch_on_any_wheels(n):
    """Rows steered for their twists are aligned; a row with one wheel turned by 5 mrad is 5 mrad off."""
    rng = np.random.default_rng(40 + n)
    kin = random_wheels(rng, n)
    twists = rng.normal(size=(20, 3))
    betas = np.array([steering_for(kin, twist, rng) for twist in twists])
    off = betas.copy()
    off[:, n - 1] += 0.005
    assert kin.misalignments(betas, twists).max() < 1e-9
    np.testing.assert_allclose(kin.misalignments(off, twists), 0.005, rtol=1e-6)


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_fastest_and_slowest_joint_speed_are_the_extremes_of_joint_speeds(n):
    rng = np.random.default_rng(50 + n)
    kin = random_wheels(rng, n)
    for twist in rng.normal(size=(20, 3)):
        speeds = kin.joint_speeds(twist)
        assert kin.fastest_joint_speed(twist) == pytest.approx(float(np.max(speeds)), rel=1e-15)
        assert kin.slowest_joint_speed(twist) == pytest.approx(float(np.min(speeds)), rel=1e-15)
    assert kin.fastest_joint_speed([-kin.a[0], kin.b[0], 0.0]) == pytest.approx(np.hypot(kin.a[0], kin.b[0]))
    assert kin.slowest_joint_speed([kin.a[0], -kin.b[0], 1.0]) < 1e-15  # about wheel 1's joint


@pytest.mark.parametrize("seed", range(5))
def test_twist_between_carries_a_pose_onto_another_in_unit_time(seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        pose = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-10, 10)])
        turn = rng.choice([0.0, 1e-9, rng.uniform(-0.05, 0.05), rng.uniform(-np.pi, np.pi), np.pi - 1e-9])
        target = np.array([pose[0] + rng.uniform(-1, 1), pose[1] + rng.uniform(-1, 1),
                           pose[2] + turn + 2 * np.pi * rng.integers(-2, 3)])
        twist = twist_between(pose, target)
        assert abs(twist[2]) <= np.pi + 1e-12  # the shorter way round
        moved = integrate_pose(pose, twist, 1.0)
        np.testing.assert_allclose(moved[:2], target[:2], atol=1e-12)
        assert abs(wrap_angle(moved[2] - target[2])) < 1e-12
    np.testing.assert_array_equal(twist_between(pose, pose), np.zeros(3))


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_steering_for_meets_at_the_twists_icr_on_the_nearest_branch(n):
    rng = np.random.default_rng(10 + n)
    for _ in range(20):
        kin = random_wheels(rng, n)
        twist = random_twist(rng)
        near = rng.uniform(-4, 4, n)
        beta = kin.steering_for(twist, near)
        np.testing.assert_allclose(kin.lateral_matrix(beta) @ twist, 0.0, atol=1e-12)  # no wheel slips sideways
        assert np.all(np.abs(beta - near) <= np.pi / 2 + 1e-12)  # each the branch (mod pi) least far

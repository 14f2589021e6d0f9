"""Reference trajectories: analytic derivatives against finite differences, continuity, rest at the ends,
geometry of every path type, clamping outside [0, duration] and the start direction."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swmrctl.config import ConfigError, load_trajectory, read_samples, shipped_trajectories, trajectory_from_dict
from swmrctl.trajectory import Reference, _path, _sample_fit, build_reference

DURATION = 12.0
SAMPLE_START = 1.5  # the CSV's first time: references start at t = 0 regardless

PATHS = {
    "circle": {"type": "circle", "center": [0.5, 1.0], "radius": 1.2, "start_angle_deg": -60, "turns": -1.25},
    "slalom": {
        "type": "slalom", "start": [1.0, -1.0], "heading_deg": 30, "length": 4, "amplitude": 0.5, "periods": 1.5
    },
    "lemniscate": {"type": "lemniscate", "center": [0.3, -0.2], "size": 1.2, "loops": 1.5},
    "line": {"type": "line", "from": [0.0, 0.0], "to": [2.0, 1.0]},
    "waypoints": {"type": "waypoints", "points": [[0, 0], [1, 0.5], [2, 0], [2.5, 1], [2, 2], [1, 2.2], [0, 1.5]]},
    "samples": {"type": "samples", "file": "recorded.csv"},
}
# Points inward/outward may refer to, off each path (the lemniscate and the line pass through their own).
CENTERS = {"lemniscate": [0.3, 1.0], "line": [1.0, 1.5]}
MODES = ["tangent", "inward", "outward", "fixed", "rate"]
PROFILES = ["constant", "smooth"]


def recorded_samples() -> np.ndarray:
    """An elliptic arc with a wobbling heading, written wrapped to (-π, π] as a logger would."""
    t = np.linspace(SAMPLE_START, SAMPLE_START + 10.0, 51)
    phase = 0.45 * (t - SAMPLE_START)
    theta = phase + math.pi / 2 + 0.2 * np.sin(t)
    return np.column_stack([t, 2 * np.cos(phase), np.sin(phase), np.angle(np.exp(1j * theta))])


@pytest.fixture
def samples_dir(tmp_path: Path) -> Path:
    table = recorded_samples()
    lines = ["t,x,y,theta"] + [",".join(f"{v:.17g}" for v in row) for row in table]
    (tmp_path / "recorded.csv").write_text("\n".join(lines) + "\n")
    return tmp_path


def make(path_type: str, mode: str | None, profile: str | None, base_dir: Path, **extra):
    data = {"name": f"{path_type}-{mode}-{profile}", "path": PATHS[path_type], **extra}
    if mode is not None:
        orientation = {"mode": mode, "offset": 0.3}
        if mode == "rate":
            orientation["rate"] = -0.4
        if mode in ("inward", "outward") and path_type in CENTERS:
            orientation["center"] = CENTERS[path_type]
        data["orientation"] = orientation
    if profile is not None:
        data["timing"] = {"duration": DURATION, "profile": profile}
    config = trajectory_from_dict(data, base_dir=base_dir)
    return config, build_reference(config)


CASES = [(p, m, f) for p in PATHS for m in MODES for f in PROFILES]
# samples may keep their own heading (no orientation) and their own times (no timing)
CASES += [("samples", m, None) for m in MODES] + [("samples", None, f) for f in PROFILES + [None]]


def case_id(case):
    return "-".join(str(part) for part in case)


@pytest.fixture(params=CASES, ids=case_id)
def reference(request, samples_dir) -> Reference:
    return make(*request.param, base_dir=samples_dir)[1]


def inner_times(reference: Reference, count: int = 53) -> np.ndarray:
    # Irregular offsets keep the points away from the smooth profile's ramp ends, where z⃛ jumps.
    T = reference.duration
    return np.linspace(0.03 * T, 0.97 * T, count) + 1e-3 * np.sin(np.arange(count))


def test_derivatives_match_finite_differences(reference):
    t, h = inner_times(reference), 1e-5
    z, z_dot, z_ddot = reference.sample(t)
    z_plus, z_dot_plus, _ = reference.sample(t + h)
    z_minus, z_dot_minus, _ = reference.sample(t - h)
    np.testing.assert_allclose(z_dot, (z_plus - z_minus) / (2 * h), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(z_ddot, (z_dot_plus - z_dot_minus) / (2 * h), rtol=1e-5, atol=1e-6)
    assert np.abs(z_ddot).max() > 1e-4 or np.abs(z_dot).max() > 1e-3  # the check was not vacuous


def test_theta_is_continuous(reference):
    t = np.arange(-0.5, reference.duration + 0.5, 1e-3)
    theta = reference.sample(t)[0][:, 2]
    assert np.abs(np.diff(theta)).max() < 0.1
    assert -math.pi < reference.start_pose()[2] <= math.pi


def test_clamped_outside_duration(reference):
    before, after = np.array([-3.0, -1e-6]), np.array([reference.duration + 1e-6, reference.duration + 5])
    z, z_dot, z_ddot = reference.sample(before)
    np.testing.assert_allclose(z, [reference.start_pose()] * 2, atol=1e-12)
    assert not z_dot.any() and not z_ddot.any()
    z, z_dot, z_ddot = reference.sample(after)
    np.testing.assert_allclose(z, [reference.final_pose()] * 2, atol=1e-12)
    assert not z_dot.any() and not z_ddot.any()
    np.testing.assert_allclose(reference.sample(0.0)[0], reference.start_pose(), atol=1e-12)
    np.testing.assert_allclose(reference.sample(reference.duration)[0], reference.final_pose(), atol=1e-9)


def test_start_direction_is_the_departure(reference):
    direction = reference.start_direction()
    assert direction.shape == (3,)
    assert np.linalg.norm(direction) == pytest.approx(1.0)
    z_dot = reference.sample(1e-5)[1]
    np.testing.assert_allclose(direction, z_dot / np.linalg.norm(z_dot), atol=1e-4)


def test_scalar_and_vector_shapes(reference):
    z, z_dot, z_ddot = reference.sample(1.0)
    assert z.shape == z_dot.shape == z_ddot.shape == (3,)
    z, z_dot, z_ddot = reference.sample(np.linspace(0, 1, 7))
    assert z.shape == z_dot.shape == z_ddot.shape == (7, 3)


@pytest.mark.parametrize("path_type", PATHS)
def test_smooth_profile_starts_and_ends_at_rest(path_type, samples_dir):
    _, reference = make(path_type, "tangent", "smooth", samples_dir)
    _, z_dot, z_ddot = reference.sample(np.array([0.0, reference.duration]))
    np.testing.assert_allclose(z_dot, 0.0, atol=1e-12)
    np.testing.assert_allclose(z_ddot, 0.0, atol=1e-12)
    # ... and moves in between, monotonically along the path
    t = np.linspace(0.0, reference.duration, 2001)
    _, constant = make(path_type, "tangent", "constant", samples_dir)
    speed = np.linalg.norm(reference.sample(t)[1][:, :2], axis=1)
    assert speed[1:-1].min() > 0
    # the same path, traversed on another schedule, has the same length
    length = np.linalg.norm(np.diff(reference.sample(t)[0][:, :2], axis=0), axis=1).sum()
    length_constant = np.linalg.norm(np.diff(constant.sample(t)[0][:, :2], axis=0), axis=1).sum()
    assert length == pytest.approx(length_constant, rel=1e-4)


def path_at(path_type, samples_dir, s):
    """Positions at path parameters s, read through the constant profile (s = t/T)."""
    _, reference = make(path_type, "fixed", "constant", samples_dir)
    return reference.sample(np.asarray(s) * reference.duration)[0][:, :2]


def test_circle_geometry(samples_dir):
    s = np.linspace(0, 1, 101)
    p = path_at("circle", samples_dir, s)
    np.testing.assert_allclose(np.linalg.norm(p - [0.5, 1.0], axis=1), 1.2, atol=1e-12)
    angle = np.unwrap(np.arctan2(p[:, 1] - 1.0, p[:, 0] - 0.5))
    np.testing.assert_allclose(angle, math.radians(-60) - 2 * math.pi * 1.25 * s, atol=1e-12)


def test_slalom_geometry(samples_dir):
    s = np.linspace(0, 1, 101)
    p = path_at("slalom", samples_dir, s)
    heading = math.radians(30)
    axis, normal = np.array([math.cos(heading), math.sin(heading)]), np.array([-math.sin(heading), math.cos(heading)])
    np.testing.assert_allclose((p - [1.0, -1.0]) @ axis, 4 * s, atol=1e-12)
    np.testing.assert_allclose((p - [1.0, -1.0]) @ normal, 0.5 * np.sin(2 * math.pi * 1.5 * s), atol=1e-12)


def test_lemniscate_geometry(samples_dir):
    p = path_at("lemniscate", samples_dir, np.linspace(0, 1, 401)) - [0.3, -0.2]
    x, y = p[:, 0], p[:, 1]
    # Bernoulli: (x² + y²)² = a² (x² − y²), half-width a; it starts at its center
    np.testing.assert_allclose((x**2 + y**2) ** 2, 1.2**2 * (x**2 - y**2), atol=1e-12)
    assert np.abs(x).max() == pytest.approx(1.2, abs=1e-4)
    np.testing.assert_allclose(p[0], [0.0, 0.0], atol=1e-12)


def test_line_geometry(samples_dir):
    p = path_at("line", samples_dir, np.linspace(0, 1, 11))
    np.testing.assert_allclose(p[0], [0, 0], atol=1e-12)
    np.testing.assert_allclose(p[-1], [2, 1], atol=1e-12)
    np.testing.assert_allclose(p[:, 1], p[:, 0] / 2, atol=1e-12)


def test_waypoints_are_interpolated(samples_dir):
    points = np.array(PATHS["waypoints"]["points"], dtype=float)
    chord = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    np.testing.assert_allclose(path_at("waypoints", samples_dir, chord / chord[-1]), points, atol=1e-9)


@pytest.mark.parametrize("count", [2, 3, 5])
def test_few_waypoints(count, tmp_path):
    points = [[0, 0], [1, 1], [2, 0], [3, 1], [4, 0]][:count]
    config = trajectory_from_dict(
        {"name": "w", "path": {"type": "waypoints", "points": points}, "timing": {"duration": 5, "profile": "constant"}},
    )
    reference = build_reference(config)
    np.testing.assert_allclose(reference.start_pose()[:2], points[0], atol=1e-12)
    np.testing.assert_allclose(reference.final_pose()[:2], points[-1], atol=1e-9)


@pytest.mark.parametrize(("tolerance", "angle"), [(0.0, 0.0), (0.005, 0.02)])
def test_samples_reproduce_the_file(samples_dir, tolerance, angle):
    """Within the smoothing tolerance, which the reference reports as its deviation (0: interpolated)."""
    table = recorded_samples()
    _, reference = make("samples", None, None, samples_dir, smoothing={"tolerance": tolerance, "angle": angle})
    assert reference.duration == pytest.approx(table[-1, 0] - table[0, 0])
    z = reference.sample(table[:, 0] - SAMPLE_START)[0]
    off = np.linalg.norm(z[:, :2] - table[:, 1:3], axis=1)
    turned = np.abs(np.angle(np.exp(1j * (z[:, 2] - table[:, 3]))))
    assert off.max() <= tolerance + 1e-6 and turned.max() <= angle + 1e-6
    assert reference.deviation["position_m"] == pytest.approx(off.max(), abs=1e-6)
    assert reference.deviation["heading_rad"] == pytest.approx(turned.max(), abs=1e-6)
    assert np.linalg.norm(reference.start_pose()[:2] - table[0, 1:3]) <= tolerance + 1e-6
    # re-timed by a profile: same places, at other times
    _, smooth = make("samples", None, "smooth", samples_dir, smoothing={"tolerance": tolerance, "angle": angle})
    np.testing.assert_allclose(smooth.start_pose(), reference.start_pose(), atol=1e-6)
    np.testing.assert_allclose(smooth.final_pose(), reference.final_pose(), atol=1e-6)
    assert smooth.duration == DURATION


def test_samples_starting_at_rest_depart_along_their_motion(tmp_path):
    rows = ["t,x,y,theta", "0,1,1,0", "1,1,1,0", "2,1,1,0"] + [f"{t},{1 + 0.5 * (t - 2)},1,0" for t in range(3, 9)]
    (tmp_path / "rest.csv").write_text("\n".join(rows) + "\n")
    config = trajectory_from_dict({"name": "r", "path": {"type": "samples", "file": "rest.csv"}}, base_dir=tmp_path)
    np.testing.assert_allclose(build_reference(config).start_direction(), [1, 0, 0], atol=0.05)


@pytest.mark.parametrize("path_type", PATHS)
def test_tangent_heading_follows_the_velocity(path_type, samples_dir):
    _, reference = make(path_type, "tangent", "smooth", samples_dir)
    z, z_dot, _ = reference.sample(inner_times(reference))
    direction = np.arctan2(z_dot[:, 1], z_dot[:, 0]) + 0.3
    np.testing.assert_allclose(np.angle(np.exp(1j * (z[:, 2] - direction))), 0.0, atol=1e-9)


@pytest.mark.parametrize("path_type", PATHS)
@pytest.mark.parametrize("mode", ["inward", "outward"])
def test_inward_and_outward_point_at_the_center(path_type, mode, samples_dir):
    config, reference = make(path_type, mode, "smooth", samples_dir)
    z = reference.sample(inner_times(reference))[0]
    if config.orientation.center is not None:
        center = np.array(config.orientation.center)
    elif path_type == "circle":
        center = np.array(PATHS["circle"]["center"])
    else:  # the centroid of the path
        center = path_at(path_type, samples_dir, np.linspace(0, 1, 20001)).mean(axis=0)
    toward = center - z[:, :2] if mode == "inward" else z[:, :2] - center
    expected = np.arctan2(toward[:, 1], toward[:, 0]) + 0.3
    np.testing.assert_allclose(np.angle(np.exp(1j * (z[:, 2] - expected))), 0.0, atol=1e-6)


def test_fixed_and_rate_headings(samples_dir):
    _, fixed = make("line", "fixed", "smooth", samples_dir)
    t = np.linspace(0, DURATION, 101)
    np.testing.assert_allclose(fixed.sample(t)[0][:, 2], 0.3)
    _, rate = make("circle", "rate", "constant", samples_dir)
    np.testing.assert_allclose(rate.sample(t)[0][:, 2], 0.3 - 0.4 * t, atol=1e-12)
    assert rate.final_pose()[2] == pytest.approx(0.3 - 0.4 * DURATION)
    beyond_pi = trajectory_from_dict(
        {"name": "l", "path": PATHS["line"], "orientation": {"mode": "fixed", "offset": 4.0}, "timing": {"duration": 5}}
    )
    assert build_reference(beyond_pi).start_pose()[2] == pytest.approx(4.0 - 2 * math.pi)



def test_heading_starts_wrapped_and_stays_unwrapped(tmp_path):
    config = trajectory_from_dict(
        {
            "name": "many-turns",
            "path": {"type": "circle", "radius": 1, "turns": 3},
            "orientation": {"mode": "tangent", "offset": 7.0},
            "timing": {"duration": 30},
        }
    )
    reference = build_reference(config)
    assert reference.start_pose()[2] == pytest.approx(7.0 - 2 * math.pi + math.pi / 2)
    assert reference.final_pose()[2] - reference.start_pose()[2] == pytest.approx(6 * math.pi)


def test_samples_heading_starts_wrapped(tmp_path):
    rows = ["t,x,y,theta"] + [f"{t},{t},0,{3.5 + 0.1 * t}" for t in range(6)]
    (tmp_path / "unwrapped.csv").write_text("\n".join(rows) + "\n")
    config = trajectory_from_dict(
        {"name": "u", "path": {"type": "samples", "file": "unwrapped.csv"}}, base_dir=tmp_path
    )
    reference = build_reference(config)
    assert reference.start_pose()[2] == pytest.approx(3.5 - 2 * math.pi)
    assert reference.final_pose()[2] == pytest.approx(4.0 - 2 * math.pi)


@pytest.mark.parametrize("path_type", PATHS)
def test_path_derivatives_up_to_third_order(path_type, samples_dir):
    # p‴ enters only θ″ of the tangent heading, where for some paths it cancels: check it directly.
    config = trajectory_from_dict(
        {"name": "p", "path": PATHS[path_type], "timing": {"duration": 1}}, base_dir=samples_dir
    )
    samples = _sample_fit(config, read_samples(config), False) if path_type == "samples" else None
    path, h = _path(config, samples), 1e-5
    s = np.linspace(0.02, 0.98, 41) + 1e-3 * np.sin(np.arange(41))
    here, plus, minus = path(s), path(s + h), path(s - h)
    scale = np.abs(here[1]).max()
    for k in range(3):
        finite_difference = (plus[k] - minus[k]) / (2 * h)
        np.testing.assert_allclose(here[k + 1], finite_difference, rtol=1e-5, atol=1e-7 * scale ** (k + 1))


def test_smooth_timing_reaches_the_end_exactly():
    config = trajectory_from_dict(
        {"name": "l", "path": {"type": "line", "from": [0, 0], "to": [3, 0]}, "timing": {"duration": 6, "ramp": 3}}
    )
    reference = build_reference(config)
    t = np.linspace(0, 6, 601)
    x = reference.sample(t)[0][:, 0]
    assert x[-1] == 3.0 and x[0] == 0.0
    assert np.all(np.diff(x) > 0)
    assert x[300] == pytest.approx(1.5)  # symmetric profile: halfway at half time


def test_inward_through_the_center_is_rejected():
    config = trajectory_from_dict(
        {
            "name": "eight",
            "path": {"type": "lemniscate", "size": 1},
            "orientation": {"mode": "inward"},
            "timing": {"duration": 20},
        },
        source="eight.yaml",
    )
    with pytest.raises(ConfigError, match="orientation.center") as caught:
        build_reference(config)
    assert caught.value.file == "eight.yaml" and caught.value.key == "orientation.center"


def test_tangent_of_a_path_that_halts_is_rejected():
    # out and back along x: the spline stops at s = 0.5 to turn round, where the tangent is undefined
    config = trajectory_from_dict(
        {"name": "cusp", "path": {"type": "waypoints", "points": [[0, 0], [1, 0], [0, 0]]}, "timing": {"duration": 5}}
    )
    with pytest.raises(ConfigError, match="s = 0.500") as caught:
        build_reference(config)
    assert caught.value.key == "orientation.mode"
    fixed = trajectory_from_dict({**config.model_dump(by_alias=True, exclude_none=True), "orientation": {"mode": "fixed"}})
    assert build_reference(fixed).final_pose()[:2] == pytest.approx([0, 0], abs=1e-9)


@pytest.mark.parametrize("name", shipped_trajectories())
def test_shipped_trajectories_build(name):
    reference = build_reference(load_trajectory(name))
    assert reference.name == name
    t = np.linspace(0, reference.duration, 2001)
    z, z_dot, _ = reference.sample(t)
    assert np.isfinite(z).all() and np.isfinite(z_dot).all()
    np.testing.assert_allclose(z_dot[[0, -1]], 0.0, atol=1e-12)


@pytest.mark.parametrize("name", ["circle-tangent", "circle-inward", "slalom", "quick-slalom", "lemniscate", "line"])
def test_tabulated_reference_matches_the_analytic_one(name):
    from swmrctl.config import load_trajectory
    from swmrctl.reference_table import TabulatedReference
    from swmrctl.trajectory import build_reference

    exact = build_reference(load_trajectory(name))
    table = TabulatedReference(exact)
    t = np.linspace(-1.0, exact.duration + 1.0, 7919)
    for got, want, tol in zip(table.sample(t), exact.sample(t), (1e-12, 1e-10, 1e-8)):
        np.testing.assert_allclose(got, want, rtol=0, atol=tol)
    np.testing.assert_allclose(table.sample(2.5)[0], exact.sample(2.5)[0], atol=1e-12)
    np.testing.assert_array_equal(table.final_pose(), exact.final_pose())
    np.testing.assert_array_equal(table.start_direction(), exact.start_direction())


@pytest.mark.parametrize("name", ["quick-slalom", "lemniscate", "line"])
def test_node_data_evaluates_to_the_sampled_table(name):
    """The control loop's path (node_data + the symbolic Hermite polynomial) gives what sample gives."""
    import casadi as ca

    from swmrctl.config import load_trajectory
    from swmrctl.state_trajectory import hermite_pose
    from swmrctl.reference_table import TabulatedReference
    from swmrctl.trajectory import build_reference

    table = TabulatedReference(build_reference(load_trajectory(name)))
    x, c, r = ca.SX.sym("x"), ca.SX.sym("c", 18), ca.SX.sym("r")
    fn = ca.Function("pose", [x, c, r], list(hermite_pose(x, c, r)))
    t = np.concatenate([[-0.5, 0.0], np.linspace(0.0, table.duration, 401)[1:-1], [table.duration, table.duration + 0.3]])
    xs, coefficients, rates = table.node_data(t)
    coefficients = coefficients.reshape(t.size, 18)
    want = table.sample(t)
    for i in range(t.size):
        got = [np.asarray(v).ravel() for v in fn(xs[i], coefficients[i], rates[i])]
        for g, w, tol in zip(got, want, (1e-12, 1e-10, 1e-8)):  # rounding, scaled by 1/h per derivative
            np.testing.assert_allclose(g, w[i], rtol=0, atol=tol)

"""References as users have them: the feasibility check (`swmrctl check`, and at the start of `track`), the fastest
timing (`timing: {profile: fastest}`), samples CSVs from planners and recordings, and the verdict of the summary."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from conftest import invoke, write_file, write_yaml
from path_files import FILES, rest_to_rest
from swmrctl.config import load_robot, load_trajectory, trajectory_from_dict
from swmrctl.feasibility import branch_signs, check, reduced_state_function, wheel_series
from swmrctl.reference_check import fastest_duration
from swmrctl.kinematics import WheelKinematics
from swmrctl.trajectory import build_reference

ROBOTS = ["mpo700", "tri3", "duo2"]


def lemniscate(duration: float = 20.0, **orientation) -> dict:
    return {"name": "eight", "path": {"type": "lemniscate", "size": 1.0},
            "orientation": {"mode": "tangent", "offset": 0.2, **orientation}, "timing": {"duration": duration}}


def with_timing(name: str, **timing) -> dict:
    data = yaml.safe_load(open(load_trajectory(name).source))
    data["timing"] = timing
    return data


# ------------------------------------------------------------------------------- the wheels along the path


@pytest.mark.parametrize("robot_name", ROBOTS + ["swerve3"])
def test_wheel_quantities_match_finite_differences_of_the_kinematics(robot_name):
    """The symbolic wheel quantities against the numeric kinematics and finite differences in time: each wheel's
    steering angle from its joint's velocity (steering_for), its rate and its drive velocity's rate by central
    differences."""
    robot = load_robot(robot_name)
    turning = {"mode": "rate", "rate": 0.05} if robot_name == "tri3" else {}  # the heading turning, or the tangent
    reference = build_reference(trajectory_from_dict(lemniscate(**turning)))
    signs = branch_signs(robot, reference)
    t, h = np.linspace(2.0, 18.0, 37), 1e-4
    series = {k: wheel_series(robot, reference, signs, t + k * h) for k in (-1, 0, 1)}
    kinematics = WheelKinematics(robot.positions, robot.caster_offset)

    def numeric(times):
        """β_i, v_iS and v_iW - d ω_i of every wheel from the kinematics alone."""
        z, z_dot, _ = reference.sample(times)
        out = []
        for pose, rate in zip(z, z_dot):
            c, s = math.cos(pose[2]), math.sin(pose[2])
            twist = np.array([c * rate[0] + s * rate[1], -s * rate[0] + c * rate[1], rate[2]])
            joint = kinematics.joint_velocities(twist)
            beta = np.arctan2(signs * joint[:, 1], signs * joint[:, 0])
            drive, speed = kinematics.drive_velocities(twist, beta)
            out.append((beta, speed, drive))
        return [np.array(v) for v in zip(*out)]

    beta_minus, _, _ = numeric(t - h)
    beta_plus, _, _ = numeric(t + h)
    beta, speed, drive_without_steering = numeric(t)
    steer_rate = np.angle(np.exp(1j * (beta_plus - beta_minus))) / (2 * h)
    here = series[0]
    np.testing.assert_allclose(here.joint_speed, np.abs(speed), atol=1e-9)
    np.testing.assert_allclose(here.steer_velocity, steer_rate, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(here.drive_velocity, drive_without_steering + robot.caster_offset * steer_rate,
                               rtol=1e-5, atol=1e-6)
    acceleration = (series[1].drive_velocity - series[-1].drive_velocity) / (2 * h)
    np.testing.assert_allclose(here.drive_acceleration, acceleration, rtol=1e-4, atol=1e-5)
    assert np.abs(here.steer_velocity).max() > 0.05 and np.abs(here.drive_acceleration).max() > 0.01  # not vacuous


def test_the_reduced_state_reproduces_the_pose_rates():
    """χ from (z, ż) is the state whose model (5) pose rates are ż."""
    import casadi as ca

    from swmrctl.model import SwmrModel

    robot = load_robot("mpo700")
    model = SwmrModel(WheelKinematics(robot.positions, robot.caster_offset))
    state = reduced_state_function(model)
    rng = np.random.default_rng(3)
    for _ in range(20):
        z, z_dot = rng.normal(size=3), rng.normal(size=3)
        chi = state(z, z_dot, np.ones(model.n))
        np.testing.assert_allclose(np.array(model.dynamics(chi, ca.DM.zeros(3))[:3]).ravel(), z_dot, atol=1e-12)


# -------------------------------------------------------------------------------------------- swmrctl check


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_check_finds_circle_fast_infeasible_with_the_wheel_and_the_fastest_duration(robot_name, tmp_path):
    out = tmp_path / "check.json"
    result = invoke("check", "--robot", robot_name, "--trajectory", "circle-fast", "--json", str(out))
    assert result.exit_code == 1, result.output
    found = json.loads(out.read_text())
    assert set(found) >= {"feasible", "duration_s", "worst", "fastest_duration_s", "near_singular"}
    assert not found["feasible"] and found["fastest_duration_s"] > found["duration_s"] == 8.0
    worst = found["worst"]
    assert set(worst) >= {"wheel", "quantity", "t", "value", "limit"} and 1 <= worst["wheel"] <= 4
    assert abs(worst["value"]) > abs(worst["limit"])
    assert f"wheel {worst['wheel']}" in result.output and f"{found['fastest_duration_s']:.2f} s" in result.output
    # the fastest duration is the boundary: the same profile just beyond it is feasible, just within it is not
    robot = load_robot(robot_name)
    for factor, feasible in ((1.001, True), (0.99, False)):
        duration = found["fastest_duration_s"] * factor
        data = with_timing("circle-fast", duration=duration, profile="smooth", ramp=duration / 8 * 2)
        data["timing"]["ramp"] = 2.0 * duration / 8.0  # circle-fast's ramp is 2 s of 8: the same shape
        assert check(robot, build_reference(trajectory_from_dict(data))).feasible is feasible


def test_check_finds_a_waypoint_path_in_3_s_infeasible(tmp_path):
    path = write_yaml(tmp_path, "w.yaml", {"name": "w", "path": {"type": "waypoints",
                      "points": [[0, 0], [1, 0.5], [2, 0], [2.5, 1]]}, "timing": {"duration": 3}})
    result = invoke("check", "--trajectory", str(path), "--json", str(tmp_path / "c.json"))
    assert result.exit_code == 1, result.output
    found = json.loads((tmp_path / "c.json").read_text())
    assert found["fastest_duration_s"] > 3 and "beyond its limit" in result.output
    config = load_trajectory(path)
    assert fastest_duration(load_robot("mpo700"), config) == pytest.approx(found["fastest_duration_s"])


def test_check_passes_a_feasible_reference_and_refuses_bad_input(tmp_path):
    result = invoke("check", "--robot", "tri3", "--trajectory", "lemniscate")
    assert result.exit_code == 0 and "feasible" in result.output, result.output
    result = invoke("check", "--trajectory", "lemniscate", "--margin", "0.7")
    assert result.exit_code == 2 and "--margin" in result.output
    result = invoke("check", "--trajectory", str(write_file(tmp_path, "t.yaml", "name: t\npath: {type: spiral}\n")))
    assert result.exit_code == 2 and "path.type" in result.output and "Traceback" not in result.output


def test_check_finds_where_the_reference_passes_near_a_singularity():
    """duo2 facing the centre of a circle as wide as its wheel 1 is ahead of it: the base turns about wheel 1's
    joint, which never moves (the ICR on its steering axis: its steering is undefined)."""
    robot = load_robot("duo2")
    ahead = float(robot.positions[0][0])
    data = {"name": "about-joint", "path": {"type": "circle", "radius": ahead}, "orientation": {"mode": "inward"},
            "timing": {"duration": 30}}
    found = check(robot, build_reference(trajectory_from_dict(data)))
    assert found.near_singular, found
    near = found.near_singular[0]
    assert near["wheel"] == 1 and near["duration_s"] > 25 and near["min_joint_speed"] < 1e-9 and near["icr_on_joint"]
    assert "slower than sign_epsilon" in found.describe()


SHIPPED = ["circle-fast", "circle-inward", "circle-tangent", "lemniscate", "line", "quick-slalom", "slalom"]


@pytest.mark.parametrize("robot_name", ["mpo700", "duo2"])
def test_the_check_in_chunks_finds_what_it_finds_on_the_whole_grid(robot_name, monkeypatch):
    """check evaluates its grid CHECK_CHUNK points at a time: the worst point, the peaks and the near-singular
    intervals (a slow joint's interval across a chunk's border included) are those of the whole grid at once."""
    from swmrctl import feasibility

    robot = load_robot(robot_name)
    a, b = map(float, robot.positions[0])  # wheel 1's joint kept on the circle's centre: the base turns about it
    configs = [load_trajectory(name) for name in SHIPPED] + [trajectory_from_dict(
        {"name": "about-joint", "path": {"type": "circle", "radius": math.hypot(a, b)},
         "orientation": {"mode": "inward", "offset": -math.atan2(b, a)}, "timing": {"duration": 30}})]
    seen_near = 0
    for config in configs:
        reference = build_reference(config, robot)
        found = {}
        for chunk in (10**9, 1000, 777):  # the whole grid at once; (2001 points:) the last chunk one point
            monkeypatch.setattr(feasibility, "CHECK_CHUNK", chunk)
            found[chunk] = json.dumps(check(robot, reference, start_steering=config.start_steering).as_json())
        assert len(set(found.values())) == 1, (config.name, found)
        seen_near += bool(json.loads(found[10**9])["near_singular"])
    assert seen_near  # intervals were merged across borders, not only absent


def test_the_checks_memory_does_not_grow_with_the_references_duration(tmp_path):
    """The check of an hour's reference allocates no more at its peak than that of a minute's, within 2 MB: its
    grid (100 001 points, 36 ms apart) is evaluated a chunk at a time (it took 60 MB more at once)."""
    import tracemalloc

    robot = load_robot("mpo700")
    peaks = {}
    for minutes in (1, 60):
        data = {"name": "circle", "path": {"type": "circle", "center": [0.0, 1.0], "radius": 1.0,
                                           "start_angle_deg": -90, "turns": 2 * minutes},
                "orientation": {"mode": "tangent"}, "timing": {"duration": 60 * minutes, "profile": "smooth",
                                                                "ramp": 3.0}}
        reference = build_reference(trajectory_from_dict(data), robot)
        check(robot, reference)  # compiled and cached before it is measured
        tracemalloc.start()
        try:
            found = check(robot, reference)
            peaks[minutes] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert found.feasible
    assert peaks[60] - peaks[1] < 2e6, peaks


def test_track_warns_of_an_infeasible_reference_and_strict_refuses_it(tmp_path):
    result = invoke("track", "--trajectory", "circle-fast", "--strict", "-q", "--out", str(tmp_path / "run"))
    assert result.exit_code == 2 and "--strict" in result.output and "wheel" in result.output, result.output
    assert not (tmp_path / "run").exists()


# -------------------------------------------------------------------------------------- the fastest timing


def bisected_duration(robot, data: dict, low: float = 0.5, high: float = 200.0) -> float:
    """The shortest feasible duration of the smooth profile (its default ramp) by bisection on `duration` with
    the check: what a user would do by hand."""
    def feasible(duration: float) -> bool:
        timing = {"duration": duration, "profile": "smooth"}
        return check(robot, build_reference(trajectory_from_dict({**data, "timing": timing}))).feasible

    assert feasible(high) and not feasible(low)
    while high - low > 0.01 * low:
        middle = 0.5 * (low + high)
        low, high = (low, middle) if feasible(middle) else (middle, high)
    return high


@pytest.mark.parametrize("name", ["quick-slalom", "slalom", "circle-tangent", "circle-inward", "lemniscate", "line",
                                  "circle-fast"])
def test_fastest_is_no_slower_than_the_fastest_smooth_timing(name):
    robot = load_robot("mpo700")
    data = with_timing(name, profile="fastest")
    fastest = build_reference(trajectory_from_dict(data), robot)
    found = check(robot, fastest)
    assert found.feasible and max(found.peak.values()) >= 0.9, found.peak
    smooth = bisected_duration(robot, {k: v for k, v in data.items() if k != "timing"})
    assert fastest.duration <= smooth, (fastest.duration, smooth)
    # starts and ends at rest, and s̈ continuous (C²): no jump between neighbouring 1 ms samples
    t = np.arange(0.0, fastest.duration, 1e-3)
    s, s_dot, s_ddot = fastest.path_timing(t)
    assert s[0] == 0 and s_dot[0] == 0 and fastest.path_timing(np.array([fastest.duration]))[0][0] == pytest.approx(1)
    assert np.all(np.diff(s) >= -1e-12)
    assert np.abs(np.diff(s_ddot)).max() < 0.02 * np.abs(s_ddot).max()


def test_fastest_needs_a_robot_and_a_profile_without_duration():
    data = with_timing("line", profile="fastest")
    with pytest.raises(Exception, match="needs the robot"):
        build_reference(trajectory_from_dict(data))
    with pytest.raises(Exception, match="duration"):
        trajectory_from_dict(with_timing("line", profile="fastest", duration=5))
    with pytest.raises(Exception, match="margin"):
        trajectory_from_dict(with_timing("line", profile="smooth", duration=5, margin=0.1))


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_track_on_the_fastest_timing_reaches_a_limit_without_violations(robot_name, tmp_path):
    path = write_yaml(tmp_path, "fast.yaml", {"name": "fast", "timing": {"profile": "fastest"},
                                              "path": {"type": "slalom", "length": 2.0, "amplitude": 0.3, "periods": 1}})
    result = invoke("track", "--robot", robot_name, "--trajectory", str(path), "-q", "--out", str(tmp_path / "run"))
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    bounds, limits = summary["bounds"], summary["limits"]
    assert bounds["violations"] == 0 and summary["singularity"]["steering_flips"] == 0
    shares = [bounds[f"{key}_max_abs"] / max(map(abs, limits[key]))
              for key in ("drive_velocity", "steer_velocity", "drive_acceleration")]
    assert max(shares) >= 0.9, shares
    assert summary["reference"]["feasible"]


# ------------------------------------------------------------------------- samples from planners and recordings


def run(tmp_path, robot: str, trajectory) -> tuple[int, dict, str]:
    out = tmp_path / f"run-{robot}"
    result = invoke("track", "--robot", robot, "--trajectory", str(trajectory), "-q", "--out", str(out))
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return result.exit_code, summary, result.output


def assert_followed(code: int, summary: dict, output: str) -> None:
    assert code == 0, output
    assert summary["singularity"]["steering_flips"] == 0 and summary["bounds"]["violations"] == 0, summary
    assert summary["singularity"]["min_joint_speed"] > 0 and summary["slip_max"] < 1e-3


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("kind", list(FILES))
def test_paths_from_planners_and_recordings_are_followed(kind, robot, tmp_path):
    trajectory = FILES[kind](tmp_path)
    code, summary, output = run(tmp_path, robot, trajectory)
    assert_followed(code, summary, output)
    deviation = summary["reference"]["deviation"]
    tolerance = (yaml.safe_load(trajectory.read_text()).get("smoothing") or {}).get("tolerance", 0.005)
    assert 0 < deviation["position_m"] <= tolerance + 1e-9


def write_arc(folder) -> None:
    """The resting-start arc: 201 rows at 10 Hz of 1.2 m of arc, s = (1 - cos(πt/20))/2, six decimals."""
    t = np.arange(201) * 0.1
    s = rest_to_rest(t, 20.0)
    rows = np.column_stack([t, 1.2 * np.sin(1.5 * s), 1.2 * (1 - np.cos(1.5 * s)), 0.3 * s])
    write_file(folder, "arc.csv", "t,x,y,theta\n" + "".join(",".join(f"{v:.6f}" for v in r) + "\n" for r in rows))


def test_a_resting_start_leaves_along_the_path_whatever_the_timing(tmp_path):
    write_arc(tmp_path)
    path = write_yaml(tmp_path, "arc.yaml", {"name": "arc", "path": {"type": "samples", "file": "arc.csv"},
                                             "orientation": {"mode": "fixed"},
                                             "timing": {"duration": 20, "profile": "smooth", "ramp": 3}})
    reference = build_reference(load_trajectory(path))
    np.testing.assert_allclose(reference.start_direction(), [1, 0, 0], atol=0.05)  # it left at 0.974 rad
    code, summary, output = run(tmp_path, "mpo700", path)
    assert_followed(code, summary, output)
    # own times too: the path leaves along +x
    own = write_yaml(tmp_path, "own.yaml", {"name": "own", "path": {"type": "samples", "file": "arc.csv"}})
    direction = build_reference(load_trajectory(own)).start_direction()
    assert abs(math.atan2(direction[1], direction[0])) < 0.05


CSV_ROWS = "".join(f"{0.5 * k:g},{0.1 * k:g},{0.02 * k:g},0.1\n" for k in range(21))


@pytest.mark.parametrize("header", ["t,x,y,theta", "time,x,y,yaw", " Time , X , Y , Yaw "])
def test_samples_headers_time_and_yaw(tmp_path, header):
    write_file(tmp_path, "p.csv", header + "\n" + CSV_ROWS)
    config = trajectory_from_dict({"name": "p", "path": {"type": "samples", "file": "p.csv"}}, base_dir=tmp_path)
    reference = build_reference(config)
    assert reference.duration == pytest.approx(10.0) and reference.final_pose()[2] == pytest.approx(0.1, abs=1e-3)


def test_samples_without_theta_or_times(tmp_path):
    write_file(tmp_path, "txy.csv", "t,x,y\n" + "".join(",".join(r.split(",")[:3]) + "\n" for r in CSV_ROWS.split()))
    write_file(tmp_path, "xy.csv", "x,y\n" + "".join(",".join(r.split(",")[1:3]) + "\n" for r in CSV_ROWS.split()))
    tangent = build_reference(trajectory_from_dict({"name": "a", "path": {"type": "samples", "file": "txy.csv"}},
                                                   base_dir=tmp_path))
    assert tangent.start_pose()[2] == pytest.approx(math.atan2(0.02, 0.1), abs=1e-3)  # the default heading: tangent
    geometric = {"name": "b", "path": {"type": "samples", "file": "xy.csv"}}
    with pytest.raises(Exception, match="timing") as caught:
        build_reference(trajectory_from_dict(geometric, base_dir=tmp_path))
    assert caught.value.key == "timing"
    fastest = build_reference(trajectory_from_dict({**geometric, "timing": {"profile": "fastest"}}, base_dir=tmp_path),
                              load_robot("duo2"))
    assert np.linalg.norm(fastest.final_pose()[:2] - [2.0, 0.4]) <= 0.005 + 1e-9  # within the smoothing tolerance


def test_a_samples_csv_with_a_byte_order_mark_is_read(tmp_path):
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + ("t,x,y,theta\n" + CSV_ROWS).encode())
    config = trajectory_from_dict({"name": "b", "path": {"type": "samples", "file": "bom.csv"}}, base_dir=tmp_path)
    assert build_reference(config).duration == pytest.approx(10.0)


def test_a_samples_csv_with_a_huge_field_exits_2(tmp_path):
    write_file(tmp_path, "huge.csv", "t,x,y,theta\n0,0,0,0\n" + "1," + "1" * 140_000 + ",0,0\n2,2,0,0\n3,3,0,0\n")
    path = write_yaml(tmp_path, "h.yaml", {"name": "h", "path": {"type": "samples", "file": "huge.csv"}})
    for command in ("track", "check"):
        result = invoke(command, "--trajectory", str(path), *(["-q", "--out", str(tmp_path / "run")]
                                                              if command == "track" else []))
        assert result.exit_code == 2, result.output
        assert "huge.csv" in result.output and "(line 3)" in result.output and "Traceback" not in result.output


# ------------------------------------------------------------------------------------------------ the verdict


def test_track_distance_fails_a_run_that_drifted_and_the_table_says_infeasible(tmp_path):
    robot = yaml.safe_load(open(load_robot("mpo700").source))
    robot.setdefault("control", {})["track_distance"] = 0.05
    robot_path = write_yaml(tmp_path, "robot.yaml", robot)
    result = invoke("track", "--robot", str(robot_path), "--trajectory", "circle-fast", "--out", str(tmp_path / "r"))
    assert result.exit_code == 1, result.output
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert any("control.track_distance" in why for why in summary["result"]["reasons"])
    assert not summary["reference"]["feasible"] and summary["reference"]["fastest_duration_s"] > 8
    assert summary["singularity"]["near"] is (summary["singularity"]["min_joint_speed"] < 0.01
                                               or summary["slack_steps"] > 0)
    text = " ".join(result.output.split())
    assert "INFEASIBLE" in text and "no singularity" not in text
    assert "warning:" in text and "feasible in" in text  # the check before the run


def test_retimed_to_the_fastest_duration_is_on_the_boundary():
    from swmrctl.reference_check import retimed

    robot, config = load_robot("tri3"), load_trajectory("lemniscate")
    fastest = fastest_duration(robot, config)
    assert check(robot, build_reference(retimed(config, 1.01 * fastest))).feasible
    assert not check(robot, build_reference(retimed(config, 0.97 * fastest))).feasible

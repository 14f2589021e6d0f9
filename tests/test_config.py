"""Robot and trajectory files: every shipped one loads; every malformed one is rejected with a message that
names the file, the key and the line."""

from __future__ import annotations

import math

import pytest

from swmrctl.config import (
    ConfigError,
    ControlConfig,
    LinePath,
    RobotConfig,
    SamplesPath,
    load_robot,
    load_trajectory,
    read_samples,
    robot_from_dict,
    shipped_robots,
    shipped_trajectories,
    trajectory_from_dict,
)
from swmrctl.trajectory import build_reference

from conftest import edited, write_file

# Line numbers below refer to these texts.
ROBOT = """\
name: testbot
wheels:
  - {x: 0.24, y: -0.19}
  - {x: 0.24, y: 0.19}
  - {x: -0.24, y: 0.19}
  - {x: -0.24, y: -0.19}
caster_offset: 0.045
wheel_radius: 0.09
limits:
  drive_velocity: 0.9
  drive_acceleration: 0.5
  steer_velocity: 2.0
control:
  rate_hz: 75
  kp: [4.0, 4.0, 2.0]
nmpc:
  horizon: 5
  dt: 0.1
  w_state: 1.0
  w_input: 1.0
"""

TRAJECTORY = """\
name: test-circle
path:
  type: circle
  center: [0.0, 1.0]
  radius: 1.0
  start_angle_deg: -90
  turns: 1.0
orientation:
  mode: tangent
  offset: 0.0
timing:
  duration: 25.0
  profile: smooth
  ramp: 3.0
"""

SAMPLES_TRAJECTORY = """\
name: test-samples
path:
  type: samples
  file: recorded.csv
"""

GOOD_CSV = "t,x,y,theta\n0,0,0,0\n1,1,0,0.1\n2,2,0.5,0.2\n3,3,1,0.3\n"


# Lines 21-30 when appended to ROBOT.
HARDWARE = """\
hardware:
  wheels:
    - drive: {joint: d1}
      steer: {joint: s1}
    - drive: {joint: d2}
      steer: {joint: s2}
    - drive: {joint: d3}
      steer: {joint: s3}
    - drive: {joint: d4}
      steer: {joint: s4}
"""


# ------------------------------------------------------------------------------------ shipped files


@pytest.mark.parametrize("name", shipped_robots())
def test_shipped_robot_loads(name):
    robot = load_robot(name)
    assert robot.n >= 2
    assert len(robot.nmpc.w_state) == robot.n + 5
    assert robot.positions.shape == (robot.n, 2)


@pytest.mark.parametrize("name", shipped_trajectories())
def test_shipped_trajectory_loads(name):
    trajectory = load_trajectory(name)
    assert trajectory.name == name
    assert trajectory.orientation is not None and trajectory.timing is not None


def test_shipped_lists_are_complete():
    assert {"mpo700", "tri3", "duo2"} <= set(shipped_robots())
    assert {"quick-slalom", "slalom", "circle-tangent", "circle-inward", "lemniscate", "line"} <= set(
        shipped_trajectories()
    )


def test_mpo700_is_table_one():
    robot = load_robot("mpo700.yaml")
    assert robot.positions.tolist() == [[0.24, -0.19], [0.24, 0.19], [-0.24, 0.19], [-0.24, -0.19]]
    assert robot.caster_offset == 0.045 and robot.wheel_radius == 0.09
    assert robot.limits.drive_velocity == (-0.9, 0.9)
    assert robot.limits.drive_acceleration == (-0.5, 0.5)
    assert robot.limits.steer_velocity == (-2.0, 2.0)
    control = robot.control
    assert (control.rate_hz, control.a_init, control.k_stop) == (75.0, 0.1, 1.0)
    assert control.kp == (4.0, 4.0, 2.0) and control.kd == (2.0, 2.0, 1.0)
    nmpc = robot.nmpc
    assert (nmpc.horizon, nmpc.dt) == (5, 0.1)
    assert nmpc.w_state == (1.0,) * 9 and nmpc.w_input == (1.0,) * 3
    assert robot.source.endswith("mpo700.yaml")


def test_tri3_wheels_on_circle():
    robot = load_robot("tri3")
    angles = [math.degrees(math.atan2(y, x)) % 360 for x, y in robot.positions]
    assert angles == pytest.approx([0, 120, 240], abs=1e-6)
    assert [math.hypot(x, y) for x, y in robot.positions] == pytest.approx([0.3] * 3, abs=1e-9)


# ----------------------------------------------------------------------------- defaults and parsing


def test_robot_defaults_and_limit_pairs():
    robot = robot_from_dict(
        {
            "name": "r",
            "wheels": [{"x": 0.3, "y": 0}, {"x": -0.3, "y": 0}],
            "caster_offset": 0,
            "wheel_radius": 0.1,
            "limits": {"drive_velocity": [-0.5, 1.0], "drive_acceleration": 1, "steer_velocity": 3},
            "nmpc": {"w_state": [1, 2, 3, 4, 5, 6, 7], "w_input": 2},
        }
    )
    assert isinstance(robot, RobotConfig)
    assert robot.limits.drive_velocity == (-0.5, 1.0)
    assert robot.limits.drive_acceleration == (-1.0, 1.0)
    assert robot.nmpc.w_state == (1, 2, 3, 4, 5, 6, 7)
    assert robot.nmpc.w_input == (2.0, 2.0, 2.0)
    assert robot.control == ControlConfig() and robot.control.rate_hz == 75.0
    assert robot.nmpc.slack_penalty == 1000.0 and robot.nmpc.bound_margin == 0.02
    assert robot.hardware is None and robot.source == "<dict>"


def test_hardware_section_defaults(tmp_path):
    robot = load_robot(write_file(tmp_path, "hw.yaml", ROBOT + HARDWARE))
    hw = robot.hardware
    assert [w.drive.joint for w in hw.wheels] == ["d1", "d2", "d3", "d4"]
    assert [w.steer.joint for w in hw.wheels] == ["s1", "s2", "s3", "s4"]
    assert {(w.drive.sign, w.steer.sign, w.steer.offset) for w in hw.wheels} == {(1, 1, 0.0)}
    assert hw.namespace == "" and hw.joint_state_timeout == 0.1
    assert (hw.topics.joint_trajectory, hw.topics.joint_states, hw.topics.emergency_stop_state) == (
        "drives/joint_trajectory", "drives/joint_states", "emergency_stop_state")


def test_ramp_default_and_degrees():
    trajectory = trajectory_from_dict(
        {"name": "c", "path": {"type": "circle", "radius": 1, "start_angle_deg": 90}, "timing": {"duration": 8}}
    )
    assert trajectory.timing.ramp == 2.0  # min(3, 8/4)
    assert trajectory.timing.profile == "smooth"
    assert trajectory.orientation.mode == "tangent"
    assert trajectory.path.start_angle_deg == 90 and trajectory.path.start_angle == pytest.approx(math.pi / 2)
    long = trajectory_from_dict({"name": "c", "path": {"type": "circle", "radius": 1}, "timing": {"duration": 40}})
    assert long.timing.ramp == 3.0


def test_line_from_key():
    trajectory = trajectory_from_dict(
        {"name": "l", "path": {"type": "line", "from": [0, 0], "to": [1, 2]}, "timing": {"duration": 5}}
    )
    assert isinstance(trajectory.path, LinePath) and trajectory.path.from_ == (0.0, 0.0)


def test_samples_relative_to_trajectory_file(tmp_path):
    folder = tmp_path / "sub"
    folder.mkdir()
    write_file(folder, "recorded.csv", GOOD_CSV)
    trajectory = load_trajectory(write_file(folder, "rec.yaml", SAMPLES_TRAJECTORY))
    assert isinstance(trajectory.path, SamplesPath)
    assert trajectory.path.file == str(folder / "recorded.csv")  # resolved once, against the trajectory's folder
    samples = read_samples(trajectory)
    assert len(samples) == 4 and samples.xy.shape == (4, 2) and samples.t.shape == samples.theta.shape == (4,)
    assert trajectory.orientation is None and trajectory.timing is None


def test_validating_a_trajectory_reads_no_samples(tmp_path):
    # The CSV is read when the reference is built, not while the trajectory file is validated.
    trajectory = load_trajectory(write_file(tmp_path, "rec.yaml", SAMPLES_TRAJECTORY))
    assert trajectory.path.file == str(tmp_path / "recorded.csv") and trajectory.path.line == 4
    write_file(tmp_path, "recorded.csv", GOOD_CSV)
    assert build_reference(trajectory).duration == 3.0


# ------------------------------------------------------------------------------------- bad robots

BAD_ROBOTS = {
    # name: (replace this, with this, key in the message, line in the message)
    "malformed-yaml": ("  - {x: 0.24, y: 0.19}\n", "  - {x: 0.24, y: 0.19\n", None, 5),
    "unknown-top-key": ("caster_offset: 0.045\n", "caster_offset: 0.045\ncolour: red\n", "colour", 8),
    "unknown-nested-key": ("  rate_hz: 75\n", "  rate_hz: 75\n  k_stp: 1.0\n", "control.k_stp", 15),
    "unknown-wheel-key": ("{x: 0.24, y: 0.19}", "{x: 0.24, y: 0.19, z: 0}", "wheels[1].z", 4),
    "missing-key": ("  steer_velocity: 2.0\n", "", "limits.steer_velocity", 9),
    "missing-wheel-coordinate": ("{x: -0.24, y: 0.19}", "{x: -0.24}", "wheels[2].y", 5),
    "wrong-type": ("wheel_radius: 0.09", "wheel_radius: big", "wheel_radius", 8),
    "bool-as-number": ("  dt: 0.1", "  dt: true", "nmpc.dt", 18),
    "nan": ("caster_offset: 0.045", "caster_offset: .nan", "caster_offset", 7),
    "inf": ("{x: -0.24, y: 0.19}", "{x: -0.24, y: .inf}", "wheels[2].y", 5),
    "one-wheel": (
        "  - {x: 0.24, y: 0.19}\n  - {x: -0.24, y: 0.19}\n  - {x: -0.24, y: -0.19}\n",
        "",
        "wheels",
        2,
    ),
    "duplicate-wheels": ("{x: -0.24, y: 0.19}", "{x: 0.24, y: -0.19}", "wheels[2]", 5),
    "inverted-limit-pair": ("drive_velocity: 0.9", "drive_velocity: [0.9, -0.9]", "limits.drive_velocity", 10),
    "limit-pair-excludes-zero": ("steer_velocity: 2.0", "steer_velocity: [0.5, 2.0]", "limits.steer_velocity", 12),
    "negative-scalar-limit": ("steer_velocity: 2.0", "steer_velocity: -2.0", "limits.steer_velocity", 12),
    "w-state-wrong-length": ("w_state: 1.0", "w_state: [1, 1, 1]", "nmpc.w_state", 19),
    "w-input-wrong-length": ("w_input: 1.0", "w_input: [1, 1]", "nmpc.w_input", 20),
    "negative-weight": ("w_input: 1.0", "w_input: [1, -1, 1]", "nmpc.w_input", 20),
    "fractional-horizon": ("horizon: 5", "horizon: 5.5", "nmpc.horizon", 17),
    "zero-horizon": ("horizon: 5", "horizon: 0", "nmpc.horizon", 17),
    "non-positive-gain": ("kp: [4.0, 4.0, 2.0]", "kp: [4.0, 0.0, 2.0]", "control.kp", 15),
    "short-gain-list": ("kp: [4.0, 4.0, 2.0]", "kp: [4.0, 4.0]", "control.kp", 15),
    "zero-rate": ("rate_hz: 75", "rate_hz: 0", "control.rate_hz", 14),
    "negative-caster-offset": ("caster_offset: 0.045", "caster_offset: -0.01", "caster_offset", 7),
    "zero-wheel-radius": ("wheel_radius: 0.09", "wheel_radius: 0", "wheel_radius", 8),
    "duplicate-key": ("wheel_radius: 0.09\n", "wheel_radius: 0.09\nwheel_radius: 0.1\n", "wheel_radius", 9),
    "section-not-mapping": (
        "limits:\n  drive_velocity: 0.9\n  drive_acceleration: 0.5\n  steer_velocity: 2.0\n",
        "limits: 0.9\n",
        "limits",
        9,
    ),
    "wheels-not-list": (
        ROBOT[ROBOT.index("wheels:") : ROBOT.index("caster_offset")],
        "wheels: 4\n",
        "wheels",
        2,
    ),
    "a-init-beyond-acceleration": ("  rate_hz: 75\n", "  rate_hz: 75\n  a_init: 0.8\n", "control.a_init", 15),
}


@pytest.mark.parametrize("case", sorted(BAD_ROBOTS))
def test_bad_robot_is_rejected(tmp_path, case):
    old, new, key, line = BAD_ROBOTS[case]
    path = write_file(tmp_path, f"{case}.yaml", edited(ROBOT, (old, new)))
    with pytest.raises(ConfigError) as caught:
        load_robot(path)
    err = caught.value
    message = str(err)
    assert message.startswith(f"robot file {path}")
    assert err.key == key and err.line == line
    if key is not None:
        assert f"key `{key}`" in message
    assert f"(line {line})" in message
    assert "\n" not in message


def test_bad_robot_messages_say_what_is_wrong(tmp_path):
    def message(old, new):
        with pytest.raises(ConfigError) as caught:
            load_robot(write_file(tmp_path, "r.yaml", edited(ROBOT, (old, new))))
        return caught.value.message

    assert "did you mean `k_stop`" in message("  rate_hz: 75\n", "  rate_hz: 75\n  k_stp: 1.0\n")
    assert "got -2.0" in message("steer_velocity: 2.0", "steer_velocity: -2.0")
    assert "n + 5 = 9" in message("w_state: 1.0", "w_state: [1, 1, 1]")
    assert "same point" in message("{x: -0.24, y: 0.19}", "{x: 0.24, y: -0.19}")
    assert "required" in message("  steer_velocity: 2.0\n", "")


@pytest.mark.parametrize(
    ("text", "expected"),
    [("", "is empty"), ("- 1\n- 2\n", "top level must be a mapping"), ("a: [1, 2\n", "malformed YAML")],
)
def test_file_level_errors(tmp_path, text, expected):
    path = write_file(tmp_path, "top.yaml", text)
    with pytest.raises(ConfigError, match=expected) as caught:
        load_robot(path)
    assert str(path) in str(caught.value)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ConfigError, match="no such file") as caught:
        load_robot(tmp_path / "absent.yaml")
    assert "absent.yaml" in str(caught.value)
    with pytest.raises(ConfigError, match="mpo700"):  # lists what is shipped
        load_robot("no-such-robot")


def test_a_folder_of_a_shipped_name_falls_back_to_the_shipped_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "circle-tangent").mkdir()  # say, an earlier `--out circle-tangent`
    (tmp_path / "mpo700").mkdir()
    assert load_trajectory("circle-tangent").source.endswith("trajectories/circle-tangent.yaml")
    assert load_robot("mpo700").source.endswith("hw/robots/mpo700.yaml")


def test_a_folder_that_is_no_shipped_name_is_said_to_be_a_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").mkdir()
    with pytest.raises(ConfigError) as caught:
        load_trajectory("runs")
    assert caught.value.message.startswith("is a folder, not a trajectory file, and none of that name is shipped")
    assert "circle-tangent" in caught.value.message
    with pytest.raises(ConfigError) as caught:  # named as a path: never a shipped one
        load_robot(tmp_path / "runs")
    assert caught.value.message == "is a folder, not a robot file" and caught.value.file == str(tmp_path / "runs")


def test_dict_errors_name_the_source():
    with pytest.raises(ConfigError) as caught:
        robot_from_dict({"name": "r"}, source="from-test")
    assert caught.value.file == "from-test" and caught.value.key == "wheels"


# -------------------------------------------------------------------------------- bad trajectories

BAD_TRAJECTORIES = {
    "unknown-path-type": ("type: circle", "type: spiral", "path.type", 3),
    "unknown-path-key": ("  radius: 1.0\n", "  radious: 1.0\n", "path.radious", 5),
    "zero-radius": ("radius: 1.0", "radius: 0", "path.radius", 5),
    "zero-turns": ("turns: 1.0", "turns: 0", "path.turns", 7),
    "center-not-pair": ("center: [0.0, 1.0]", "center: [0.0, 1.0, 2.0]", "path.center", 4),
    "unknown-mode": ("mode: tangent", "mode: sideways", "orientation.mode", 9),
    "rate-without-rate": ("mode: tangent", "mode: rate", "orientation.rate", 8),
    "rate-with-other-mode": ("  offset: 0.0\n", "  offset: 0.0\n  rate: 0.1\n", "orientation.rate", 11),
    "ramp-over-half-duration": ("ramp: 3.0", "ramp: 13.0", "timing.ramp", 14),
    "zero-ramp-smooth": ("ramp: 3.0", "ramp: 0", "timing.ramp", 14),
    "negative-duration": ("duration: 25.0", "duration: -1", "timing.duration", 12),
    "nan-duration": ("duration: 25.0", "duration: .nan", "timing.duration", 12),
    "unknown-profile": ("profile: smooth", "profile: jerky", "timing.profile", 13),
    "bad-start-pose": ("name: test-circle\n", "name: test-circle\nstart_pose: [0, 0]\n", "start_pose", 2),
    "missing-timing": (
        "timing:\n  duration: 25.0\n  profile: smooth\n  ramp: 3.0\n",
        "",
        "timing",
        1,  # a key missing from the top level: the document's first line
    ),
    "missing-path-type": ("  type: circle\n", "", "path.type", 2),
}


@pytest.mark.parametrize("case", sorted(BAD_TRAJECTORIES))
def test_bad_trajectory_is_rejected(tmp_path, case):
    old, new, key, line = BAD_TRAJECTORIES[case]
    path = write_file(tmp_path, f"{case}.yaml", edited(TRAJECTORY, (old, new)))
    with pytest.raises(ConfigError) as caught:
        load_trajectory(path)
    err = caught.value
    assert str(err).startswith(f"trajectory file {path}, key `{key}`")
    assert err.key == key and err.line == line
    if line is not None:
        assert f"(line {line})" in str(err)


@pytest.mark.parametrize(
    ("path", "key"),
    [
        ({"type": "line", "from": [1, 1], "to": [1, 1]}, "path.to"),
        ({"type": "waypoints", "points": [[0, 0], [1, 0], [1, 0], [2, 1]]}, "path.points[2]"),
        ({"type": "waypoints", "points": [[0, 0]]}, "path.points"),
        ({"type": "slalom", "length": 2, "amplitude": -0.1, "periods": 1}, "path.amplitude"),
        ({"type": "slalom", "length": 2, "amplitude": 0.1, "periods": 0}, "path.periods"),
        ({"type": "lemniscate", "size": 0}, "path.size"),
        ({"type": "lemniscate", "size": 1, "loops": -1}, "path.loops"),
    ],
)
def test_bad_path_geometry(path, key):
    with pytest.raises(ConfigError) as caught:
        trajectory_from_dict({"name": "p", "path": path, "timing": {"duration": 10}})
    assert caught.value.key == key


def test_orientation_center_only_for_inward_and_outward():
    data = {"name": "c", "path": {"type": "circle", "radius": 1}, "timing": {"duration": 10}}
    with pytest.raises(ConfigError) as caught:
        trajectory_from_dict({**data, "orientation": {"mode": "fixed", "center": [0, 0]}})
    assert caught.value.key == "orientation.center"
    inward = trajectory_from_dict({**data, "orientation": {"mode": "inward", "center": [0, 0.2]}})
    assert inward.orientation.center == (0.0, 0.2)


@pytest.mark.parametrize(
    ("csv", "line", "expected"),
    [
        ("t,x,y,theta\n0,0,0,0\n1,1,0,0\n1,2,0,0\n3,3,0,0\n", 4, "increase strictly"),
        ("t,x,y,theta\n0,0,0,0\n2,1,0,0\n1,2,0,0\n3,3,0,0\n", 4, "increase strictly"),
        ("t,x,z,theta\n0,0,0,0\n1,1,0,0\n2,2,0,0\n3,3,0,0\n", 1, "header"),
        ("t,x,y,x\n0,0,0,0\n1,1,0,0\n2,2,0,0\n3,3,0,0\n", 1, "header"),
        ("t,x,y,theta\n0,0,0,0\n1,1,0,0\n2,nan,0,0\n3,3,0,0\n", 4, "finite"),
        ("t,x,y,theta\n0,0,0,0\n1,1,0\n2,2,0,0\n3,3,0,0\n", 3, "4 values"),
        ("t,x,y,theta\n0,0,0,0\n1,one,0,0\n2,2,0,0\n3,3,0,0\n", 3, "numbers"),
        ("t,x,y,theta\n0,0,0,0\n1,1,0,0\n2,2,0,0\n", 4, "at least 4"),  # the last line
        ("t,x,y,theta\n0,1,1,0\n1,1,1,0\n2,1,1,0\n3,1,1,0\n", 5, "same pose"),
        ("", 1, "header"),  # an empty file
        ("t,x,y,theta\n0,0,0,0\n1,1e300,0,0\n2,2,0,0\n3,3,0,0\n", 3, "x must be in"),  # beyond 10 km
    ],
)
def test_bad_samples_csv_names_file_and_line(tmp_path, csv, line, expected):
    write_file(tmp_path, "recorded.csv", csv)
    trajectory = load_trajectory(write_file(tmp_path, "rec.yaml", SAMPLES_TRAJECTORY))
    with pytest.raises(ConfigError, match=expected) as caught:
        build_reference(trajectory)
    err = caught.value
    assert err.file == str(tmp_path / "recorded.csv") and err.line == line
    assert "rec.yaml" in err.message  # says which trajectory file asked for it


def test_missing_samples_csv_names_the_key(tmp_path):
    trajectory = load_trajectory(write_file(tmp_path, "rec.yaml", SAMPLES_TRAJECTORY))
    with pytest.raises(ConfigError, match="no such file") as caught:
        build_reference(trajectory)
    assert caught.value.key == "path.file" and caught.value.line == 4
    assert caught.value.file == str(tmp_path / "rec.yaml")


# ---------------------------------------------------------------------------------- hardware section


def test_mpo700_hardware_follows_the_paper_order():
    hw = load_robot("mpo700").hardware
    corners = ["front_right", "front_left", "back_left", "back_right"]  # paper wheels 1..4
    assert [w.drive.joint for w in hw.wheels] == [f"mpo_700_wheel_{c}_joint" for c in corners]
    assert [w.steer.joint for w in hw.wheels] == [f"mpo_700_caster_{c}_joint" for c in corners]
    assert {(w.drive.sign, w.steer.sign, w.steer.offset) for w in hw.wheels} == {(1, 1, 0.0)}


def test_hardware_signs_offsets_and_topics(tmp_path):
    text = edited(ROBOT + HARDWARE, ("steer: {joint: s3}", "steer: {joint: s3, sign: -1, offset: 3.14159}"))
    text = edited(text, ("drive: {joint: d2}", "drive: {joint: d2, sign: -1}"))
    text += "  namespace: /mpo_700\n  topics: {joint_states: /drives/joint_states}\n  joint_state_timeout: 0.2\n"
    hw = load_robot(write_file(tmp_path, "hw.yaml", text)).hardware
    assert hw.wheels[2].steer.sign == -1 and hw.wheels[2].steer.offset == pytest.approx(3.14159)
    assert hw.wheels[1].drive.sign == -1
    assert hw.namespace == "/mpo_700" and hw.topics.joint_states == "/drives/joint_states"
    assert hw.topics.joint_trajectory == "drives/joint_trajectory" and hw.joint_state_timeout == 0.2


BAD_HARDWARE = {
    # name: (replace this, with this, key in the message, line in the message, words in the message)
    "unknown-key": ("hardware:\n", "hardware:\n  rate: 100\n", "hardware.rate", 22, "unknown key"),
    "unknown-joint-key": ("{joint: d2}", "{joint: d2, gear: 3}", "hardware.wheels[1].drive.gear", 25, "unknown key"),
    "offset-on-drive": ("{joint: d1}", "{joint: d1, offset: 0.5}", "hardware.wheels[0].drive.offset", 23, "unknown"),
    "missing-joint": ("{joint: s3}", "{sign: 1}", "hardware.wheels[2].steer.joint", 28, "missing"),
    "missing-steer": ("      steer: {joint: s4}\n", "", "hardware.wheels[3].steer", 29, "missing"),
    "empty-joint-name": ("{joint: d4}", "{joint: ''}", "hardware.wheels[3].drive.joint", 29, "non-empty"),
    "bad-sign": ("{joint: s1}", "{joint: s1, sign: 2}", "hardware.wheels[0].steer.sign", 24, "1 or -1"),
    "bool-sign": ("{joint: s1}", "{joint: s1, sign: true}", "hardware.wheels[0].steer.sign", 24, "1 or -1"),
    "nan-offset": ("{joint: s2}", "{joint: s2, offset: .nan}", "hardware.wheels[1].steer.offset", 26, "finite"),
    "repeated-joint": ("{joint: s4}", "{joint: d1}", "hardware.wheels[3].steer.joint", 30, "wheels[0].drive"),
    "too-few-wheels": ("    - drive: {joint: d4}\n      steer: {joint: s4}\n", "", "hardware.wheels", 22, "all 4 wheels"),
    "bad-topic": ("hardware:\n", "hardware:\n  topics: {joint_states: 'drives/joint states'}\n",
                  "hardware.topics.joint_states", 22, "ROS 2 topic name"),
    "unknown-topic": ("hardware:\n", "hardware:\n  topics: {cmd_vel: cmd_vel}\n", "hardware.topics.cmd_vel", 22,
                      "unknown key"),
    "bad-namespace": ("hardware:\n", "hardware:\n  namespace: 2robot\n", "hardware.namespace", 22, "namespace"),
    "zero-timeout": ("hardware:\n", "hardware:\n  joint_state_timeout: 0\n", "hardware.joint_state_timeout", 22,
                     "in (0, 10] s"),
    "wheels-not-list": (HARDWARE, "hardware:\n  wheels: 4\n", "hardware.wheels", 22, "list"),
    "not-a-mapping": (HARDWARE, "hardware: [a, b]\n", "hardware", 21, "mapping"),
}


@pytest.mark.parametrize("case", sorted(BAD_HARDWARE))
def test_bad_hardware_section_is_rejected(tmp_path, case):
    old, new, key, line, words = BAD_HARDWARE[case]
    path = write_file(tmp_path, f"{case}.yaml", edited(ROBOT + HARDWARE, (old, new)))
    with pytest.raises(ConfigError) as caught:
        load_robot(path)
    err = caught.value
    assert str(err).startswith(f"robot file {path}")
    assert (err.key, err.line) == (key, line), str(err)
    assert words in err.message, str(err)

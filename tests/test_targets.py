"""The targets' registry (hw/targets.py) is the one place a target is named: the command line's options, the option
checks, make_target and the install hints all read it; every options class checks itself. And every run says how
it was made (summary.json's provenance), `--version` and `-h`."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from typer.main import get_command
from typer.testing import CliRunner

from hw import targets
from hw.sim import SimOptions, Simulator
from swmrctl import __version__
from swmrctl.cli import app
from swmrctl.interfaces import Measurement, Target, TargetUnavailable, WheelCommand
from swmrctl.run.log_schema import deadline_misses

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, list(args))


def test_every_target_names_real_classes_and_options_the_classes_have():
    for info in targets.TARGETS.values():
        options = info.options_class()
        assert dataclasses.is_dataclass(options) and hasattr(options, "checked")
        fields = {field.name for field in dataclasses.fields(options)}
        for option in info.takes():
            assert option.field in fields, (info.name, option.name)
        assert options().checked() is not None  # the defaults pass their own check
        if info.installed():
            cls = info.target_class()
            assert issubclass(cls, Target) and cls.for_run is not Target.for_run


def test_the_command_line_takes_exactly_the_registrys_target_options():
    track = get_command(app).commands["track"]
    flags = {opt for param in track.params for opt in getattr(param, "opts", ())}
    assert {option.flag for option in targets.TARGET_OPTIONS} <= flags
    help_text = invoke("track", "--help").output
    for name in targets.TARGETS:
        assert f"`{name}`" in help_text


@pytest.mark.parametrize("name,values,message", [
    ("sim", {"dry_run": True}, "--dry-run applies to a real robot (--target mpo700 or ros2-control), not to --target sim"),
    ("sim", {"mujoco_friction": 0.5}, "--mujoco-friction applies to --target mujoco, not to --target sim"),
    ("mujoco", {"steer_lag": 0.1}, "--steer-lag applies to --target sim, not to --target mujoco: in --target mujoco"),
    ("mpo700", {"latency": 2}, "--latency applies to --target sim or --target mujoco, not to --target mpo700"),
    ("sim", {"noise_heading": -1.0}, "--noise-heading must be a finite number >= 0, got -1.0"),
    ("sim", {"drive_lag": float("nan")}, "--drive-lag must be a finite number >= 0, got nan"),
    ("mujoco", {"mujoco_pose": "guess"}, "--mujoco-pose must be one of odometry, true, got 'guess'"),
    ("mujoco", {"mujoco_payload_offset": (0.0, float("inf"), 0.0)}, "--mujoco-payload-offset must be three finite"),
    ("ros2-control", {"domain_id": 233}, "--domain-id must be in 0..232, got 233"),
])
def test_options_are_checked_by_their_class_and_named_by_their_flag(name, values, message):
    with pytest.raises(ValueError) as caught:
        targets.target_options(name, values)
    assert str(caught.value).startswith(message)


def test_a_targets_options_reach_its_options_class():
    sim = targets.target_options("sim", {"steer_lag": 0.05, "latency": 2, "seed": 7})
    assert sim == SimOptions(steer_lag=0.05, latency_steps=2, seed=7)
    mujoco = targets.target_options("mujoco", {"latency": 1, "noise_drive": 0.01, "mujoco_payload_offset": [0.1, 0, 0]})
    assert (mujoco.latency_steps, mujoco.noise_drive, mujoco.payload_offset) == (1, 0.01, (0.1, 0, 0))
    ros = targets.target_options("mpo700", {"namespace": "base", "domain_id": 5})
    assert (ros.namespace, ros.domain_id, ros.dry_run) == ("base", 5, False)


def test_an_unknown_target_exits_2_listing_the_registry():
    result = invoke("track", "--target", "hovercraft", "-q")
    assert result.exit_code == 2
    assert "unknown target 'hovercraft'; choose one of: " + ", ".join(targets.TARGETS) in result.output


def test_a_missing_package_names_the_extra_from_the_registry(monkeypatch):
    monkeypatch.setattr(targets.TargetInfo, "installed", lambda info: info.name != "mujoco")
    with pytest.raises(TargetUnavailable) as caught:
        targets.get("mujoco").target_class()
    assert caught.value.bad_input and "pip install -e '.[mujoco]'" in str(caught.value)


class _Bare(Target):
    """A target with nothing but measure and command: every optional feature is the base's default."""

    def measure(self):
        return Measurement(0.0, np.zeros(3), np.zeros(2))

    def command(self, cmd):
        self.last = cmd


def test_optional_target_features_have_defaults_on_the_base():
    bare = _Bare()
    assert bare.true_pose() is None and bare.physics_summary() is None and np.isnan(bare.slip)
    assert bare.options is None and bare.counters() == {}
    text = bare.describe(bare.measure(), WheelCommand(np.zeros(2), np.array([0.1, -0.1]), np.zeros(2)), "Ready")
    assert "nothing was sent" in text and "0.1000" in text
    with pytest.raises(NotImplementedError):
        _Bare.for_run(None, np.zeros(3), np.zeros(2), None)


def test_deadline_misses_count_the_steps_longer_than_the_period():
    assert deadline_misses([1.0, 13.0, 13.4, float("nan"), 20.0], 1 / 75) == 2
    assert deadline_misses([], 0.01) == 0


def test_version_and_short_help():
    result = invoke("--version")
    assert result.exit_code == 0 and result.output.strip() == f"swmrctl {__version__}"
    for command in [[], *([name] for name in get_command(app).commands)]:
        result = invoke(*command, "-h")
        assert result.exit_code == 0 and "Usage:" in result.output, command


def test_a_run_says_how_it_was_made(tmp_path):
    """A real `swmrctl track` process: its summary names the command line, every option (the simulator's too),
    the versions, the machine, the commit of this checkout, and its folder the target."""
    out = tmp_path / "run"
    args = ["track", "--trajectory", "line", "--noise-steering", "0.001", "--seed", "3", "--out", str(out), "-q"]
    done = subprocess.run([sys.executable, "-m", "swmrctl", *args], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    provenance = json.loads((out / "summary.json").read_text())["provenance"]
    assert provenance["command"].startswith("swmrctl track --trajectory line --noise-steering 0.001")
    options = provenance["options"]
    assert options["trajectory"] == "line" and options["noise_steering"] == 0.001 and options["seed"] == 3
    assert options["mujoco_pose"] == "odometry" and options["target"] == "sim"  # defaults recorded too
    assert provenance["target_options"]["noise_steering"] == 0.001
    assert provenance["target_settings"] == {"noise_steering": 0.001, "seed": 3}
    from swmrctl.report.run import load_run

    assert load_run(out).setting == "sim (noise steering 0.001, seed 3)"  # the report's titles and Table II
    assert provenance["swmrctl"] == __version__
    assert set(provenance["packages"]) == {"numpy", "casadi", "clarabel"} and all(provenance["packages"].values())
    assert provenance["machine"]["cores"] >= 1 and provenance["python"].count(".") == 2
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=targets.__file__.rsplit("/hw/", 1)[0])
    if head.returncode == 0:
        assert provenance["git_commit"].startswith(head.stdout.strip())
    assert provenance["started"][:4].isdigit()


def test_the_default_run_folder_names_the_target(tmp_path, monkeypatch):
    from swmrctl.run.folder import new_run_dir

    assert new_run_dir(tmp_path, "mpo700", "line", "clarabel-rti", "mujoco").name.endswith(
        "-mpo700-line-clarabel-rti-mujoco")


def test_simulator_is_made_from_the_robot_file():
    from swmrctl.config import load_robot

    robot = load_robot("tri3")
    sim = Simulator.for_run(robot, np.zeros(3), np.zeros(3), SimOptions(latency_steps=1))
    assert sim.period == pytest.approx(1 / robot.control.rate_hz) and sim.options.latency_steps == 1
    assert np.array_equal(sim.true_pose(), np.zeros(3))


def test_log_icr_cells_are_empty_beyond_the_stated_distance():
    """log.csv's icr_x, icr_y are empty at infinity (docs/files.md): here, beyond ICR_AT_INFINITY from the base."""
    from types import SimpleNamespace

    from swmrctl.run.log_schema import ICR_AT_INFINITY
    from swmrctl.run.folder import _near

    steps = [(SimpleNamespace(info=SimpleNamespace(chi=np.array([x, 0.0, 0.0]))), 0.0, 0.0) for x in (0.0, 5.0, 0.0)]
    icr = np.array([[ICR_AT_INFINITY - 1.0, 0.0], [5.0, ICR_AT_INFINITY + 1.0], [np.nan, np.nan]])
    near = _near(icr, steps)
    assert near[0] == [ICR_AT_INFINITY - 1.0, 0.0] and all(np.isnan(near[1])) and all(np.isnan(near[2]))
    assert icr[1, 1] == ICR_AT_INFINITY + 1.0  # the caller's array is left alone

"""Issue 25, point 4: the findings of an independent fuzz campaign (1,036 hostile inputs), each refused before anything
moves with exit status 2 and one message naming the option or file and key, never a traceback."""

from __future__ import annotations

import pytest

from conftest import invoke, shipped_data, shipped_text, write_file, write_yaml


def refused(result, *needles: str) -> str:
    text = " ".join(result.output.split())
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and text.count("error:") == 1, result.output
    for needle in needles:
        assert needle in text, (needle, text)
    return text


@pytest.fixture
def nothing_moves(monkeypatch):
    """Fails the test if a target is made: bad input is found before anything could move."""
    def refuse(*args, **kwargs):
        raise AssertionError("a target was made")

    monkeypatch.setattr("swmrctl.scenario.make_target", refuse)


@pytest.mark.parametrize("value, shown", [("-1", "got -1"), ("9" * 400, "got a number of 400 digits"),
                                          (str(2**64), "got 18446744073709551616")])
def test_a_seed_out_of_range_is_refused(tmp_path, nothing_moves, value, shown):
    """Was: `--seed -1` a ValueError from numpy in hw/sim.py, exit 1; a 400-digit seed accepted."""
    result = invoke("track", "--seed", value, "--out", str(tmp_path / "run"))
    refused(result, "--seed must be a whole number in 0..2^64-1", shown)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("value, shown", [("9" * 400, "a number of 400 digits"), ("1000000000", "got 1000000000"),
                                          ("-1", "got -1"), ("1001", "got 1001")])
def test_a_latency_out_of_range_is_refused(tmp_path, nothing_moves, value, shown):
    """Was: a 400-digit --latency a TypeError from isfinite; --latency 1000000000 ran, then failed."""
    refused(invoke("track", "--latency", value, "--out", str(tmp_path / "run")),
            "--latency must be a whole number of control periods in 0..1000", shown)


def test_the_largest_latency_is_taken():
    from hw.sim import MAX_LATENCY, MAX_SEED, SimOptions

    SimOptions(latency_steps=MAX_LATENCY, seed=MAX_SEED).checked()  # no TargetOptionError


@pytest.mark.parametrize("option", ["--robot", "--trajectory"])
def test_a_file_name_longer_than_the_file_system_takes_is_refused(tmp_path, nothing_moves, option):
    """Was: ENAMETOOLONG from config/yaml_nodes.py, a traceback, exit 1."""
    for name in ("a" * 300 + ".yaml", str(tmp_path / ("a" * 300 + ".yaml"))):
        kind = "robot file" if option == "--robot" else "trajectory file"
        refused(invoke("track", option, name), kind, "cannot be read: File name too long")


def test_an_out_folder_name_longer_than_the_file_system_takes_is_refused(tmp_path, nothing_moves):
    """Was: ENAMETOOLONG from run_folder.py, a traceback, exit 1."""
    out = tmp_path / ("b" * 300)
    refused(invoke("track", "--out", str(out)), f"--out {out} cannot be written: File name too long")


@pytest.mark.parametrize("name", ["a\nb", "a\rb", "tab\there", "bell\x07"])
def test_an_out_folder_with_a_control_character_is_refused(tmp_path, nothing_moves, name):
    """Was: an --out with a newline accepted (a folder name no shell line shows whole)."""
    refused(invoke("track", "--out", str(tmp_path / name)), "has a control character (a newline?) in its name")
    assert list(tmp_path.iterdir()) == []


def test_force_without_out_is_refused(nothing_moves):
    refused(invoke("track", "--force"), "--force replaces the run folder that --out names")


@pytest.mark.parametrize("value", ["1e300", "10000.5"])
def test_a_payload_beyond_10_t_is_refused(tmp_path, nothing_moves, value):
    """Was: --mujoco-payload 1e300 ran, then failed 4 m from its goal."""
    pytest.importorskip("mujoco")
    refused(invoke("track", "--target", "mujoco", "--mujoco-payload", value, "--out", str(tmp_path / "run")),
            "--mujoco-payload must be at most 10000 kg")


def test_hardware_null_is_refused_as_control_null_is(tmp_path, nothing_moves):
    """Was: `hardware: null` accepted as absent while `control: null` and `nmpc: null` were refused."""
    text = shipped_text("robot", "mpo700")
    head, _, _ = text.partition("\nhardware:")
    robot = write_file(tmp_path, "null-hardware.yaml", head + "\nhardware: null\n")
    refused(invoke("track", "--robot", str(robot)), "key `hardware`", "must be a mapping of keys, got None")


@pytest.mark.parametrize("key", ["orientation", "timing", "smoothing"])
def test_a_trajectory_section_null_is_refused_as_control_null_is(tmp_path, nothing_moves, key):
    """Was: `orientation: null` accepted as absent (the heading then tangent) while `control: null` was refused."""
    data = shipped_data("trajectory", "line")
    data[key] = None
    trajectory = write_yaml(tmp_path, f"null-{key}.yaml", data)
    refused(invoke("track", "--trajectory", str(trajectory)), f"key `{key}`", "must be a mapping of keys, got None")


def test_a_gentle_samples_line_tracks(tmp_path):
    """Was: 40 rows of a 2.24 m line in 10 s, at rest at both ends: the resting start's direction came from the
    spline backwards ([-0.81, -0.59] for a path leaving along +(0.89, 0.45)), one clamped command, exit 1."""
    import json
    import math

    rows = ["t,x,y,theta"]
    for k in range(40):
        t = 10.0 * k / 39
        s = (1 - math.cos(math.pi * t / 10)) / 2
        rows.append(f"{t:.6f},{2 * s:.6f},{s:.6f},0.0")
    write_file(tmp_path, "line40.csv", "\n".join(rows) + "\n")
    trajectory = write_file(tmp_path, "gentle.yaml", "name: gentle\npath: {type: samples, file: line40.csv}\n")
    result = invoke("track", "--trajectory", str(trajectory), "-q", "--out", str(tmp_path / "run"))
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["bounds"]["violations"] == 0 and summary["singularity"]["steering_flips"] == 0

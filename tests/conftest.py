"""Helpers shared by the test files: the shipped input files, writing input files, the command line, and a run
of the default tracker in the simulator. Test files import them (`from conftest import invoke`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable

import pytest
import yaml
from click.testing import Result
from typer.testing import CliRunner

if TYPE_CHECKING:
    from hw.sim import SimOptions

ROOT = Path(__file__).resolve().parents[1]
PAPER = ["quick-slalom", "slalom", "circle-tangent", "circle-inward"]  # the paper's trajectories
FULL_RUN = ["Ready", "Starting", "Moving", "Stopping", "Ready"]  # the FSM states of a run from rest to rest
FINAL_APPROACH = ["NoICR", "Ready", "Starting", "Stopping"]  # the FSM states of one final approach


# s: the loop-stall watchdog (hardware.control_overrun, 0.1 s) of the runs against the fake robots, which test the
# targets, tracking and serve, not that watchdog (its own tests in tests/test_watchdogs.py keep 0.1 s:
# dds_bus.Bus.start_track(overrun=None)). No part of a step is slow (timed at load 6: measure, tracker step, command and streams
# 2-25 ms each), but on 2 cores the scheduler alone left 0.13-0.38 s between two steps at load 8-13, and 0.18 s once
# in a whole suite run beside two CPU-bound processes (load 3-3.5; a ros2_control quarter turn stopped, exit 1):
# these tests tolerate such stalls up to 0.3 s.
LOADED_OVERRUN = 0.3
# s: likewise the lost-joint-state watchdog (hardware.joint_state_timeout, 0.1 s) of those runs: beside two
# CPU-bound processes the fake ros2_control base once published nothing for 0.13 s (a quarter turn stopped, exit 1).
# The tests of that watchdog keep 0.1 s (start_track(state_timeout=None)).
LOADED_STATE_TIMEOUT = 0.3


def with_approaches(states: list[str], summary: dict) -> list[str]:
    """`states` (ending at rest in Ready) with the run's final approaches before the last Ready."""
    return [*states[:-1], *FINAL_APPROACH * summary["final_approaches"], states[-1]]
_SHIPPED = {"robot": ROOT / "hw" / "robots", "trajectory": ROOT / "trajectories"}


def shipped_text(kind: str, name: str) -> str:
    """The text of a shipped robot ("robot", "mpo700") or trajectory ("trajectory", "line") file."""
    return (_SHIPPED[kind] / f"{name}.yaml").read_text(encoding="utf-8")


def shipped_data(kind: str, name: str) -> dict:
    """A shipped robot or trajectory file as plain data, to edit and write again."""
    return yaml.safe_load(shipped_text(kind, name))


def edited(text: str, *edits: tuple[str, str]) -> str:
    """`text` with each (old, new) replaced; every `old` must be in it, so that an edit never silently misses."""
    for old, new in edits:
        assert old in text, f"test text lacks {old!r}"
        text = text.replace(old, new)
    return text


def write_file(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def write_yaml(folder: Path, name: str, data: dict) -> Path:
    return write_file(folder, name, yaml.safe_dump(data, sort_keys=False))


def invoke(*args: str, **kwargs) -> Result:
    """`swmrctl ARGS` in this process; an exception that the CLI does not turn into an exit code fails the test."""
    from swmrctl.cli import app

    return CliRunner().invoke(app, list(args), catch_exceptions=False, **kwargs)


def run_in_sim(
    robot: str, trajectory: str, solver: str = "clarabel-rti", wrap_backend: Callable | None = None,
    sim: SimOptions | None = None,
):
    """(scenario, log, summary) of a run to rest in the simulator, ideal unless `sim` says otherwise;
    `wrap_backend` replaces the NMPC's backend by wrap_backend(backend)."""
    from swmrctl.scenario import build_scenario, execute, make_target

    scenario = build_scenario(robot, trajectory, solver)
    if wrap_backend is not None:
        nmpc = scenario.controller.nmpc
        nmpc.backend = wrap_backend(nmpc.backend)
    target = make_target("sim", scenario, sim=sim)
    log, summary = execute(scenario, target, solver, "sim", keep_rows=True)
    return scenario, log, summary


def controller_at_horizon(folder: Path, horizon: int, solver: str = "clarabel-rti"):
    """The MPO-700's Controller with the prediction horizon N = `horizon` (its robot file edited)."""
    from swmrctl.config import load_robot
    from swmrctl.controller import Controller

    text = edited(shipped_text("robot", "mpo700"), ("horizon: 5 ", f"horizon: {horizon} "))
    return Controller(load_robot(str(write_file(folder, f"mpo700-N{horizon}.yaml", text))), solver)


def moving_problem(controller, speed: float):
    """(w, p) of the MPO-700 moving straight on at `speed` with a slow turn, references from Algorithm 1; the
    last inputs off the reference, so that a Gauss-Newton step is not trivial."""
    import numpy as np

    ocp = controller.ocp
    chi = np.array([0.0, 0.0, 0.0, 0.1, speed, 0.3])
    t = np.arange(ocp.N + 1) * ocp.settings.dt
    z = np.stack([speed * t, 0.02 * t, 0.3 * t])
    z_dot = np.stack([np.full_like(t, speed), np.full_like(t, 0.03), np.full_like(t, 0.3)])
    signs = np.ones(4)
    X, U, Y = (np.asarray(a).T for a in controller.state_trajectory(chi, z, z_dot, np.zeros(z.shape), signs))
    w = ocp.pack(X, U)
    w[ocp.input_index[-5:]] += 0.05
    return w, ocp.pack_parameters(chi, Y, U, signs)


@pytest.fixture
def sim_serve_bus(tmp_path):
    """A DDS domain and namespace of the test's own for `swmrctl serve` on the simulator (tests/serve_bus.py)."""
    pytest.importorskip("cyclonedds")
    from serve_bus import bus_for

    bus = bus_for(tmp_path)
    yield bus
    bus.close()

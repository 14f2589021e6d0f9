"""A base that starts off its reference's start is tracked: ahead along it, the reference's clock moves on at the
NMPC's activation to the first reference pose nearest the base (fsm._join_reference, nearest.nearest_ahead);
beside a short path, the catch-up of a base behind at the end neither begins before where Moving began nor holds
a reference time that stalls (stop_planner.CatchUp).

Found by serve's CI run: a path sent from where the robot was, then the previous path's stop carried the robot
0.31 m past the new path's first pose; Starting handed over with the reference 0.31 m behind, the NMPC slowed the
base towards rest to wait for it and was commanded 10.5 rad/s steering rates (a fault) 0.15 s later.
"""

import math

import numpy as np
import pytest

from conftest import write_file, write_yaml
from hw.sim import SimOptions
from swmrctl.scenario import build_scenario, execute, make_target
from swmrctl.tracker.nearest import nearest_ahead

JOINED = "nearer a later reference position"


def s_bend_csv(length: float = 0.8, bend: float = 0.1, points: int = 25, heading: bool = True) -> str:
    """A planner's path without times: an S-bend of `length` m along x from (0, 0), the heading held at 0 (as the
    failing run's path was sent), or without headings (heading=False: the path's tangent, up to 0.37 rad)."""
    rows = []
    for k in range(points):
        u = k / (points - 1)
        rows.append(f"{length * u:.6f},{bend * math.sin(math.pi * u):.6f}" + (",0.0" if heading else ""))
    return ("x,y,theta\n" if heading else "x,y\n") + "\n".join(rows) + "\n"


def track(tmp_path, robot: str, trajectory: dict, sim: SimOptions | None = None) -> dict:
    path = write_yaml(tmp_path, f"{trajectory['name']}.yaml", trajectory)
    scenario = build_scenario(robot, str(path), "clarabel-rti")
    made = make_target("sim", scenario, sim=sim or SimOptions())
    return execute(scenario, made, "clarabel-rti", "sim")[1]


def assert_tracked(summary: dict) -> None:
    assert summary["result"]["ok"], summary["result"]
    assert summary["bounds"]["violations"] == 0
    assert summary["singularity"]["steering_flips"] == 0
    assert summary["final"]["e_p"] <= 0.01 and summary["final"]["e_theta"] <= 0.01, summary["final"]


@pytest.mark.parametrize("robot", ["mpo700", "tri3", "duo2"])
@pytest.mark.parametrize("start", [(0.31, -0.08), (0.25, 0.1 * math.sin(math.pi * 0.25 / 0.8))],
                         ids=["the-failing-run", "on-the-path"])
def test_a_base_ahead_of_a_planners_path_tracks_it(tmp_path, robot, start):
    """The failing serve run's start (0.31 m along and 8 cm below the first pose of an 0.8 m S-bend that the tool
    timed; 0.17 m off the path), and a start on the path 0.25 m along it; each on three robots."""
    write_file(tmp_path, "bend.csv", s_bend_csv())
    summary = track(tmp_path, robot, {
        "name": "bend", "path": {"type": "samples", "file": "bend.csv"}, "smoothing": {"tolerance": 0.0},
        "timing": {"duration": 4.57, "profile": "smooth", "ramp": 1.8}, "start_pose": [*start, 0.0]})
    assert_tracked(summary)
    assert any(JOINED in e["event"] for e in summary["events"]), summary["events"]


@pytest.mark.parametrize("robot, start", [("mpo700", (0.0, -0.17)), ("tri3", (0.0, -0.17)), ("mpo700", (0.31, -0.08))],
                         ids=["beside-its-start-mpo700", "beside-its-start-tri3", "ahead-and-aside-mpo700"])
def test_a_base_off_a_short_tangent_path_tracks_it(tmp_path, robot, start):
    """The S-bend without headings (tangent orientation): 0.17 m beside its start the catch-up held the reference
    at the path's start while the base crawled (0.75 m / 1.1 rad off after the overrun); ahead and aside it held
    the reference 1.4 cm before the end while the base crawled beside it with its heading off (0.14 m off). (tri3
    ahead and aside still ends 31 mm / 68 mrad off, by closest_after_end: docs/method.md, section 3.1.)"""
    write_file(tmp_path, "bend.csv", s_bend_csv(heading=False))
    summary = track(tmp_path, robot, {
        "name": "bend", "path": {"type": "samples", "file": "bend.csv"}, "smoothing": {"tolerance": 0.0},
        "timing": {"duration": 4.57, "profile": "smooth", "ramp": 1.8}, "start_pose": [*start, 0.0]})
    assert_tracked(summary)


@pytest.mark.parametrize("seed", [1, 2])
def test_a_base_ahead_of_a_timed_reference_tracks_it_under_lag_and_noise(tmp_path, seed):
    """The shipped slalom, started 0.4 m along it, with 50 ms of steering and drive lag, a period of latency and
    noisy joint states."""
    from swmrctl.config import load_trajectory
    from swmrctl.trajectory import build_reference

    import yaml

    data = yaml.safe_load(open(load_trajectory("slalom").source).read())
    reference = build_reference(load_trajectory("slalom"))
    times = np.linspace(0.0, reference.duration, 20001)
    poses = reference.sample(times)[0]
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])
    start = poses[int(np.searchsorted(travelled, 0.4))]
    data["start_pose"] = [float(v) for v in start]
    sim = SimOptions(steer_lag=0.05, drive_lag=0.05, latency_steps=1, noise_steering=0.002, noise_drive=0.005,
                     seed=seed)
    summary = track(tmp_path, "mpo700", data, sim)
    assert summary["result"]["ok"], summary["result"]
    assert summary["bounds"]["violations"] == 0 and summary["singularity"]["steering_flips"] == 0
    assert summary["final_true"]["e_p"] <= 0.03 and summary["final_true"]["e_theta"] <= 0.03
    assert any(JOINED in e["event"] for e in summary["events"])


def test_a_base_on_the_start_of_a_loop_is_not_moved_on_to_its_end():
    """A full circle ends where it starts: the first minimum of the distance is the start, not the end."""
    duration, radius = 20.0, 1.0

    def sample(t):
        a = 2.0 * math.pi * np.asarray(t) / duration
        poses = np.column_stack([radius * np.sin(a), radius * (1.0 - np.cos(a)), a])
        return poses, None, None

    t, d, first = nearest_ahead(sample, duration, np.array([0.0, 0.0, 0.0]), 0.0, 1.0)
    assert t == 0.0 and d == first == 0.0
    # a quarter of the way round, the base is found there (and the loop's end is not taken)
    quarter = sample(duration / 4)[0][0]
    t, d, first = nearest_ahead(sample, duration, quarter, 0.0, 1.0)
    assert t == pytest.approx(duration / 4, abs=0.011) and d < 1e-3 and first > 1.0


def test_the_search_stops_at_the_references_end():
    """A base beyond a line's end: the end is the nearest (the search ends there, the grid not past it)."""
    def sample(t):
        t = np.asarray(t)
        return np.column_stack([0.1 * t, 0.0 * t, 0.0 * t]), None, None

    t, d, first = nearest_ahead(sample, 10.0, np.array([2.0, 0.0, 0.0]), 3.0, 1.0)
    assert t == 10.0 and d == pytest.approx(1.0) and first == pytest.approx(1.7)

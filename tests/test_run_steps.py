"""Issue 25, point 7: what a run keeps of its steps for the summary is bounded (a tally, reservoirs, the last WINDOW
steps), and its summary is the one the whole columns give."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swmrctl.run import steps as run_steps
from swmrctl.run.steps import Reservoir


def test_a_reservoir_keeps_every_value_up_to_its_size_then_a_uniform_sample():
    r = Reservoir(size=1000)
    for v in range(1000):
        r.add(float(v))
    r.add(math.nan)
    assert r.percentile(50) == np.percentile(np.arange(1000.0), 50) and r.seen == 1000
    for v in range(1000, 100_000):
        r.add(float(v))
    assert len(r.values) == 1000 and r.seen == 100_000
    assert r.percentile(50) == pytest.approx(50_000, rel=0.1) and r.percentile(99) == pytest.approx(99_000, rel=0.02)


def test_the_summary_of_a_bounded_record_is_that_of_the_whole_columns(monkeypatch):
    """A run longer than the window (shrunk to 64 steps): every number of the summary that the old record made of
    its whole columns (kept here with keep_rows) comes out the same."""
    from conftest import run_in_sim

    monkeypatch.setattr(run_steps, "WINDOW", 64)
    _, log, summary = run_in_sim("mpo700", "quick-slalom")
    steps = log.steps
    moving = steps.mask(run_steps.State.MOVING)
    assert len(steps) > 64 and len(steps._window) == 64
    assert summary["steps"] == len(steps["t"])
    assert summary["tracking"]["e_p_avg"] == pytest.approx(np.mean(steps["e_p"][moving]), rel=1e-12)
    assert summary["tracking"]["e_theta_max"] == np.max(steps["e_theta"][moving])
    assert summary["bounds"]["drive_velocity_max_abs"] == np.max(steps["drive_max"])
    assert summary["bounds"]["steer_velocity_max_abs"] == np.max(steps["steer_max"])
    assert summary["singularity"]["min_joint_speed"] == np.min(steps["joint_speed"][moving])
    assert summary["timing_ms"]["step_p99"] == pytest.approx(np.percentile(steps["step_ms"], 99), rel=1e-12)
    assert summary["timing_ms"]["solve_p50"] == pytest.approx(np.percentile(steps["solve_ms"][moving], 50), rel=1e-12)
    assert summary["fsm_states"][0] == steps.states()[0].value and summary["fsm_states"][-1] == "Ready"
    assert summary["duration_s"] == pytest.approx(steps["t"][-1] - steps["t"][0] + 1 / 75)
    # the end-of-run window: from END_WINDOW before the reference's end to the first rest
    end = summary["end_of_run"]["steer_velocity_max_abs"]
    assert end is not None and end <= summary["bounds"]["steer_velocity_max_abs"]


def test_a_truncated_record_keeps_its_first_steps(monkeypatch):
    from conftest import run_in_sim

    monkeypatch.setattr(run_steps, "WINDOW", 64)
    _, log, summary = run_in_sim("duo2", "line")
    keep = len(log) - 30
    t_last = log.steps["t"][keep - 1]
    log.truncate(keep, "a full disk")
    tally = log.steps.tally()
    assert tally.count == keep and tally.t_last == t_last and len(log.steps["t"]) == keep


def test_an_hours_reference_is_tabulated_in_bounded_memory_and_stays_exact(tmp_path):
    """The reference table has at most MAX_SEGMENTS intervals (an hour's: 52 MB at the 10 ms step, now 9.4 MB), and
    at the coarser step (55 ms) an hour of a repeated circle still matches the analytic reference to 1e-9 m (rad),
    2.2e-8 m near the profile's C2 joints (velocity 1.8e-6 m/s, acceleration 4.2e-4 m/s^2 there)."""
    from conftest import write_file

    from swmrctl.config import load_trajectory
    from swmrctl.reference_table import MAX_SEGMENTS, TabulatedReference
    from swmrctl.trajectory import build_reference

    path = write_file(tmp_path, "hour.yaml", "name: hour\npath: {type: circle, center: [0.0, 1.0], radius: 1.0, "
                      "start_angle_deg: -90, turns: 122.4}\norientation: {mode: tangent}\n"
                      "timing: {duration: 3600, profile: smooth, ramp: 3.0}\n")
    exact = build_reference(load_trajectory(str(path)))
    table = TabulatedReference(exact)
    assert table._coef.nbytes <= MAX_SEGMENTS * 18 * 8 and table.h == pytest.approx(3600 / MAX_SEGMENTS)
    t = np.concatenate([np.linspace(0.0, 3600.0, 2001), np.random.default_rng(0).uniform(0, 3600, 2000)])
    for got, want, tol in zip(table.sample(t), exact.sample(t), (1e-9, 1e-8, 1e-7)):
        np.testing.assert_allclose(got, want, rtol=0, atol=tol)
    # at the smooth profile's C2 joints (3 s from either end, not on the coarser grid): O(h^3 jerk)
    t = np.concatenate([np.linspace(2.8, 3.2, 2001), np.linspace(3596.8, 3597.2, 2001)])
    for got, want, tol in zip(table.sample(t), exact.sample(t), (3e-8, 3e-6, 1e-3)):
        np.testing.assert_allclose(got, want, rtol=0, atol=tol)


def test_a_run_with_an_event_every_step_keeps_its_first_and_last_events_in_bounded_memory(monkeypatch):
    """An hour whose solver fails at every step has 270 000 events: the log keeps the first and the last
    EVENTS_KEPT and one event that counts those between (the summary's `events`), in memory that does not grow."""
    import tracemalloc
    from types import SimpleNamespace

    from swmrctl.run import loop

    def events_of(steps: int):
        log = loop.RunLog(1 / 75)
        monkeypatch.setattr(log.steps, "add", lambda *args: (0.0, 0.0))  # the events only
        tracemalloc.start()
        try:
            for k in range(steps):
                log.add(SimpleNamespace(t=k / 75, info=SimpleNamespace(events=[f"solver failed ({k % 7})"])), False)
            grown = tracemalloc.get_traced_memory()[0]
        finally:
            tracemalloc.stop()
        return log, grown

    few, _ = events_of(300)
    assert few.events == [(k / 75, f"solver failed ({k % 7})") for k in range(300)]
    small, small_memory = events_of(3 * loop.EVENTS_KEPT)
    log, memory = events_of(60_000)
    kept = loop.EVENTS_KEPT
    events = log.events
    assert len(events) == 2 * kept + 1 and events[:kept] == [(k / 75, f"solver failed ({k % 7})") for k in range(kept)]
    assert events[-1] == (59_999 / 75, f"solver failed ({59_999 % 7})")
    t, gap = events[kept]
    assert gap.startswith(f"{60_000 - 2 * kept} events left out") and t == kept / 75
    assert memory - small_memory < 50_000, (small_memory, memory)

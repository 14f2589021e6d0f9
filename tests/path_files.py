"""Samples CSVs as planners, recorders and spreadsheets write them (used by test_references.py): each function
writes a trajectory file and its CSV into a folder and returns the trajectory file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml


def rest_to_rest(t: np.ndarray, duration: float) -> np.ndarray:
    """s(t) from 0 to 1 over `duration`, at rest at both ends: (1 - cos(π t / T)) / 2."""
    return (1 - np.cos(np.pi * np.clip(t / duration, 0.0, 1.0))) / 2


def _write(folder: Path, name: str, header: str, rows: np.ndarray, digits: int, trajectory: dict) -> Path:
    lines = [header] + [",".join(f"{v:.{digits}f}" for v in row) for row in rows]
    (folder / f"{name}.csv").write_text("\n".join(lines) + "\n")
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"name": name, "path": {"type": "samples", "file": f"{name}.csv"}, **trajectory}))
    return path


def coarse_slalom(folder: Path, rate_hz: float = 2.0, duration: float = 8.0) -> Path:
    """A slalom 1.6 m long, 0.15 m wide, sampled at `rate_hz` with its own times and heading (t,x,y,theta)."""
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate_hz)
    s = rest_to_rest(t, duration)
    rows = np.column_stack([t, 1.6 * s, 0.15 * np.sin(2 * np.pi * s), 0.2 * np.sin(np.pi * s)])
    return _write(folder, "slalom-2hz", "t,x,y,theta", rows, 6, {})


def rounded_lemniscate(folder: Path, rate_hz: float = 20.0, duration: float = 14.0) -> Path:
    """A figure eight 0.8 m wide at `rate_hz`, positions rounded to 1 mm, headers time,x,y: the heading from a fixed
    orientation."""
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate_hz)
    phi = -np.pi / 2 + 2 * np.pi * rest_to_rest(t, duration)
    denominator = 1 + np.sin(phi) ** 2
    rows = np.column_stack([t, 0.4 * np.cos(phi) / denominator, 0.4 * np.sin(phi) * np.cos(phi) / denominator])
    return _write(folder, "lemniscate-mm", "time,x,y", np.round(rows, 3), 3,
                  {"orientation": {"mode": "fixed", "offset": 0.3}})


def noisy_recording(folder: Path, seed: int = 0, duration: float = 10.0) -> Path:
    """An arc of 1.5 m recorded at 50 Hz with 2 mm of noise on x and y and 5 mrad on the heading (t,x,y,yaw)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + 1e-9, 0.02)
    s = rest_to_rest(t, duration)
    rows = np.column_stack([t, 1.5 * np.sin(s), 1.5 * (1 - np.cos(s)), 0.5 * s])
    rows[:, 1:3] += rng.normal(0.0, 0.002, (len(t), 2))
    rows[:, 3] += rng.normal(0.0, 0.005, len(t))
    return _write(folder, "recording-50hz", "t,x,y,yaw", rows, 5, {"smoothing": {"tolerance": 0.01}})


def corner_polyline(folder: Path, cell: float = 0.1) -> Path:
    """A grid planner's path: cells of `cell` metres, two 90° turns (x,y only), timed by the fastest profile."""
    legs = [np.array([[x, 0.0] for x in np.arange(0.0, 0.8 + 1e-9, cell)]),
            np.array([[0.8, y] for y in np.arange(cell, 0.6 + 1e-9, cell)]),
            np.array([[0.8 + x, 0.6] for x in np.arange(cell, 0.6 + 1e-9, cell)])]
    return _write(folder, "corners", "x,y", np.concatenate(legs), 3,
                  {"orientation": {"mode": "fixed"}, "timing": {"profile": "fastest"},
                   "smoothing": {"tolerance": 0.01}})


FILES = {"slalom-2hz": coarse_slalom, "lemniscate-mm": rounded_lemniscate, "recording-50hz": noisy_recording,
         "corners": corner_polyline}

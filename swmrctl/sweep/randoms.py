"""Random robots and trajectories for a sweep, reproducible from their seeds (numpy's PCG64).

A random robot has 2 to 8 steerable wheels on a jittered polygon (two wheels: front and back), none closer to
another than two wheels' sizes, caster offsets 0 to 0.08 m, and wheel radii, velocity, acceleration and
steering limits and a control rate in the ranges of built swerve bases; it is valid by the robot-file checks.

A random trajectory is made for the robot it runs on: its path type and orientation mode cycle through every
one the trajectory file has (circle, slalom, lemniscate, line, waypoints, samples; tangent, inward, outward,
fixed, rate), its size is drawn in `size`, and its duration is the robot's shortest feasible one
(feasible.shortest_duration) times a factor in [1, 1.5], or, for a share `infeasible` of them, 0.5 to 0.8
times the shortest duration the bounds allow without margin: too fast for the robot (the row says which).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PATH_TYPES = ("circle", "slalom", "lemniscate", "line", "waypoints", "samples")
ORIENTATION_MODES = ("tangent", "inward", "outward", "fixed", "rate")
RATES_HZ = (50, 75, 100)
ATTEMPTS = 50  # draws before a random robot or trajectory gives up (never reached in practice)


def _r(value: float, digits: int = 4) -> float:
    return round(float(value), digits)


def random_robot(rng: np.random.Generator, wheels: tuple[int, int], name: str) -> dict:
    """The data of a random robot file with wheels[0] to wheels[1] wheels."""
    from ..config import robot_from_dict

    n = int(rng.integers(wheels[0], wheels[1] + 1))
    for _ in range(ATTEMPTS):
        d = _r(rng.uniform(0.0, 0.08))
        r = _r(rng.uniform(0.05, 0.125))
        footprint = 2 * (d + r) + 0.03  # two wheels' modules side by side
        if n == 2:
            half = rng.uniform(0.2, 0.45)
            points = np.array([[half, rng.uniform(-0.05, 0.05)], [-half, rng.uniform(-0.05, 0.05)]])
        else:
            radius = max(rng.uniform(0.25, 0.6), footprint / (2 * math.sin(math.pi / n)) * 1.1)
            angles = 2 * math.pi * np.arange(n) / n + rng.uniform(-0.25, 0.25, n) * math.pi / n
            angles[0] = 0.0  # wheel 1, the coordinating wheel, at the front
            stretch = rng.uniform(1.0, 1.5)  # longer than wide, or round
            points = np.column_stack([stretch * radius * np.cos(angles), radius * np.sin(angles)])
        gaps = [math.dist(p, q) for i, p in enumerate(points) for q in points[:i]]
        if min(gaps) >= footprint:
            break
    else:
        raise RuntimeError(f"no random {n}-wheel layout in {ATTEMPTS} draws")
    data = {
        "name": name,
        "wheels": [{"x": _r(x), "y": _r(y)} for x, y in points],
        "caster_offset": d,
        "wheel_radius": r,
        "limits": {"drive_velocity": _r(rng.uniform(0.6, 1.5), 3), "drive_acceleration": _r(rng.uniform(0.3, 1.2), 3),
                   "steer_velocity": _r(rng.uniform(1.5, 4.0), 3)},
        "control": {"rate_hz": int(rng.choice(RATES_HZ))},
    }
    robot_from_dict(data, name)  # valid by the robot-file checks (raises ConfigError otherwise: a bug here)
    return data


@dataclass
class RandomTrajectory:
    data: dict  # the trajectory file's data
    samples: str | None  # the samples CSV's text, for a `samples` path (data's path.file names it)
    feasible: bool  # drawn within the robot's bounds (False: drawn too fast on purpose)


def _path(rng: np.random.Generator, kind: str, size: float, csv_name: str) -> tuple[dict, str | None]:
    if kind == "circle":
        return {"type": "circle", "center": [0.0, 0.0], "radius": _r(size / 2),
                "start_angle_deg": _r(rng.uniform(-180, 180), 2),
                "turns": _r(rng.choice([-1, 1]) * rng.uniform(0.3, 1.0), 3)}, None
    if kind == "slalom":
        return {"type": "slalom", "start": [0.0, 0.0], "heading_deg": _r(rng.uniform(-180, 180), 2),
                "length": _r(2 * size), "amplitude": _r(rng.uniform(0.05, 0.3) * size),
                "periods": _r(rng.uniform(0.5, 2.0), 3)}, None
    if kind == "lemniscate":
        return {"type": "lemniscate", "center": [0.0, 0.0], "size": _r(size * 0.7),
                "loops": _r(rng.choice([0.5, 1.0]), 2)}, None
    if kind == "line":
        angle = rng.uniform(-math.pi, math.pi)
        length = size * rng.uniform(1.0, 2.0)
        return {"type": "line", "from": [0.0, 0.0], "to": [_r(length * math.cos(angle)), _r(length * math.sin(angle))]}, None
    if kind == "waypoints":
        heading, point, points = rng.uniform(-math.pi, math.pi), np.zeros(2), [[0.0, 0.0]]
        for _ in range(int(rng.integers(3, 7))):
            heading += rng.uniform(-math.pi / 2, math.pi / 2)
            point = point + rng.uniform(0.3, 0.6) * size * np.array([math.cos(heading), math.sin(heading)])
            points.append([_r(point[0]), _r(point[1])])
        return {"type": "waypoints", "points": points}, None
    # samples: a smooth planar curve, recorded at 20 Hz over 10 s (retimed by the file's timing)
    t = np.linspace(0.0, 10.0, 201)
    s = t / 10.0
    k = rng.uniform(0.5, 1.0, 2)
    phase = rng.uniform(-math.pi, math.pi, 2)
    x = size * (s + 0.05 * np.sin(2 * math.pi * k[0] * s + phase[0]) - 0.05 * math.sin(phase[0]))  # x' > 0
    y = size * 0.12 * (np.sin(2 * math.pi * k[1] * s + phase[1]) - math.sin(phase[1]))
    theta = 0.5 * np.sin(math.pi * s)
    rows = ["t,x,y,theta"] + [f"{a:.3f},{b:.9f},{c:.9f},{e:.9f}" for a, b, c, e in zip(t, x, y, theta)]
    return {"type": "samples", "file": csv_name}, "\n".join(rows) + "\n"


def _orientation(rng: np.random.Generator, mode: str, size: float) -> dict:
    if mode in ("inward", "outward"):
        angle = rng.uniform(-math.pi, math.pi)
        far = size * rng.uniform(1.5, 2.5)  # off the path, which stays within about 2·size of its start
        return {"mode": mode, "center": [_r(far * math.cos(angle)), _r(far * math.sin(angle))]}
    if mode == "rate":
        return {"mode": "rate", "rate": 0.1}  # rewritten with the duration: a total turn, not a rate
    return {"mode": mode, "offset": _r(rng.uniform(-math.pi, math.pi), 3)}


def random_trajectory(rng: np.random.Generator, robot, index: int, name: str, size: tuple[float, float],
                      infeasible: float, csv_name: str, base_dir=None, longest: float = 30.0) -> RandomTrajectory:
    """A random trajectory for `robot` (a RobotConfig): path type and orientation mode by `index` (so that
    every one comes up), everything else drawn from `rng`; drawn again while its duration exceeds `longest`."""
    from ..config import ConfigError, trajectory_from_dict
    from ..trajectory import build_reference
    from .feasible import shortest_duration

    kind = PATH_TYPES[index % len(PATH_TYPES)]
    mode = ORIENTATION_MODES[(index + index // len(PATH_TYPES)) % len(ORIENTATION_MODES)]
    too_fast = bool(rng.uniform() < infeasible)
    for _ in range(ATTEMPTS):
        scale = float(rng.uniform(*size))
        path, samples = _path(rng, kind, scale, csv_name)
        orientation = _orientation(rng, mode, scale)
        turn = _r(rng.choice([-1, 1]) * rng.uniform(0.5, 3.0), 3)  # rad over the trajectory (mode rate)
        ramp = float(rng.uniform(0.2, 0.4))  # of the duration: a pure time scaling keeps it
        stretch = float(rng.uniform(1.0, 1.5) if not too_fast else rng.uniform(0.5, 0.8))

        def config(duration: float):
            orient = dict(orientation, rate=_r(turn / duration, 6)) if mode == "rate" else orientation
            data = {"name": name, "path": path, "orientation": orient,
                    "timing": {"duration": _r(duration, 3), "profile": "smooth", "ramp": _r(ramp * duration, 3)}}
            return data, trajectory_from_dict(data, name, base_dir=base_dir)

        try:
            if samples is not None:
                (base_dir / csv_name).write_text(samples)
            _, cfg = config(10.0)
            reference = build_reference(cfg)
            bare = shortest_duration(robot, reference, margin=1.0)  # the bounds met exactly
            duration = max((bare if too_fast else shortest_duration(robot, reference)) * stretch, 2.0)
            data, cfg = config(duration)
            build_reference(cfg)
        except ConfigError:
            continue  # an inward centre on the path, say: draw again
        if duration <= longest:
            return RandomTrajectory(data, samples, duration >= bare)
    raise RuntimeError(f"no random {kind} trajectory with orientation {mode} of at most {longest:g} s in {ATTEMPTS} draws")

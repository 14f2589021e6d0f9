"""A path received by `swmrctl serve` (a nav_msgs/Path, as plain numbers): checked, then turned into a trajectory
file and its samples CSV, which the run folder keeps and the tracker follows as any trajectory file's.

Poses stamped with strictly increasing times are a *timed* path (its times relative to the first pose); poses
whose stamps are all equal (or all zero) a *geometric* one, timed along its length at `hardware.serve.speed` and
`angular_speed` with the trajectory file's smooth profile. Anything else, and any pose that is not a finite
planar pose, is rejected with the reason (PathRejected): the robot stays at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path as FilePath

import numpy as np

from ..config.samples import MAX_ROWS
from ..config.values import COORDINATE, DURATION

# A geometric path is timed by swmrctl: False, with the `smooth` profile at hardware.serve.speed and
# angular_speed; True, with the fastest profile the wheels allow (`timing: {profile: fastest}` of the
# trajectory file, where that profile exists).
FASTEST_GEOMETRIC_TIMING = False
MIN_SAMPLES = 4  # the samples CSV's least number of rows
SAME_POSE = 1e-6  # m (and rad): consecutive poses of a geometric path closer than this are one pose


class PathRejected(ValueError):
    """The path cannot be followed; the message says why (it goes into the status's `reason`)."""


@dataclass(frozen=True)
class PathInput:
    """A received path: its frame, its header stamp [s], and per pose the stamp [s] and (x, y, quaternion)."""

    frame_id: str
    stamp: float
    times: np.ndarray  # (m,) the poses' stamps [s]
    positions: np.ndarray  # (m, 3) x, y, z [m]
    orientations: np.ndarray  # (m, 4) quaternion x, y, z, w

    @property
    def empty(self) -> bool:
        return len(self.times) == 0


@dataclass(frozen=True)
class CheckedPath:
    """A path fit to follow: its poses (x, y, theta) in `frame_id`, its sample times, whether it was timed."""

    frame_id: str
    stamp: float
    poses: np.ndarray  # (m, 3)
    times: np.ndarray  # (m,) from 0: the path's own (timed) or swmrctl's (geometric)
    timed: bool
    duration: float  # s: the reference's duration
    ramp: float = 0.0  # s: a geometric path's smooth start and end

    def samples_csv(self) -> str:
        rows = ["t,x,y,theta"] + [",".join(repr(float(v)) for v in (t, *pose))
                                  for t, pose in zip(self.times, self.poses)]
        return "\n".join(rows) + "\n"

    def trajectory(self, name: str, samples_file: str) -> dict:
        """The trajectory file's data: a samples path; a geometric path with its timing."""
        # through the path's poses exactly: its last pose is the goal the planner asked for (a smoothed samples
        # path may leave a given point by its tolerance, the end too)
        data = {"name": name, "path": {"type": "samples", "file": samples_file}, "smoothing": {"tolerance": 0.0}}
        if not self.timed:
            data["timing"] = ({"profile": "fastest"} if FASTEST_GEOMETRIC_TIMING
                              else {"duration": self.duration, "profile": "smooth", "ramp": self.ramp})
        return data

    def write(self, folder: FilePath, name: str) -> tuple[FilePath, dict]:
        """The samples CSV into `folder`; returns it and the trajectory file's data that names it."""
        csv = folder / "path.csv"
        csv.write_text(self.samples_csv())
        return csv, self.trajectory(name, csv.name)


def yaw(q: np.ndarray) -> np.ndarray:
    """The heading of each quaternion (x, y, z, w), normalised first."""
    x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def check_path(path: PathInput, frames: tuple[str, ...], speed: float, angular_speed: float,
               acceleration: float = math.inf) -> CheckedPath:
    """The path, checked (PathRejected otherwise): frame among `frames`, at least two finite poses, stamps
    strictly increasing (timed) or all equal (geometric: timed at `speed` m/s and `angular_speed` rad/s, its
    ramps long enough that the path's own acceleration stays within half of `acceleration` m/s^2)."""
    m = len(path.times)
    if m == 1:
        raise PathRejected("the path has one pose: a path needs two or more (an empty path stops the robot)")
    if path.frame_id not in frames:
        raise PathRejected(f"unknown frame '{path.frame_id}' in header.frame_id: paths are accepted in "
                           f"{' or '.join(repr(f) for f in frames)}")
    for k in range(m):
        values = np.r_[path.times[k], path.positions[k], path.orientations[k]]
        if not np.all(np.isfinite(values)):
            raise PathRejected(f"pose {k} has a value that is not finite")
        if not all(float(v) in COORDINATE for v in path.positions[k, :2]):
            raise PathRejected(f"pose {k}: x and y must be in {COORDINATE}")
        if np.linalg.norm(path.orientations[k]) < 1e-6:
            raise PathRejected(f"pose {k}: its orientation is the zero quaternion, not a rotation")
    poses = np.column_stack([path.positions[:, :2], yaw(path.orientations)])
    steps = np.diff(path.times)
    if np.all(steps > 0):
        return _timed(path, poses)
    if np.all(steps == 0):
        return _geometric(path, poses, speed, angular_speed, acceleration)
    k = int(np.flatnonzero(steps <= 0)[0]) + 1
    raise PathRejected(f"the poses' stamps must increase strictly (a timed path) or all be equal (a geometric "
                       f"path); pose {k} is stamped {path.times[k]:.9g} s after {path.times[k - 1]:.9g} s")


def _timed(path: PathInput, poses: np.ndarray) -> CheckedPath:
    times = path.times - path.times[0]
    duration = float(times[-1])
    if duration not in DURATION:
        raise PathRejected(f"the path's stamps span {duration:g} s, not in {DURATION}")
    if np.all(np.abs(poses - poses[0]) <= SAME_POSE):
        raise PathRejected("every pose of the path is the same: there is no motion to follow")
    times, poses = _at_least(MIN_SAMPLES, times, poses)
    return CheckedPath(path.frame_id, path.stamp, poses, times, True, duration)


def _geometric(path: PathInput, poses: np.ndarray, speed: float, angular_speed: float,
               acceleration: float) -> CheckedPath:
    theta = np.unwrap(poses[:, 2])
    poses = np.column_stack([poses[:, :2], theta])
    # Consecutive copies of one pose are one pose.
    step = np.abs(np.diff(poses, axis=0))
    keep = np.r_[True, np.max(step, axis=1) > SAME_POSE]
    poses = poses[keep]
    if len(poses) < 2:
        raise PathRejected("every pose of the path is the same: there is no motion to follow")
    # Each segment takes as long as its length at `speed` or its turn at `angular_speed`, whichever is longer.
    segment = np.maximum(np.hypot(*np.diff(poses[:, :2], axis=0).T) / speed,
                         np.abs(np.diff(poses[:, 2])) / angular_speed)
    times = np.r_[0.0, np.cumsum(segment)]
    cruise = float(times[-1])
    # The smooth profile's ramps take the time they add (at cruise speed in between): the trajectory file's
    # default min(3 s, duration/4), or longer, so that its peak acceleration (1.5 speed / ramp) is at most half
    # the drives' bound; a path too short to reach its cruise speed is two ramps.
    ramp = max(3.0 if cruise >= 9.0 else cruise / 3.0, 3.0 * speed / acceleration)
    duration = max(cruise + ramp, 2.0 * ramp)
    if duration not in DURATION:
        raise PathRejected(f"the path takes {duration:g} s at hardware.serve.speed {speed:g} m/s, not in {DURATION}")
    times, poses = _at_least(MIN_SAMPLES, times, poses)
    return CheckedPath(path.frame_id, path.stamp, poses, times, False, duration, ramp)


def _at_least(count: int, times: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses interpolated linearly between the given ones until there are `count` (a path of 2 or 3 poses), or
    thinned evenly to the samples CSV's most rows."""
    m = len(times)
    if m > MAX_ROWS:
        pick = np.unique(np.linspace(0, m - 1, MAX_ROWS).round().astype(int))
        return times[pick], poses[pick]
    if m >= count:
        return times, poses
    fine = np.linspace(times[0], times[-1], count)
    fine = np.unique(np.r_[times, fine[1:-1]])
    return fine, np.column_stack([np.interp(fine, times, poses[:, j]) for j in range(3)])


def start_problem(first: np.ndarray, robot: np.ndarray, distance: float, angle: float) -> str | None:
    """Why a path whose first pose is `first` does not start at the robot's pose (None: it does)."""
    off = math.hypot(first[0] - robot[0], first[1] - robot[1])
    turn = abs(math.remainder(first[2] - robot[2], 2 * math.pi))
    if off <= distance and turn <= angle:
        return None
    return (f"the path does not start at the robot: its first pose is {off:.3f} m and {turn:.3f} rad from the "
            f"robot's pose ({robot[0]:.3f}, {robot[1]:.3f}, {robot[2]:.3f}); hardware.serve.start_distance "
            f"{distance:g} m, start_angle {angle:g} rad")

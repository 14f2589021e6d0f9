"""The reference pose nearest the base, in the metric (x, y, l theta): the catch-up's (stop_planner.CatchUp) and
the join's at the NMPC's activation (fsm._join_reference)."""

from __future__ import annotations

import math

import numpy as np

JOIN_GRID = 0.01  # s: the grid on which the reference pose nearest the base is searched when the NMPC takes over
JOIN_CHUNK = 256  # grid points sampled at a time
JOIN_RISE = 0.02  # m: the nearest pose is the first minimum the distance rises this far above (in the metric)


def pose_distances(poses: np.ndarray, pose: np.ndarray, heading_weight: float) -> np.ndarray:
    """Distances of the poses (rows x, y, theta) from `pose` in the metric (x, y, l theta), l = heading_weight."""
    turn = np.remainder(poses[:, 2] - pose[2] + math.pi, 2.0 * math.pi) - math.pi
    return np.sqrt((poses[:, 0] - pose[0]) ** 2 + (poses[:, 1] - pose[1]) ** 2 + (heading_weight * turn) ** 2)


def nearest_ahead(sample, duration: float, pose: np.ndarray, clock: float,
                  heading_weight: float) -> tuple[float, float, float]:
    """(the first reference time t >= clock at which the distance of the reference pose from `pose` has a minimum,
    that distance, the distance at clock), in the metric (x, y, l theta) of pose_distances. The first
    minimum, not the nearest pose of the whole reference: a path that comes back past its start (a loop) is not
    skipped. The reference is searched on a JOIN_GRID grid, JOIN_CHUNK points at a time, until the distance has risen
    JOIN_RISE above its least value or the reference ends."""
    clock = min(max(clock, 0.0), duration)
    best_t, best, first = clock, np.inf, None
    start = clock
    while start <= duration:
        times = np.minimum(start + JOIN_GRID * np.arange(JOIN_CHUNK), duration)
        d = pose_distances(sample(times)[0], pose, heading_weight)
        if first is None:
            first = float(d[0])
        low = np.minimum.accumulate(np.minimum(d, best))
        risen = np.nonzero(d > low + JOIN_RISE)[0]
        upto = int(risen[0]) if risen.size else d.size
        if upto > 0:
            i = int(np.argmin(d[:upto]))
            if d[i] < best:
                best_t, best = float(times[i]), float(d[i])
        if risen.size or times[-1] >= duration:
            break
        start = float(times[-1]) + JOIN_GRID
    return best_t, best, first

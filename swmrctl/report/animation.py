"""animation.gif: the robot, its wheels and its ICR following the reference, one frame per ~0.1 s of the run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from rich.progress import Progress

from .figures import (
    REFERENCE_COLOUR, REFERENCE_ZORDER, SINGLE_RUN_COLOUR, STATE_COLOURS, figure_title, new_figure, plane_limits,
    setup_plane, snapshot, wheel_colour,
)
from .run import Run

FPS = 10
MAX_FRAMES = 200


def frame_indices(run: Run) -> np.ndarray:
    """Steps shown: real time at FPS when that fits in MAX_FRAMES, evenly thinned (so faster) otherwise."""
    duration = float(run.t[-1] - run.t[0])
    count = min(MAX_FRAMES, math.floor(duration * FPS) + 1)
    return np.unique(np.linspace(0, len(run.t) - 1, max(count, 2)).round().astype(int))


def write_animation(run: Run, path: Path, progress: Progress) -> Path:
    xlim, ylim = plane_limits([run])
    aspect = (xlim[1] - xlim[0]) / (ylim[1] - ylim[0])
    # A fixed layout: a layout engine would be re-solved (one more full draw) for every frame.
    figure = new_figure(layout=None, figsize=(6.4, float(np.clip(5.5 / aspect, 2.5, 5.5)) + 1.0))
    ax = figure.add_axes((0.11, 0.1, 0.86, 0.8))
    setup_plane(ax, xlim, ylim)
    figure.suptitle(figure_title("Tracking", [run]), fontsize="small")

    ax.plot(run.columns["x_ref"], run.columns["y_ref"], color=REFERENCE_COLOUR, linestyle="--", linewidth=1.2,
            label="reference", zorder=REFERENCE_ZORDER)
    (trail,) = ax.plot([], [], color=SINGLE_RUN_COLOUR, linewidth=1.5, label="actual")
    (reference_point,) = ax.plot([], [], marker="o", color=REFERENCE_COLOUR, markersize=5, label="reference now")
    (outline,) = ax.fill([], [], facecolor=SINGLE_RUN_COLOUR, alpha=0.1, edgecolor=SINGLE_RUN_COLOUR)
    (heading,) = ax.plot([], [], color=SINGLE_RUN_COLOUR, linewidth=1.0)
    casters = [ax.plot([], [], color="0.35", linewidth=0.8)[0] for _ in range(run.n_wheels)]
    wheels = [ax.plot([], [], color=wheel_colour(i), linewidth=3.5, solid_capstyle="butt")[0]
              for i in range(run.n_wheels)]
    rays = [ax.plot([], [], color="black", linewidth=0.5, alpha=0.6)[0] for _ in range(run.n_wheels)]
    (icr,) = ax.plot([], [], marker="x", color="black", markersize=7, linestyle="none", label="ICR")
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize="small",
                    bbox={"boxstyle": "round", "edgecolor": "0.6"})
    ax.legend(loc="lower right", fontsize="x-small")

    def draw(index: int):
        shot = snapshot(run, index)
        trail.set_data(run.columns["x"][: index + 1], run.columns["y"][: index + 1])
        # The reference pose now: a dot with a tick along θ_ref, as long as the robot's heading tick.
        reference = np.array([run.columns["x_ref"][index], run.columns["y_ref"][index]])
        theta_ref = run.columns["theta_ref"][index]
        tick = np.hypot(*(shot.heading - shot.base)) * np.array([np.cos(theta_ref), np.sin(theta_ref)])
        reference_point.set_data(*np.transpose([reference, reference + tick]))
        reference_point.set_markevery([0])
        outline.set_xy(shot.footprint)
        heading.set_data(*np.transpose([shot.base, shot.heading]))
        for i in range(run.n_wheels):
            casters[i].set_data(*np.transpose([shot.joints[i], shot.wheel_centres[i]]))
            wheels[i].set_data(*shot.wheel_ends[i].T)
            rays[i].set_data(*(np.transpose([shot.icr, shot.wheel_centres[i]]) if shot.icr is not None else ([], [])))
        icr.set_data(*(([shot.icr[0]], [shot.icr[1]]) if shot.icr is not None else ([], [])))
        state = run.state[index]
        clock.set_text(f"t = {run.t[index]:5.2f} s   {state}")
        clock.get_bbox_patch().set_facecolor(STATE_COLOURS[state])

    frames = frame_indices(run)
    task = progress.add_task(f"animation {run.name}", total=len(frames))
    animation = FuncAnimation(figure, draw, frames=frames, cache_frame_data=False)
    animation.save(path, writer=PillowWriter(fps=FPS), dpi=80,
                   progress_callback=lambda done, total: progress.update(task, completed=done + 1))
    return path

"""The paper's figures (Figs. 5–9) from recorded runs, as matplotlib Figures on the Agg canvas.

Builders return the Figure so tests can read its artists; nothing goes through pyplot, so no global state
and no GUI backend is touched. Colours are defined once here: wheel i has the same colour in every figure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from ..interfaces import State
from ..run.log_schema import deadline_misses
from .run import Run
from .timeline import (  # noqa: F401  (ICR_INFINITY_COLOUR, KAPPA_INFINITY, STATE_COLOURS, icr_at_infinity: for readers)
    ICR_INFINITY_COLOUR, KAPPA_INFINITY, PERIOD_STYLE, STATE_COLOURS, STRIP_HEIGHT, ablation, add_strip, icr_at_infinity,
    icr_legend_handles, mark_safety_stop, shade_icr, state_legend_handles, state_strip, wheel_names,
)
# An ICR further than this from the base gets no marker and no rays in the plane (log.csv's cells are empty
# beyond log_schema.ICR_AT_INFINITY) [m].
ICR_DRAW_DISTANCE = 10.0

WHEEL_COLOURS = colormaps["tab10"].colors
RUN_COLOURS = colormaps["Dark2"].colors
SINGLE_RUN_COLOUR = "0.15"
REFERENCE_COLOUR = "0.5"
REFERENCE_ZORDER = 2.5
BOUND_STYLE = {"linestyle": "--", "linewidth": 1.0, "color": "0.3"}
TRUE_POSE_STYLE = {"linestyle": (0, (1.5, 1.5)), "linewidth": 1.2}  # the true pose, beside the one fed back

TIME_LABEL = "time [s]"
PLANE_SNAPSHOTS = 8


def wheel_colour(i: int):
    """Colour of wheel i+1 (0-based i); more than ten wheels reuse the palette."""
    return WHEEL_COLOURS[i % len(WHEEL_COLOURS)]


def run_colour(k: int):
    return RUN_COLOURS[k % len(RUN_COLOURS)]


def new_figure(layout: str | None = "constrained", **kwargs) -> Figure:
    figure = Figure(layout=layout, **kwargs)
    FigureCanvasAgg(figure)
    return figure


def figure_title(what: str, runs: list[Run]) -> str:
    """'what — robot …, trajectory …, solver …, target … (its settings)', listing each distinct value once."""
    def distinct(key: str) -> str:
        return ", ".join(dict.fromkeys(getattr(run, key) for run in runs))
    return (f"{what} — robot {distinct('robot')}, trajectory {distinct('trajectory')}, solver {distinct('solver')}\n"
            f"target {'; '.join(dict.fromkeys(run.setting for run in runs))}")


def _draw_bounds(ax: Axes, bounds: tuple[float, float]) -> None:
    """Dashed bounds, after the data: autoscaling can leave a bound on the axes' edge, where it is not seen."""
    for value in bounds:
        ax.axhline(value, gid="bound", **BOUND_STYLE)
    low, high = ax.get_ylim()
    pad = 0.05 * (high - low)
    ax.set_ylim(min(low, bounds[0] - pad), max(high, bounds[1] + pad))


def _bound_handle() -> Line2D:
    return Line2D([], [], label="bound", **BOUND_STYLE)


def _moving_interval(run: Run) -> tuple[float, float] | None:
    moving = np.flatnonzero(run.state == State.MOVING.value)
    return (float(run.t[moving[0]]), float(run.t[moving[-1]])) if len(moving) else None


# --- Fig. 1: wheel velocities (paper Figs. 5, 7, 9) ------------------------------------------------------


def wheel_velocities_figure(run: Run) -> Figure:
    """Driving and steering velocities commanded to every wheel, bounds dashed, the ICR at infinity shaded, the FSM
    state in a strip above; a run without Stopping (paper Fig. 7) says so and marks its safety stop."""
    figure = new_figure(figsize=(11, 7))
    grid = figure.add_gridspec(3, 1, height_ratios=[STRIP_HEIGHT, 3, 3])
    ax_drive = figure.add_subplot(grid[1])
    ax_steer = figure.add_subplot(grid[2], sharex=ax_drive)
    state_strip(add_strip(figure, grid[0], ax_drive), run)
    names = wheel_names(run)
    panels = (
        (ax_drive, "drive_velocity", "drive_velocity", r"driving velocity $v_i^W$ [m/s]"),
        (ax_steer, "steer_rate", "steer_velocity", r"steering velocity $\omega_i$ [rad/s]"),
    )
    for ax, column, limit, label in panels:
        shade_icr(ax, run)
        values = run.per_wheel(column)
        for i in range(run.n_wheels):
            ax.plot(run.t, values[:, i], color=wheel_colour(i), linewidth=1.2, label=names[i], gid="wheel")
        _draw_bounds(ax, run.limits[limit])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    ax_drive.tick_params(labelbottom=False)
    ax_steer.set_xlabel(TIME_LABEL)
    what = ablation(run)
    figure.suptitle(figure_title(f"Wheel velocities {what}".strip(), [run]))
    wheel_handles = [Line2D([], [], color=wheel_colour(i), label=names[i]) for i in range(run.n_wheels)]
    stop = mark_safety_stop([ax_drive, ax_steer], run)
    # Outside on the right: matplotlib's "outside upper" legends collide with the suptitle.
    figure.legend(handles=[*wheel_handles, _bound_handle(), *stop, *state_legend_handles([run]),
                           *icr_legend_handles(run)], loc="outside right center", frameon=False)
    return figure


# --- Fig. 2: NMPC inputs and tracking errors (paper Fig. 6) ---------------------------------------------

_INPUTS = (
    ("a", r"acceleration $a$ [m/s$^2$]", "drive_acceleration"),
    ("a_omega", r"angular accel. $a_\omega$ [rad/s$^2$]", None),
    ("omega1", r"steering vel. $\omega_1$ [rad/s]", None),
)
_ERRORS = (
    ("e_p", r"position error $e_p$ [m]"),
    ("e_theta", r"heading error $e_\theta$ [rad]"),
)


def inputs_errors_figure(runs: list[Run]) -> Figure:
    """Inputs u = (a, a_ω, ω1) on the left, errors e_p, e_θ on the right. One run: the FSM state in a strip above,
    the ICR at infinity shaded; several: one colour per run, dotted verticals where each run's Moving begins and
    ends."""
    overlay = len(runs) > 1
    figure = new_figure(figsize=(12, 7.5))
    top = 0 if overlay else 1  # the strip's row
    grid = figure.add_gridspec(6 + top, 2, height_ratios=[*([STRIP_HEIGHT] * top), *[1] * 6])
    rows = lambda a, b: slice(a + top, b + top)  # noqa: E731  (the data rows below the strip)
    first = figure.add_subplot(grid[rows(0, 2), 0])
    input_axes = [first, figure.add_subplot(grid[rows(2, 4), 0], sharex=first),
                  figure.add_subplot(grid[rows(4, 6), 0], sharex=first)]
    error_axes = [figure.add_subplot(grid[rows(0, 3), 1], sharex=first),
                  figure.add_subplot(grid[rows(3, 6), 1], sharex=first)]
    if not overlay:
        state_strip(add_strip(figure, grid[0, :], first), runs[0])
    panels = [(ax, column, label, bound) for ax, (column, label, bound) in zip(input_axes, _INPUTS)]
    panels += [(ax, column, label, None) for ax, (column, label) in zip(error_axes, _ERRORS)]

    for ax, column, label, bound in panels:
        for k, run in enumerate(runs):
            colour = run_colour(k) if overlay else SINGLE_RUN_COLOUR
            if overlay:
                moving = _moving_interval(run)
                for edge in moving or ():
                    ax.axvline(edge, color=colour, linestyle=":", linewidth=1.0, gid="moving-edge")
            else:
                shade_icr(ax, run)
            ax.plot(run.t, run.columns[column], color=colour, linewidth=1.2, label=run.name)
            if column in ("e_p", "e_theta") and run.truth_differs:
                e_p, e_theta = run.true_errors()
                ax.plot(run.t, e_p if column == "e_p" else e_theta, color=colour, gid="true-error",
                        **TRUE_POSE_STYLE)
        if bound:
            _draw_bounds(ax, runs[0].limits[bound])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in (*input_axes[:-1], error_axes[0]):
        ax.tick_params(labelbottom=False)
    for ax in (input_axes[-1], error_axes[-1]):
        ax.set_xlabel(TIME_LABEL)
    if overlay:
        start, end = min(run.t[0] for run in runs), max(run.t[-1] for run in runs)
        first.set_xlim(start, end)

    figure.suptitle(figure_title("NMPC inputs and tracking errors", runs))
    if overlay:
        handles = [Line2D([], [], color=run_colour(k), label=run.name) for k, run in enumerate(runs)]
        handles.append(Line2D([], [], color="0.3", linestyle=":", label="Moving begins / ends"))
    else:
        handles = [*state_legend_handles(runs), *icr_legend_handles(runs[0])]
    if any(run.truth_differs for run in runs):
        handles.append(Line2D([], [], color="0.3", label="errors of the true pose", **TRUE_POSE_STYLE))
    figure.legend(handles=[*handles, _bound_handle()], loc="outside lower center", ncols=len(handles) + 1,
                  frameon=False)
    return figure


# --- Fig. 3: the path in the plane with robot snapshots (paper Fig. 8) ---------------------------------


@dataclass(frozen=True)
class Snapshot:
    """The robot at one step, in the world frame [m]."""

    base: np.ndarray  # (x, y)
    heading: np.ndarray  # tip of a short arrow along θ
    joints: np.ndarray  # (n, 2) steering joints S_i
    footprint: np.ndarray  # (n, 2) the joints in order around the base, for the outline polygon
    wheel_centres: np.ndarray  # (n, 2) W_i = S_i + R(θ+β_i)(0, −d)
    wheel_ends: np.ndarray  # (n, 2, 2) each wheel as a segment of one diameter along θ+β_i
    icr: np.ndarray | None  # ICR, None when at infinity or undefined


def snapshot(run: Run, index: int) -> Snapshot:
    x, y, theta = (run.columns[key][index] for key in ("x", "y", "theta"))
    base = np.array([x, y])
    rotation = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    joints = base + run.wheels @ rotation.T
    wheel_angle = theta + run.per_wheel("beta")[index]
    rolling = np.column_stack([np.cos(wheel_angle), np.sin(wheel_angle)])
    centres = joints + run.caster_offset * np.column_stack([np.sin(wheel_angle), -np.cos(wheel_angle)])
    half = run.wheel_radius * rolling
    # Joints sorted by angle about their centroid give a simple polygon whatever the wheel numbering.
    offsets = run.wheels - run.wheels.mean(axis=0)
    order = np.argsort(np.arctan2(offsets[:, 1], offsets[:, 0]))
    icr = np.array([run.columns["icr_x"][index], run.columns["icr_y"][index]])
    extent = np.ptp(run.wheels, axis=0).max()
    return Snapshot(
        base=base,
        heading=base + 0.4 * extent * np.array([np.cos(theta), np.sin(theta)]),
        joints=joints,
        footprint=joints[order],
        wheel_centres=centres,
        wheel_ends=np.stack([centres - half, centres + half], axis=1),
        icr=icr if np.all(np.isfinite(icr)) and np.hypot(*(icr - base)) <= ICR_DRAW_DISTANCE else None,
    )


def snapshot_indices(run: Run, count: int) -> np.ndarray:
    """count steps evenly spaced in time over the motion (Starting to Stopping), or over the run if it never moved."""
    moving = np.flatnonzero(np.isin(run.state, (State.STARTING.value, State.MOVING.value, State.STOPPING.value)))
    first, last = (moving[0], moving[-1]) if len(moving) else (0, len(run.t) - 1)
    times = np.linspace(run.t[first], run.t[last], count)
    return np.unique(np.searchsorted(run.t, times).clip(first, last))


def draw_snapshot(ax: Axes, run: Run, index: int, outline_colour, icr_colour) -> None:
    shot = snapshot(run, index)
    ax.add_patch(Polygon(shot.footprint, closed=True, facecolor=outline_colour, alpha=0.08, edgecolor="none",
                         gid="footprint"))
    ax.add_patch(Polygon(shot.footprint, closed=True, fill=False, edgecolor=outline_colour, linewidth=1.0,
                         gid="footprint"))
    ax.plot(*np.transpose([shot.base, shot.heading]), color=outline_colour, linewidth=1.0)
    for i in range(run.n_wheels):
        ax.plot(*np.transpose([shot.joints[i], shot.wheel_centres[i]]), color="0.35", linewidth=0.8)
        ax.plot(*shot.wheel_ends[i].T, color=wheel_colour(i), linewidth=3.5, solid_capstyle="butt", gid="wheel")
    if shot.icr is not None:
        # The wheel axes meet at the ICR: thin lines from it to every wheel centre show the coordination.
        for centre in shot.wheel_centres:
            ax.plot(*np.transpose([shot.icr, centre]), color=icr_colour, linewidth=0.5, alpha=0.6, gid="icr-ray")
        ax.plot(*shot.icr, marker="x", markersize=6, color=icr_colour, linestyle="none", gid="icr")


def setup_plane(ax, xlim, ylim) -> None:
    """Axes of the plane: equal aspect, metres, light grid."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)


def plane_limits(runs: list[Run]) -> tuple[tuple[float, float], tuple[float, float]]:
    """(x, y) limits around the actual, true and reference paths plus the robot's reach; far ICRs are clipped, not
    followed, so a near-straight motion does not shrink the robot to a dot."""
    points = np.vstack([np.column_stack([run.columns[a], run.columns[b]])
                        for run in runs for a, b in (("x", "y"), ("x_ref", "y_ref"), ("x_true", "y_true"))
                        if a in run.columns])
    points = points[np.all(np.isfinite(points), axis=1)]
    reach = max(np.hypot(*run.wheels.T).max() + run.caster_offset + run.wheel_radius for run in runs)
    low, high = points.min(axis=0) - reach, points.max(axis=0) + reach
    margin = 0.08 * (high - low).max()
    return (low[0] - margin, high[0] + margin), (low[1] - margin, high[1] + margin)


def _plane_figsize(xlim: tuple[float, float], ylim: tuple[float, float]) -> tuple[float, float]:
    """Inches for an equal-aspect plot of these limits at most 12 x 7 in, plus room for labels and the legend:
    a fixed figure size would leave the axes either overflowing the legend or lost in white space."""
    aspect = (xlim[1] - xlim[0]) / (ylim[1] - ylim[0])
    width = min(12.0, 7.0 * aspect)
    return width + 4.2, width / aspect + 0.9


def path_figure(runs: list[Run]) -> Figure:
    """Reference and actual path, the robot at evenly spaced instants, and its ICR where finite."""
    xlim, ylim = plane_limits(runs)
    figure = new_figure(figsize=_plane_figsize(xlim, ylim))
    ax = figure.add_subplot()
    overlay = len(runs) > 1
    references = {}  # trajectory name -> index of the first run that tracks it
    for k, run in enumerate(runs):
        references.setdefault(run.trajectory, k)
    for trajectory, k in references.items():
        several = len(references) > 1
        # Above the actual path (zorder), so a reference tracked to the millimetre still shows, as dashes on it.
        ax.plot(runs[k].columns["x_ref"], runs[k].columns["y_ref"], linestyle="--", linewidth=1.5,
                color=run_colour(k) if several else REFERENCE_COLOUR,
                label=f"reference ({trajectory})" if several else "reference", gid="reference",
                zorder=REFERENCE_ZORDER)
    for k, run in enumerate(runs):
        colour = run_colour(k) if overlay else SINGLE_RUN_COLOUR
        truth = run.true_pose if run.truth_differs else None
        label = run.name if overlay else ("fed back (estimate)" if truth is not None else "actual")
        ax.plot(run.columns["x"], run.columns["y"], color=colour, linewidth=1.5, label=label, gid="actual")
        if truth is not None:  # where the robot really went, beside what the controller believed
            ax.plot(truth[:, 0], truth[:, 1], color=colour, label=f"{run.name} (true)" if overlay else "true",
                    gid="true", **TRUE_POSE_STYLE)
        for index in snapshot_indices(run, PLANE_SNAPSHOTS if not overlay else PLANE_SNAPSHOTS // 2 + 1):
            draw_snapshot(ax, run, index, outline_colour=colour, icr_colour=colour if overlay else "black")

    setup_plane(ax, xlim, ylim)
    figure.suptitle(figure_title("Path in the plane", runs))

    handles, _ = ax.get_legend_handles_labels()
    widest = max(runs, key=lambda run: run.n_wheels)
    handles += [Line2D([], [], color=wheel_colour(i), linewidth=3.5, label=name)
                for i, name in enumerate(wheel_names(widest))]
    handles += [Patch(facecolor="none", edgecolor="0.15", label="footprint (steering joints)"),
                Line2D([], [], color="0.15", linewidth=1.0, label="heading θ")]
    if any(line.get_gid() == "icr" for line in ax.lines):
        handles.append(Line2D([], [], color="black", marker="x", linestyle="none",
                              label=f"ICR, rays to wheel centres\n(within {ICR_DRAW_DISTANCE:g} m)"))
    figure.legend(handles=handles, loc="outside right center", frameon=False)
    return figure


# --- Fig. 4: control step time ---------------------------------------------------------------------------

_TIMINGS = (("step_ms", "control step time [ms]"), ("solve_ms", "solve time [ms]"))


def step_time_figure(runs: list[Run]) -> Figure:
    """Histograms of the control step's wall time (log-spaced bins, the control period drawn and the steps beyond
    it counted) and of its solve phase, p50 solid and p99 dashed; below, the step time over the run."""
    figure = new_figure(figsize=(11, 7))
    grid = figure.add_gridspec(2, 2, height_ratios=[1.2, 1])
    axes = [figure.add_subplot(grid[0, 0]), figure.add_subplot(grid[0, 1])]
    series = figure.add_subplot(grid[1, :])
    overlay = len(runs) > 1
    periods = {run.rate_hz: 1000 / run.rate_hz for run in runs}
    for ax, (column, label) in zip(axes, _TIMINGS):
        samples = [run.columns[column][np.isfinite(run.columns[column])] for run in runs]
        pooled = np.concatenate(samples)
        positive = pooled[pooled > 0]
        logarithmic = column == "step_ms" and len(positive) > 0
        if logarithmic:  # the period is tens of times the usual step: only a log axis shows both
            high = max(positive.max(), *periods.values()) * 1.1
            bins = np.geomspace(positive.min(), high, 60)
            ax.set_xscale("log")
        elif len(pooled):
            bins = np.histogram_bin_edges(pooled, bins=50)  # shared, so runs compare bin by bin
        for k, (run, times) in enumerate(zip(runs, samples)):
            if not len(times):
                continue
            colour = run_colour(k) if overlay else SINGLE_RUN_COLOUR
            p50, p99 = np.percentile(times, [50, 99])
            prefix = f"{run.name}: " if overlay else ""
            ax.hist(times[times > 0] if logarithmic else times, bins=bins, color=colour,
                    histtype="step" if overlay else "stepfilled", alpha=1.0 if overlay else 0.45, linewidth=1.2)
            ax.axvline(p50, color=colour, linewidth=1.5, label=f"{prefix}p50 = {p50:.2f} ms", gid="p50")
            ax.axvline(p99, color=colour, linewidth=1.5, linestyle="--", label=f"{prefix}p99 = {p99:.2f} ms",
                       gid="p99")
        if column == "step_ms":
            for rate, period in periods.items():
                misses = sum(deadline_misses(run.columns["step_ms"], 1 / run.rate_hz) for run in runs
                             if run.rate_hz == rate)
                ax.axvline(period, gid="period", label=f"period {period:.1f} ms: {misses} steps beyond",
                           **PERIOD_STYLE)
        if ax.lines:
            ax.legend(loc="upper right", fontsize="small")
        else:
            ax.text(0.5, 0.5, "no samples (the NMPC never ran)", transform=ax.transAxes, ha="center")
        ax.set_xlabel(label)
        ax.set_ylabel("control steps")
        ax.grid(alpha=0.3)
    for k, run in enumerate(runs):
        colour = run_colour(k) if overlay else SINGLE_RUN_COLOUR
        ax_times = run.columns["step_ms"]
        series.plot(run.t, ax_times, color=colour, linewidth=0.8, label=run.name if overlay else None, gid="step-series")
    for period in periods.values():
        series.axhline(period, gid="period", **PERIOD_STYLE)
    if any(np.nanmin(run.columns["step_ms"]) > 0 for run in runs if np.isfinite(run.columns["step_ms"]).any()):
        series.set_yscale("log")
    series.set_xlabel(TIME_LABEL)
    series.set_ylabel("control step time [ms]")
    series.grid(alpha=0.3)
    if overlay:
        series.legend(loc="upper right", fontsize="small")
    budgets = ", ".join(f"{period:.1f} ms ({rate:g} Hz)" for rate, period in periods.items())
    axes[0].set_title(f"control period {budgets}", fontsize="medium")
    axes[1].set_title("solve phase, Moving only", fontsize="medium")
    series.set_title("every step, in time; the period dash-dotted", fontsize="medium")
    figure.suptitle(figure_title("Control step time", runs))
    return figure

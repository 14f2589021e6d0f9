"""What the time plots share: the FSM state strip (opaque bands on axes of their own), the ICR-at-infinity shading
of the data axes, the control period and the safety stop, and the wheels' names.

The paper's colours: Starting and Stopping green alike (its Figs. 5, 7, 9: "the green area on the left / right"),
the ICR at infinity blue; the other states are ours.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..interfaces import State
from .run import Run

# |κ| below this puts the ICR more than 50 m away: drawn as "ICR at infinity" (the paper's blue area).
KAPPA_INFINITY = 0.02

STATE_COLOURS = {
    State.NOICR.value: "#e07b6f",
    State.READY.value: "#bdbdbd",
    State.STARTING.value: "#7cc47a",
    State.MOVING.value: "#ffffff",
    State.STOPPING.value: "#7cc47a",
}
SAFETY_STOP = "safety stop"  # a run without Stopping: its one Stopping step is the safety stop's, drawn as such
STATE_COLOURS_ABLATION = {SAFETY_STOP: "#c0392b"}
STATE_EDGE = "0.35"  # the strip's frame and the legend's patches: Moving is white
ICR_INFINITY_COLOUR = "#3f73d8"
ICR_INFINITY_ALPHA = 0.3
ICR_MIN_WIDTH = 0.005  # fraction of the time axis
PERIOD_STYLE = {"color": "#c0392b", "linewidth": 1.5, "linestyle": "-."}
SAFETY_STOP_STYLE = {"color": "#c0392b", "linewidth": 1.5, "linestyle": ":"}
STRIP_HEIGHT = 0.35  # of a data panel's height
LABEL_MIN_WIDTH = 0.07  # fraction of the time axis a band needs for its state's name


def segments(labels: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges over which labels stay equal."""
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    bounds = np.r_[0, change, len(labels)]
    return list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))


def span(t: np.ndarray, start: int, stop: int) -> tuple[float, float]:
    """Sample i stands for [t_i, t_{i+1}): a one-step interval still has a width."""
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return float(t[start]), float(t[stop] if stop < len(t) else t[-1] + step)


def icr_at_infinity(run: Run) -> np.ndarray:
    """Steps whose ICR lies beyond 1/KAPPA_INFINITY; an empty κ (no ICR at all) is not 'at infinity'."""
    with np.errstate(invalid="ignore"):
        return np.abs(run.columns["kappa"]) < KAPPA_INFINITY


def shade_icr(ax: Axes, run: Run) -> None:
    """The ICR-at-infinity intervals on a data axes (paper Figs. 5, 7, 9); the FSM states are in the strip."""
    at_infinity = icr_at_infinity(run)
    # A slalom's ICR crosses infinity within a step or two: widen such crossings so they stay visible.
    min_width = ICR_MIN_WIDTH * (run.t[-1] - run.t[0])
    for start, stop in segments(at_infinity):
        if at_infinity[start]:
            low, high = span(run.t, start, stop)
            pad = max(0.0, min_width - (high - low)) / 2
            ax.axvspan(low - pad, high + pad, facecolor=ICR_INFINITY_COLOUR, alpha=ICR_INFINITY_ALPHA,
                       edgecolor="none", zorder=0.5, gid="icr-infinity")
    ax.set_xlim(run.t[0], run.t[-1])


def shown_states(run: Run) -> np.ndarray:
    """The FSM state of every step as the strip shows it: in a run without Stopping, the safety stop's Stopping
    steps are SAFETY_STOP (the FSM has no Stopping to enter; the stop is the run's end, not the paper's state)."""
    states = run.state.astype(object)
    if "stopping" in (run.summary.get("without") or []):
        states[states == State.STOPPING.value] = SAFETY_STOP
    return states


def _colour(name: str) -> str:
    return STATE_COLOURS.get(name) or STATE_COLOURS_ABLATION[name]


def state_strip(strip: Axes, run: Run) -> None:
    """Opaque bands of the FSM state over time, on axes of their own (above the data), each wide one named."""
    width = run.t[-1] - run.t[0]
    states = shown_states(run)
    for start, stop in segments(states):
        name = states[start]
        low, high = span(run.t, start, stop)
        strip.axvspan(low, high, facecolor=_colour(name), edgecolor="none", zorder=0, gid=f"state:{name}")
        if width > 0 and (high - low) / width >= LABEL_MIN_WIDTH:
            strip.text((low + high) / 2, 0.5, name, ha="center", va="center", fontsize="small",
                       transform=strip.get_xaxis_transform())
    strip.set_xlim(run.t[0], run.t[-1])
    strip.set_yticks([])
    strip.set_ylabel("FSM", rotation=0, ha="right", va="center")
    strip.tick_params(labelbottom=False)
    for side in strip.spines.values():
        side.set_edgecolor(STATE_EDGE)


def add_strip(figure: Figure, cell, data_axes: Axes) -> Axes:
    """The state strip's axes in gridspec cell `cell`, sharing the time axis of `data_axes`."""
    return figure.add_subplot(cell, sharex=data_axes, gid="fsm-strip")


def state_legend_handles(runs: list[Run]) -> list:
    """One patch per colour of the states the runs visit (Starting and Stopping share theirs and their entry)."""
    visited = {name for run in runs for name in shown_states(run)}
    by_colour: dict[str, list[str]] = {}
    for name in [*(state.value for state in State), *STATE_COLOURS_ABLATION]:
        if name in visited:
            by_colour.setdefault(_colour(name), []).append(name)
    return [Patch(facecolor=colour, edgecolor=STATE_EDGE, label=" / ".join(names)) for colour, names in by_colour.items()]


def icr_legend_handles(run: Run) -> list:
    if not icr_at_infinity(run).any():
        return []
    return [Patch(facecolor=ICR_INFINITY_COLOUR, alpha=ICR_INFINITY_ALPHA,
                  label=f"ICR at infinity\n(|κ| < {KAPPA_INFINITY} 1/m)")]


def safety_stop_time(run: Run) -> float | None:
    """When a safety stop began (an ablation without Stopping: Moving ended by the overrun or without a plan)."""
    for event in run.summary.get("events", []):
        if isinstance(event, dict) and "safety stop" in str(event.get("event", "")):
            return float(event["t"])
    ended = run.summary.get("moving_ended_by")
    if isinstance(ended, str) and ended.endswith("safety_stop"):
        moving = np.flatnonzero(run.state == State.MOVING.value)
        return float(run.t[moving[-1]]) if len(moving) else None
    return None


def mark_safety_stop(axes: list[Axes], run: Run) -> list:
    """A dotted vertical where the safety stop began, on every axes, named on the first; its legend handle (none
    without one)."""
    t = safety_stop_time(run)
    if t is None:
        return []
    for ax in axes:
        ax.axvline(t, gid="safety-stop", **SAFETY_STOP_STYLE)
    axes[0].annotate("safety stop", xy=(t, 1.0), xycoords=("data", "axes fraction"), xytext=(-4, -4),
                     textcoords="offset points", ha="right", va="top", color=SAFETY_STOP_STYLE["color"],
                     fontsize="small")
    return [Line2D([], [], label=f"safety stop (t = {t:.2f} s)", **SAFETY_STOP_STYLE)]


def ablation(run: Run) -> str:
    """'' for the paper's FSM, else what the run was without: 'without Stopping (ablation)'."""
    without = run.summary.get("without") or []
    if not without:
        return ""
    return "without " + " and ".join(str(name).capitalize() for name in without) + " (ablation)"


def wheel_names(run: Run) -> list[str]:
    """Each wheel's name from where the robot file puts its steering joint: front / rear / centre by x, left /
    right by y about the joints' centroid (front-right, front-left, ...); names that repeat get their number."""
    offsets = run.wheels - run.wheels.mean(axis=0)
    scale = max(float(np.ptp(run.wheels, axis=0).max()), 1e-9)
    names = []
    for x, y in offsets:
        along = "front" if x > 0.1 * scale else "rear" if x < -0.1 * scale else ""
        across = "left" if y > 0.1 * scale else "right" if y < -0.1 * scale else ""
        names.append("-".join(part for part in (along, across) if part) or "centre")
    return [f"{name} ({i + 1})" if names.count(name) > 1 else name for i, name in enumerate(names)]

"""The rich table printed after a run: states, tracking errors, bound maxima beside limits, timing."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.table import Table


def _f(v, fmt="{:.4f}") -> str:
    return "-" if v is None else fmt.format(v)


def _singularity_note(summary: dict) -> str:
    """Whether the run kept clear of the wheels' singularities: every joint at sign_epsilon or more and no slack."""
    sg = summary["singularity"]
    epsilon = sg.get("sign_epsilon")
    if epsilon is None:  # a summary written before the run recorded it
        return ""
    if sg.get("near"):
        return f"near a singularity: below sign_epsilon {epsilon:g} or {summary['slack_steps']} slack steps"
    return f">= sign_epsilon {epsilon:g}: clear of singularities"


def _reference_rows(reference: dict | None) -> list[tuple[str, str, str]]:
    """`swmrctl check` of the reference, and how far a smoothed path is from the given points."""
    if not reference:
        return []
    worst = reference["worst"]
    if reference["feasible"]:
        check = ("reference", "feasible", f"at most {worst['ratio']:.0%} of a limit")
    else:
        check = ("reference", "INFEASIBLE", f"wheel {worst['wheel']} {worst['quantity']} {worst['value']:.3g} "
                 f"beyond {worst['limit']:.3g} at t = {worst['t']:.2f} s; feasible in "
                 f"{reference['fastest_duration_s']:.2f} s, not {reference['duration_s']:.2f}")
    rows = [check]
    if reference["near_singular"]:
        spans = reference["near_singular"]
        rows.append(("reference near a singularity", f"{len(spans)} span{'s' if len(spans) > 1 else ''}",
                     f"first: wheel {spans[0]['wheel']} from t = {spans[0]['t_from']:.2f} s"))
    deviation = reference.get("deviation")
    if deviation:
        rows.append(("path off the given points", f"{deviation['position_m']:.4f} m" + (
            f" / {deviation['heading_rad']:.4f} rad" if "heading_rad" in deviation else ""), "largest, smoothed"))
    return rows


def _late_row(late: dict | None) -> list[tuple[str, str, str]]:
    """The row of the steps that came late (none before summary.json had late_steps)."""
    if late is None:
        return []
    note = f"> {late['after_periods']:g} periods apart"
    if late["persistent"]:
        note += ": persistently late, the computer does not keep the control period"
    return [("late steps", f"{late['count']} ({100 * late['fraction']:.1f} %)", note)]


def print_summary(summary: dict, out: Path, console: Console | None = None) -> None:
    console = console or Console()
    tr, fin, bd, sg, tm = (summary[k] for k in ("tracking", "final", "bounds", "singularity", "timing_ms"))
    lim = summary["limits"]
    t = Table(title=f"{summary['robot']} / {summary['trajectory']} / {summary['solver']} on {summary['target']}",
              show_header=True)
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_column("limit / note", justify="right")
    rows = [
        ("FSM states", " → ".join(summary["fsm_states"]), f"{summary['steps']} steps, {summary['duration_s']:.2f} s"),
        ("e_p avg / max [m]", f"{_f(tr['e_p_avg'])} / {_f(tr['e_p_max'])}", "in Moving"),
        ("e_θ avg / max [rad]", f"{_f(tr['e_theta_avg'])} / {_f(tr['e_theta_max'])}", "in Moving"),
        ("final e_p [m] / e_θ [rad]", f"{_f(fin['e_p'])} / {_f(fin['e_theta'])}", ""),
        ("max |v_iW| [m/s]", _f(bd["drive_velocity_max_abs"]), _f(max(map(abs, lim["drive_velocity"])), "{:.3f}")),
        ("max |ω_i| [rad/s]", _f(bd["steer_velocity_max_abs"]), _f(max(map(abs, lim["steer_velocity"])), "{:.3f}")),
        ("max |a| [m/s²]", _f(bd["drive_acceleration_max_abs"]),
         _f(max(map(abs, lim["drive_acceleration"])), "{:.3f}")),
        ("bound violations", str(bd["violations"]), "steps clamped"),
        ("min |ṗ_iS| in Moving [m/s]", _f(sg["min_joint_speed"]), _singularity_note(summary)),
        ("steering flips", str(sg["steering_flips"]), ""),
        ("slack active / fallback steps", f"{summary['slack_steps']} / {summary['fallback_steps']}",
         f"{summary['solver_failures']} solver failures"),
        ("max slip [m/s]", _f(summary["slip_max"], "{:.2e}"), ""),
        ("step p50 / p99 / max [ms]", f"{_f(tm['step_p50'], '{:.3f}')} / {_f(tm['step_p99'], '{:.3f}')} / "
         f"{_f(tm['step_max'], '{:.3f}')}",
         f"{summary.get('timing', {}).get('deadline_misses', '-')} beyond the {1e3 / summary['rate_hz']:.1f} ms period"),
        *_late_row(summary.get("late_steps")),
        ("solve p50 / p99 [ms]", f"{_f(tm['solve_p50'], '{:.3f}')} / {_f(tm['solve_p99'], '{:.3f}')}", ""),
    ]
    rows[1:1] = _reference_rows(summary.get("reference"))
    for cells in rows:
        t.add_row(*(escape(cell) for cell in cells))  # text, not markup: the units' [brackets] must show
    console.print(t)
    console.print(f"run folder: {out}")

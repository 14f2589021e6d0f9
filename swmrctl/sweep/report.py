"""`swmrctl sweep report DIR` (and the end of every sweep): from DIR/results.csv, a table per axis, figures,
and the failed runs, each with the one `swmrctl track ...` command that repeats it; DIR/report.md and
DIR/figures/."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

from ..errors import BadInput
from .plan import AXES
from .results import RESULT_COLUMNS, read_rows
from .worker import failure_class

REPORT_FILE = "report.md"
FIGURES = "figures"


def _median(values: list[float]) -> float:
    values = sorted(v for v in values if v is not None and math.isfinite(v))
    if not values:
        return float("nan")
    k = len(values) // 2
    return values[k] if len(values) % 2 else 0.5 * (values[k - 1] + values[k])


def _quantile(values: list[float], q: float) -> float:
    values = sorted(v for v in values if v is not None and math.isfinite(v))
    if not values:
        return float("nan")
    return values[min(len(values) - 1, int(math.ceil(q * len(values))) - 1)]


def axes_of(rows: list[dict]) -> list[str]:
    """The axes of the rows: the fixed ones, each override key, and `feasible`."""
    known = {"run_id", *AXES, *RESULT_COLUMNS}
    overrides = [k for k in (rows[0] if rows else {}) if k not in known]
    return [*AXES, *overrides, "feasible"]


def _label(value) -> str:
    return "-" if value is None else str(value)


AXIS_HEADER = ("value", "runs", "ok", "ok %", "errors", "violations", "flips", "final e_p p50 [mm]",
               "final e_p p95 [mm]", "e_p avg p50 [mm]")


def axis_table(rows: list[dict], axis: str) -> list[list[str]]:
    """One line per value of `axis`: runs, ok, errors (raised, timed out, lost), violations, flips, error figures."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for row in rows:
        groups[_label(row.get(axis))].append(row)
    lines = []
    for value, group in sorted(groups.items()):
        ok = sum(bool(r.get("ok")) for r in group)
        finals = [r.get("final_true_e_p") if r.get("final_true_e_p") is not None else r.get("final_e_p")
                  for r in group]
        mm = lambda v: "-" if v != v else f"{1e3 * v:.2f}"  # noqa: E731
        lines.append([value, str(len(group)), str(ok), f"{100.0 * ok / len(group):.1f}",
                      str(sum(bool(r.get("error")) for r in group)),
                      str(sum(r.get("violations") or 0 for r in group)), str(sum(r.get("flips") or 0 for r in group)),
                      mm(_median(finals)), mm(_quantile(finals, 0.95)), mm(_median([r.get("e_p_avg") for r in group]))])
    return lines


def failure_classes(rows: list[dict]) -> list[tuple[str, int, dict]]:
    """(class, count, an example row) of every failure class, most frequent first; a run that raised, timed
    out or lost its worker is of the class `error: ...`."""
    counts: dict[str, list[dict]] = defaultdict(list)
    for row in rows:
        if row.get("error"):
            counts["error: " + str(row["error"]).split(":")[0]].append(row)
        elif not row.get("ok"):  # classed again from the reasons: the classes may have grown since the run
            reasons = (row.get("reasons") or "").split("; ")
            counts[failure_class(reasons[0]) if reasons[0] else "unnamed"].append(row)
    return sorted(((k, len(v), v[0]) for k, v in counts.items()), key=lambda item: -item[1])


def _markdown(header, lines) -> list[str]:
    esc = lambda c: str(c).replace("|", "\\|")  # noqa: E731
    return ["| " + " | ".join(map(esc, header)) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|",
            *("| " + " | ".join(map(esc, line)) + " |" for line in lines)]


def _figures(rows: list[dict], axes: list[str], folder: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for axis in axes:
        values = sorted({_label(r.get(axis)) for r in rows})
        if len(values) < 2 and axis not in ("robot", "trajectory"):
            continue
        fig, panes = plt.subplots(1, 2, figsize=(max(6.0, 0.6 * len(values) + 3), 3.6))
        for pane, key, title in ((panes[0], "final", "final e_p [mm]"), (panes[1], "e_p_avg", "e_p avg [mm]")):
            data = []
            for value in values:
                group = [r for r in rows if _label(r.get(axis)) == value and not r.get("error")]
                if key == "final":
                    got = [r.get("final_true_e_p") if r.get("final_true_e_p") is not None else r.get("final_e_p")
                           for r in group]
                else:
                    got = [r.get(key) for r in group]
                data.append([1e3 * v for v in got if v is not None and math.isfinite(v)] or [float("nan")])
            pane.boxplot(data, showfliers=True)
            pane.set_xticks(range(1, len(values) + 1), values, rotation=45, ha="right", fontsize=7)
            pane.set_yscale("symlog", linthresh=0.1)
            pane.set_title(f"{title} by {axis}", fontsize=9)
        fig.tight_layout()
        name = f"{FIGURES}/errors_by_{axis}.png"
        fig.savefig(folder.parent / name, dpi=120)
        plt.close(fig)
        written.append(name)
    robots = sorted({_label(r.get("robot")) for r in rows})
    trajectories = sorted({_label(r.get("trajectory")) for r in rows})
    import numpy as np

    rate = np.full((len(robots), len(trajectories)), np.nan)
    for i, robot in enumerate(robots):
        for j, traj in enumerate(trajectories):
            group = [r for r in rows if _label(r.get("robot")) == robot and _label(r.get("trajectory")) == traj]
            if group:
                rate[i, j] = 100.0 * sum(bool(r.get("ok")) for r in group) / len(group)
    fig, ax = plt.subplots(figsize=(max(5.0, 0.35 * len(trajectories) + 3), max(3.0, 0.3 * len(robots) + 2)))
    image = ax.imshow(rate, vmin=0, vmax=100, cmap="RdYlGn", aspect="auto")
    ax.set_xticks(range(len(trajectories)), trajectories, rotation=60, ha="right", fontsize=6)
    ax.set_yticks(range(len(robots)), robots, fontsize=6)
    ax.set_title("ok rate [%] per robot and trajectory", fontsize=9)
    fig.colorbar(image)
    fig.tight_layout()
    name = f"{FIGURES}/ok_rate_robot_trajectory.png"
    fig.savefig(folder.parent / name, dpi=120)
    plt.close(fig)
    return written + [name]


def make_report(out: Path, *, print_tables: bool = True, figures: bool = True) -> Path:
    """DIR/report.md (and its figures) from DIR/results.csv; prints the per-axis tables. BadInput when DIR has
    no results."""
    out = Path(out)
    rows = read_rows(out)
    if not rows:
        raise BadInput(f"{out} holds no sweep results ({out / 'results.csv'} is missing or empty)")
    axes = axes_of(rows)
    ok = sum(bool(r.get("ok")) for r in rows)
    lines = ["# Sweep report", "",
             f"{len(rows)} runs: {ok} ok ({100.0 * ok / len(rows):.1f} %), "
             f"{sum(bool(r.get('error')) for r in rows)} errors (raised, timed out or lost their worker), "
             f"{sum(r.get('violations') or 0 for r in rows)} commands beyond the wheel limits, "
             f"{sum(r.get('flips') or 0 for r in rows)} steering flips. Final e_p: the true pose's where the target "
             "knows it.", ""]
    for axis in axes:
        lines += [f"## By {axis}", "", *_markdown(AXIS_HEADER, axis_table(rows, axis)), ""]
    classes = failure_classes(rows)
    lines += ["## Failure classes", ""]
    if classes:
        lines += _markdown(("class", "runs", "example"), [(k, str(n), f"`{ex.get('command', '')}`")
                                                          for k, n, ex in classes])
    else:
        lines += ["None: every run tracked its trajectory."]
    lines += [""]
    if figures:
        lines += ["## Figures", ""] + [f"![{name}]({name})" for name in _figures(rows, axes, out / FIGURES)] + [""]
    failed = [r for r in rows if not r.get("ok")]
    lines += ["## Failed runs", ""]
    for r in failed:
        why = r.get("error") or r.get("reasons") or "?"
        lines += [f"- `{r.get('run_id')}` ({', '.join(f'{a}={r.get(a)}' for a in AXES)}): {why}",
                  f"  `{r.get('command', '')}`"]
    if not failed:
        lines += ["None."]
    path = out / REPORT_FILE
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    if print_tables:
        _print(rows, axes, classes, path)
    return path


def _print(rows: list[dict], axes: list[str], classes, path: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=100)
    for axis in axes:
        if len({_label(r.get(axis)) for r in rows}) < 2 and axis not in ("robot",):
            continue
        table = Table(title=f"by {axis}", title_justify="left")
        for i, col in enumerate(("value", "runs", "ok %", "err", "viol", "flips", "final p50 mm", "final p95 mm",
                                 "e_p avg mm")):
            table.add_column(col, justify="left" if i == 0 else "right", overflow="fold",
                             min_width=14 if i == 0 else None)
        for line in axis_table(rows, axis):
            table.add_row(line[0], line[1], line[3], *line[4:])
        console.print(table)
    for name, count, example in classes:
        console.print(f"{count} x {name}: {example.get('command', '')}", soft_wrap=True, highlight=False)
    console.print(f"report: {path}")

"""`swmrctl bench`: control-step time of each backend, split into its parts (a benchmark, not a test).

Each backend drives the same scenario in the simulator in this one process; the figures are the
wall time per control step (what `timing_ms.step_*` of a run reports) and its parts: state
trajectory generation (Algorithm 1, shift and packing), linearisation (QP data), the solve itself,
and the rest (FSM, wheel-command mapping, clamping, logging).
"""

from __future__ import annotations

import os
import platform
import time
from typing import Callable

import numpy as np


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def measure(robot: str, trajectory: str, solver: str) -> dict:
    from .app import TrackOptions, build_scenario, execute, make_target
    from .tracker import State

    t0 = time.perf_counter()
    scenario = build_scenario(robot, trajectory, solver)
    build_s = time.perf_counter() - t0
    target = make_target("sim", scenario, TrackOptions(robot, trajectory, solver, "sim", None, False))
    log, summary = execute(scenario, target, solver, "sim")
    moving = [r for r in log.rows if r.info.state == State.MOVING]
    parts = {
        "step": [r.step_ms for r in moving],
        "stg": [r.info.stg_ms for r in moving],
        "linearise": [r.info.lin_ms for r in moving],
        "solve": [r.info.solver_ms for r in moving],
    }
    parts["rest"] = [s - a - b - c for s, a, b, c in zip(parts["step"], parts["stg"], parts["linearise"], parts["solve"])]
    stats = {k: (float(np.percentile(v, 50)), float(np.percentile(v, 99))) for k, v in parts.items()}
    all_steps = [r.step_ms for r in log.rows]
    stats["all steps"] = (float(np.percentile(all_steps, 50)), float(np.percentile(all_steps, 99)))
    return {"solver": solver, "stats": stats, "steps": len(moving), "build_s": build_s,
            "violations": summary["bounds"]["violations"], "e_p_avg": summary["tracking"]["e_p_avg"]}


def bench(robot: str, trajectory: str, solvers: list[str], fail: Callable[[str, int], None]) -> list[dict]:
    from rich.console import Console
    from rich.table import Table

    import solvers as registry

    from .config import ConfigError

    console = Console(width=max(120, Console().width))
    results = []
    for name in solvers:
        try:
            registry.get(name)
            with console.status(f"running {robot} / {trajectory} with {name} ..."):
                results.append(measure(robot, trajectory, name))
        except (ConfigError, registry.BackendUnavailable) as exc:
            fail(str(exc), 2)
    table = Table(title=f"control step \\[ms], p50 / p99 over Moving steps: {robot}, {trajectory}")
    table.add_column("backend")
    for col in ("step", "stg", "linearise", "solve", "rest", "all steps"):
        table.add_column(col, justify="right")
    table.add_column("build [s]", justify="right")
    for r in results:
        s = r["stats"]
        table.add_row(r["solver"], *[f"{s[k][0]:.3f} / {s[k][1]:.3f}" for k in ("step", "stg", "linearise", "solve",
                                                                            "rest", "all steps")],
                      f"{r['build_s']:.2f}")
    console.print(table)
    console.print(f"machine: {_machine()}; {results[0]['steps'] if results else 0} Moving steps per backend")
    return results

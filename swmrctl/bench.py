"""`swmrctl bench`: control-step time of each backend, split into its phases (a benchmark, not a test).

Each backend drives the same scenario in the simulator in this one process; the figures are the
wall time per control step (what `timing_ms.step_*` of a run reports) and its phases, named as in
log.csv and summary.json (see `swmrctl.run.log_schema`): stg (the reference at the nodes, Algorithm 1
from the measured state, shift and packing), linearise (the backend's QP data), solve (the backend's
solve) and rest (FSM, wheel-command mapping, clamping).

A shared machine's speed drifts within seconds (a whole run of one backend slowed 1.6x, every phase alike,
against the next run of the same backend), and backends measured one after the other meet different
speeds. `repeat` > 1 runs every backend that many times, in turn (a, b, c, a, b, c, ...), and pools the
Moving steps of its runs: each backend then meets the same drift.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from .defaults import ROBOT, TRAJECTORY
from .errors import BadInput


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


def _run(robot: str, trajectory: str, solver: str) -> dict:
    """One run of `solver` in the simulator: its build time and each Moving step's phases."""
    from .scenario import build_scenario, execute, make_target
    from .interfaces import State

    t0 = time.perf_counter()
    scenario = build_scenario(robot, trajectory, solver)
    build_s = time.perf_counter() - t0
    target = make_target("sim", scenario)
    log, summary = execute(scenario, target, solver, "sim", keep_rows=True)  # every step's timing
    steps = log.steps
    moving = steps.mask(State.MOVING)
    parts = {name: steps[column][moving] for name, column in
             [("step", "step_ms"), ("stg", "stg_ms"), ("linearise", "linearise_ms"), ("solve", "solve_ms")]}
    parts["rest"] = parts["step"] - parts["stg"] - parts["linearise"] - parts["solve"]
    parts["all steps"] = steps["step_ms"]
    return {"solver": solver, "parts": {k: v.tolist() for k, v in parts.items()}, "steps": int(np.sum(moving)),
            "build_s": build_s,
            "violations": summary["bounds"]["violations"], "e_p_avg": summary["tracking"]["e_p_avg"],
            "wheels": scenario.robot.n, "N": scenario.robot.nmpc.horizon}


def _pooled(runs: list[dict]) -> dict:
    """The runs of one backend as one: p50 and p99 over all their steps, the first run's build time (the
    others find its compiled code), Moving steps and violations summed, the worst average error."""
    first = runs[0]
    stats = {k: np.concatenate([r["parts"][k] for r in runs]) for k in first["parts"]}
    stats = {k: (float(np.percentile(v, 50)), float(np.percentile(v, 99))) for k, v in stats.items()}
    return {"solver": first["solver"], "stats": stats, "steps": sum(r["steps"] for r in runs),
            "build_s": first["build_s"], "violations": sum(r["violations"] for r in runs),
            "e_p_avg": max(r["e_p_avg"] for r in runs), "wheels": first["wheels"], "N": first["N"], "runs": len(runs)}


def measure_in_turn(robot: str, trajectory: str, solvers: list[str], repeat: int = 1, status=None) -> list[dict]:
    """Every backend `repeat` times, in turn, each pooled over its runs (see the module's docstring)."""
    runs: dict[str, list[dict]] = {name: [] for name in solvers}
    for k in range(repeat):
        for name in solvers:
            label = f"{name}" + (f" ({k + 1}/{repeat})" if repeat > 1 else "")
            if status is None:
                runs[name].append(_run(robot, trajectory, name))
            else:
                with status(label):
                    runs[name].append(_run(robot, trajectory, name))
    return [_pooled(runs[name]) for name in solvers]


def json_row(r: dict) -> dict:
    """One backend's figures as `--json` writes them."""
    s = r["stats"]
    return {"backend": r["solver"], "step_p50_ms": s["step"][0], "step_p99_ms": s["step"][1],
            "stg_p50_ms": s["stg"][0], "linearise_p50_ms": s["linearise"][0], "solve_p50_ms": s["solve"][0],
            "rest_p50_ms": s["rest"][0], "build_s": r["build_s"], "steps": r["steps"]}


def write_json(path, robot: str, trajectory: str, results: list[dict], per_case: bool = False) -> None:
    """The table as JSON: machine, robot, trajectory, runs per backend and a row per backend (per wheels and N
    too: --scaling)."""
    import json
    from pathlib import Path

    rows = [{**({"wheels": r["wheels"], "N": r["N"]} if per_case else {}), **json_row(r)} for r in results]
    data = {"machine": _machine(), "robot": robot, "trajectory": trajectory,
            "repeat": results[0]["runs"] if results else 1, "results": rows}
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


def installed(solvers: list[str] | tuple[str, ...] | None, default: tuple[str, ...] | None) -> list[str]:
    """The backends asked for, each checked installed (BadInput naming its extra where not); default:
    `default`'s installed ones (None: every installed backend)."""
    import solvers as registry

    if not solvers:
        names = list(registry.BACKENDS) if default is None else list(default)
        return [name for name in names if registry.BACKENDS[name].installed()]
    for name in solvers:
        try:
            registry.get(name)
        except registry.BackendUnavailable as exc:
            raise BadInput(str(exc)) from exc
    return list(solvers)


def bench(robot: str, trajectory: str, solvers: list[str] | None, json_file=None, repeat: int = 1) -> list[dict]:
    """Every backend (default: every installed one) on one scenario, one after the other in this process, each
    `repeat` times in turn.

    Raises BadInput for a backend that is not installed or a bad robot or trajectory file."""
    from rich.console import Console
    from rich.table import Table

    import solvers as registry

    from .config import ConfigError

    console = Console(width=max(120, Console().width))
    if not solvers:
        solvers = [name for name, info in registry.BACKENDS.items() if info.installed()]
    try:
        for name in solvers:
            registry.get(name)
        status = lambda label: console.status(f"running {robot} / {trajectory} with {label} ...")  # noqa: E731
        results = measure_in_turn(robot, trajectory, solvers, repeat, status)
    except (ConfigError, registry.BackendUnavailable) as exc:
        raise BadInput(str(exc)) from exc
    table = Table(title=f"control step \\[ms], p50 / p99 over Moving steps: {robot}, {trajectory}")
    table.add_column("backend")
    for col in ("step", "stg", "linearise", "solve", "rest", "all steps"):
        table.add_column(col, justify="right")
    table.add_column("step vs acados-rti", justify="right")
    table.add_column("build \\[s]", justify="right")
    yardstick = next((r["stats"]["step"] for r in results if r["solver"] == "acados-rti"), None)
    for r in results:
        s = r["stats"]
        ratio = "-" if yardstick is None else f"{s['step'][0] / yardstick[0]:.2f} / {s['step'][1] / yardstick[1]:.2f}"
        table.add_row(r["solver"], *[f"{s[k][0]:.3f} / {s[k][1]:.3f}" for k in ("step", "stg", "linearise", "solve",
                                                                            "rest", "all steps")],
                      ratio, f"{r['build_s']:.2f}")
    console.print(table)
    runs = f" over {repeat} runs in turn" if repeat > 1 else ""
    console.print(f"machine: {_machine()}; {results[0]['steps'] if results else 0} Moving steps per backend{runs}")
    if json_file is not None:
        write_json(json_file, robot, trajectory, results)
    return results


def _robot_file(folder, robot: str, wheels: int, horizon: int):
    """`robot`'s file with horizon N; with another number of wheels, these on a circle of its size."""
    import yaml

    from .config import load_robot

    base = load_robot(robot)
    data = yaml.safe_load(open(base.source, encoding="utf-8"))
    data["nmpc"]["horizon"] = horizon
    if wheels != base.n:
        radius = float(np.max(np.hypot(*base.positions.T)))
        angles = np.linspace(0.0, 2 * np.pi, wheels, endpoint=False) - np.pi / wheels
        data["wheels"] = [{"x": float(x), "y": float(y)}
                          for x, y in radius * np.column_stack([np.cos(angles), np.sin(angles)])]
        data.pop("hardware", None)  # joint names and offsets are the real robot's
        if isinstance(data["nmpc"].get("w_state"), list):  # one weight per tracked output: n + 5 of them
            data["nmpc"]["w_state"] = float(np.mean(data["nmpc"]["w_state"]))
    data["name"] = f"{base.name}-{wheels}w-N{horizon}"
    path = folder / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


SCALING_SOLVERS = ("daqp-rti", "clarabel-rti", "acados-rti")


def scaling(robot: str = ROBOT, solvers=None, trajectory: str = TRAJECTORY, horizons=(5, 10, 20, 40),
            wheel_counts=(2, 3, 4, 6), json_file=None, repeat: int = 1) -> list[dict]:
    """Step time of each RTI backend (acados-rti beside the others) against horizon N on `robot`, and
    against the number of wheels at N = 5 (its wheels put on a circle), each backend `repeat` times in turn
    per case. Raises BadInput as `bench`."""
    import tempfile
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from .config import ConfigError, load_robot

    solvers = installed(solvers, SCALING_SOLVERS)
    try:
        base = load_robot(robot)
    except ConfigError as exc:
        raise BadInput(str(exc)) from exc
    console = Console(width=max(120, Console().width))
    cases = [(base.n, N) for N in horizons] + [(n, 5) for n in wheel_counts if n != base.n]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for wheels, N in cases:
            path = str(_robot_file(Path(tmp), robot, wheels, N))
            status = lambda label: console.status(f"{wheels} wheels, N = {N}, {label} ...")  # noqa: E731
            results += measure_in_turn(path, trajectory, solvers, repeat, status)
    table = Table(title=f"scaling on {base.name}, {trajectory}: Moving step \\[ms] p50 / p99 (and the solve alone), "
                        f"build \\[s]; fastest / acados-rti p50, p99")
    for col in ("wheels", "N", *solvers):
        table.add_column(col, justify="right")
    if "acados-rti" in solvers and len(solvers) > 1:
        table.add_column("fastest / acados-rti", justify="right")
    for wheels, N in cases:
        row = [str(wheels), str(N)]
        case = [x for x in results if x["wheels"] == wheels and x["N"] == N]
        for name in solvers:
            r = next(x for x in case if x["solver"] == name)
            s = r["stats"]
            row.append(f"{s['step'][0]:.3f} / {s['step'][1]:.3f} ({s['solve'][0]:.3f}), build {r['build_s']:.1f}")
        if "acados-rti" in solvers and len(solvers) > 1:
            yard = next(x for x in case if x["solver"] == "acados-rti")["stats"]["step"]
            best = min((x for x in case if x["solver"] != "acados-rti"), key=lambda x: x["stats"]["step"][0])
            row.append(f"{best['solver']}: {best['stats']['step'][0] / yard[0]:.2f} / "
                       f"{best['stats']['step'][1] / yard[1]:.2f}")
        table.add_row(*row)
    console.print(table)
    console.print(f"machine: {_machine()}" + (f"; every backend {repeat} runs in turn per case" if repeat > 1 else ""))
    if json_file is not None:
        write_json(json_file, base.name, trajectory, results, per_case=True)
    return results


_FIRST_STEP = """
import time, sys
t0 = time.perf_counter()
from swmrctl.scenario import build_scenario, make_target
robot, trajectory, solver = sys.argv[1:4]
sc = build_scenario(robot, trajectory, solver)
target = make_target("sim", sc)
sc.tracker.step(target.measure())
print(time.perf_counter() - t0)
"""


def startup(robot: str = ROBOT, trajectory: str = TRAJECTORY, solvers=("daqp-rti", "clarabel-rti")) -> None:
    """Seconds from a fresh interpreter to the first control step, with an empty and a warm cache."""
    import subprocess
    import sys
    import tempfile

    from rich.console import Console

    console = Console()
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "swmrctl", "--help"], capture_output=True, check=True)
    console.print(f"swmrctl --help: {time.perf_counter() - t0:.3f} s")
    for name in solvers:
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "SWMRCTL_CACHE_DIR": cache}
            times = []
            for _ in range(2):  # the first compiles into the empty cache, the second finds it
                done = subprocess.run([sys.executable, "-c", _FIRST_STEP, robot, trajectory, name], env=env,
                                      capture_output=True,
                                      text=True, check=True)
                times.append(float(done.stdout.strip().splitlines()[-1]))
        console.print(f"{name}: first control step after {times[0]:.2f} s on a new machine (compiling), "
                      f"{times[1]:.2f} s with the cache")

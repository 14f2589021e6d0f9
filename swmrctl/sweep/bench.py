"""The sweep engine's speed: `python -m swmrctl.sweep.bench [--runs N] [--workers 1,2]`.

The same runs (tri3 on the shipped `line`, 10 s of reference, about 14 s of robot time to rest, the simulator with
lag and noise, one seed per run) on a local cluster of 1 and of 2 worker processes, each worker's controller built
before the clock starts. Prints, per cluster size: runs per minute, and the engine's overhead per run over the
run's own loop time: (wall time of the sweep x workers / runs - mean loop time) / mean loop time, which counts
building the scenario and target, the run folder, the summary, the transfer and the scheduling. The machine
(lscpu's model name, cores) and its load average beside them: a busy machine shares its cores with others.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
from dataclasses import replace

from .engine import EngineOptions, dask_client, run_specs


def _warm(robot_text: str, solver: str) -> int:
    """Build this worker's controller of the robot (what every later run of it reuses)."""
    import tempfile
    from pathlib import Path

    from ..config import load_robot
    from .worker import _controller

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "robot.yaml"
        path.write_text(robot_text, encoding="utf-8")
        _controller(load_robot(path), solver, robot_text)
    return os.getpid()


def machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        model = next((line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name")), "")
    except (OSError, subprocess.SubprocessError):
        model = ""
    return f"{model or platform.processor() or platform.machine()}, {os.cpu_count()} cores"


def measure(runs: int, workers: int) -> dict:
    from .plan import single_run

    base = single_run("tri3", "line", "clarabel-rti", logs="none")
    specs = [replace(base, axes={**base.axes, "seed": seed, "condition": "laggy"},
                     condition={"steer_lag": 0.05, "latency": 1, "noise_steering": 0.002, "noise_drive": 0.005})
             for seed in range(runs)]
    rows = []
    opts = EngineOptions(workers=workers, progress=False, label=f"{workers} workers")
    with dask_client(opts) as client:
        client.run(_warm, base.robot_text, "clarabel-rti")
        load = os.getloadavg()[0]
        start = time.perf_counter()
        run_specs(specs, opts, lambda spec, result: rows.append(result["row"]), client=client)
        wall = time.perf_counter() - start
    loop = sum(r["loop_wall_s"] for r in rows) / len(rows)
    robot_time = sum(r["duration_s"] for r in rows) / len(rows)
    return {"workers": workers, "runs": len(rows), "wall_s": wall, "runs_per_minute": 60.0 * len(rows) / wall,
            "robot_s_per_run": robot_time, "loop_s_per_run": loop,
            "overhead": (wall * workers / len(rows) - loop) / loop, "load": load,
            "errors": sum(bool(r.get("error")) for r in rows)}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12, help="runs per cluster size (default 12)")
    parser.add_argument("--workers", default="1,2", help="cluster sizes, comma-separated (default 1,2)")
    args = parser.parse_args(argv)
    print(f"machine: {machine()}")
    results = [measure(args.runs, int(w)) for w in args.workers.split(",")]
    print(f"{'workers':>7} {'runs':>5} {'robot s/run':>11} {'loop s/run':>10} {'wall s':>7} {'runs/min':>8} "
          f"{'overhead':>8} {'load':>5} {'errors':>6}")
    for r in results:
        print(f"{r['workers']:>7} {r['runs']:>5} {r['robot_s_per_run']:>11.1f} {r['loop_s_per_run']:>10.2f} "
              f"{r['wall_s']:>7.1f} {r['runs_per_minute']:>8.2f} {100 * r['overhead']:>7.1f}% {r['load']:>5.1f} "
              f"{r['errors']:>6}")
    if len(results) > 1:
        print(f"speed-up {results[-1]['workers']} vs {results[0]['workers']} workers: "
              f"{results[-1]['runs_per_minute'] / results[0]['runs_per_minute']:.2f}x runs per minute")


if __name__ == "__main__":
    main()

"""`swmrctl bench`: the table's figures in JSON, and repeated runs taken in turn and pooled."""

import json

import numpy as np

from swmrctl import bench

from conftest import invoke


def test_repeated_runs_go_in_turn_and_pool_their_steps(monkeypatch):
    """Backends a, b with repeat 3 run a b a b a b (each meets the machine's drift alike); each one's p50 and p99
    are over all its runs' steps, its build time the first run's."""
    order = []

    def fake_run(robot, trajectory, solver):
        k = sum(1 for s in order if s == solver)
        order.append(solver)
        steps = np.full(10, 1.0 + k) if solver == "a" else np.arange(10.0) + 100 * k
        parts = {name: steps for name in ("step", "stg", "linearise", "solve", "rest", "all steps")}
        return {"solver": solver, "parts": parts, "steps": 10, "build_s": 5.0 - k, "violations": 0,
                "e_p_avg": 0.001 * (k + 1), "wheels": 4, "N": 5}

    monkeypatch.setattr(bench, "_run", fake_run)
    a, b = bench.measure_in_turn("robot", "trajectory", ["a", "b"], repeat=3)
    assert order == ["a", "b"] * 3
    assert a["stats"]["step"][0] == 2.0 and a["steps"] == 30 and a["runs"] == 3
    pooled = np.concatenate([np.arange(10.0) + 100 * k for k in range(3)])
    assert b["stats"]["step"] == (np.percentile(pooled, 50), np.percentile(pooled, 99))
    assert b["build_s"] == 5.0 and b["e_p_avg"] == 0.003


def test_bench_json_has_the_table_of_every_backend(tmp_path):
    out = tmp_path / "bench.json"
    result = invoke("bench", "--solver", "daqp-rti", "--solver", "clarabel-rti", "--repeat", "2",
                    "--trajectory", "line", "--json", str(out), env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["robot"] == "mpo700" and data["trajectory"] == "line" and data["repeat"] == 2
    assert "cores" in data["machine"]
    rows = {r["backend"]: r for r in data["results"]}
    assert set(rows) == {"daqp-rti", "clarabel-rti"}
    for r in rows.values():
        assert 0 < r["step_p50_ms"] <= r["step_p99_ms"]
        assert r["stg_p50_ms"] + r["linearise_p50_ms"] + r["solve_p50_ms"] <= r["step_p99_ms"]
        assert r["build_s"] >= 0 and r["steps"] > 1000  # two runs of the line's ~900 Moving steps
    assert rows["daqp-rti"]["steps"] == rows["clarabel-rti"]["steps"]
    assert "over 2 runs in turn" in result.output


def test_bench_repeat_must_be_positive():
    result = invoke("bench", "--repeat", "0")
    assert result.exit_code == 2

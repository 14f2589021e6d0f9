"""Every NMPC backend on the one OCP: same problem, same answer; same closed loop, same guarantees.

Backends that are not installed skip, naming the extra that installs them (CI installs them all).
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import shutil

from pathlib import Path

import numpy as np
import pytest

import solvers
from swmrctl.compare import compare, resolve_solvers
from swmrctl.errors import BadInput

from conftest import FULL_RUN, PAPER, controller_at_horizon, invoke, moving_problem, run_in_sim

CONVERGED = ["casadi-ipopt", "cvxpy-sqp"]  # solve to convergence in one call
RTI = ["clarabel-rti", "acados-rti", "daqp-rti"]  # one iteration per call: iterated here to convergence


def require(name: str) -> None:
    info = solvers.BACKENDS[name]
    if not info.installed():
        pytest.skip(f"{name} is not installed (pip install 'swmrctl[{info.extra}]')")


def installed() -> list[str]:
    return [name for name, info in solvers.BACKENDS.items() if info.installed()]


# ---------------------------------------------------------------- same problem, same answer


@pytest.fixture(scope="module")
def problem():
    """OCP, guess and parameters of the 100th NMPC call of the MPO-700 on circle-tangent (clarabel-rti)."""
    calls = []

    class Recorder:
        def __init__(self, inner):
            self.inner = inner

        def solve(self, w, p):
            calls.append((w.copy(), p.copy()))
            return self.inner.solve(w, p)

    scenario, _, _ = run_in_sim("mpo700", "circle-tangent", wrap_backend=Recorder)
    assert len(calls) > 100
    w, p = calls[100]
    return scenario.controller.ocp, w, p


@pytest.fixture(scope="module")
def first_input(problem):
    """name -> u_0 of that backend's converged solution of `problem` (each solved once)."""
    ocp, w0, p = problem
    cache = {}

    def solve(name: str) -> np.ndarray:
        require(name)
        if name not in cache:
            backend, w = solvers.create(name, ocp), w0
            for _ in range(1 if name in CONVERGED else 50):
                sol = backend.solve(w, p)
                assert sol.ok, sol.status
                step, w = np.max(np.abs(sol.w - w)), sol.w
                if step < 1e-10:
                    break
            cache[name] = ocp.unpack(w)[1][0]
        return cache[name]

    return solve


def test_full_solvers_agree_on_the_first_input(first_input):
    np.testing.assert_allclose(first_input("casadi-ipopt"), first_input("cvxpy-sqp"), rtol=0, atol=1e-5)


def test_sqp_stops_where_the_nlp_kkt_conditions_hold(problem):
    """cvxpy-sqp's KKT test: the NLP's first-order conditions at the new iterate, the QP's multipliers."""
    require("cvxpy-sqp")
    from solvers.cvxpy_sqp import CvxpySqp, kkt_residuals

    ocp, w0, p = problem
    strict = CvxpySqp(ocp, step_tolerance=1e-11, kkt_tolerance=0.0)
    exact = strict.solve(w0, p)
    assert exact.status == "converged"
    kkt = kkt_residuals(ocp)
    residuals = np.asarray(kkt(exact.w, p, *strict.last_multipliers(), exact.slack)).ravel()
    assert np.max(residuals) < 1e-8, residuals  # at the solution, with its multipliers: all four hold
    shifted = exact.w + 1e-3 * np.random.default_rng(0).standard_normal(ocp.nw)
    assert np.asarray(kkt(shifted, p, *strict.last_multipliers(), exact.slack)).ravel()[0] > 1e-4
    quick = CvxpySqp(ocp).solve(w0, p)
    assert quick.status == "converged (KKT)" and quick.iterations < exact.iterations
    np.testing.assert_allclose(ocp.unpack(quick.w)[1][0], ocp.unpack(exact.w)[1][0], rtol=0, atol=1e-7)


@pytest.mark.parametrize("rti", RTI)
@pytest.mark.parametrize("full", CONVERGED)
def test_iterated_rti_agrees_with_the_full_solvers(rti, full, first_input):
    np.testing.assert_allclose(first_input(rti), first_input(full), rtol=0, atol=1e-4)


@pytest.mark.parametrize("other", ["acados-rti", "daqp-rti"])
def test_one_rti_step_is_the_same_in_every_rti_backend(problem, other):
    """They take the same Gauss-Newton step: sparse (Clarabel), condensed (DAQP) or acados', one OCP."""
    require(other)
    ocp, w, p = problem
    steps = [solvers.create(name, ocp).solve(w, p) for name in ("clarabel-rti", other)]
    assert all(s.ok for s in steps)
    np.testing.assert_allclose(steps[0].w, steps[1].w, rtol=0, atol=1e-6)
    np.testing.assert_allclose(steps[0].slack, steps[1].slack, rtol=0, atol=1e-6)


@pytest.mark.parametrize("horizon", [20, 40], ids=lambda N: f"N={N}")
@pytest.mark.parametrize("speed", [0.4, 0.95])  # 0.95 m/s: the first stage's slacks are active
def test_one_rti_step_is_the_same_at_long_horizons(horizon, speed, tmp_path):
    controller = controller_at_horizon(tmp_path, horizon)
    ocp = controller.ocp
    w, p = moving_problem(controller, speed)
    names = [name for name in RTI if solvers.BACKENDS[name].installed()]
    steps = [solvers.create(name, ocp).solve(w, p) for name in names]
    assert all(s.ok for s in steps), [s.status for s in steps]
    for name, step in zip(names[1:], steps[1:]):
        np.testing.assert_allclose(step.w, steps[0].w, rtol=0, atol=1e-6, err_msg=name)
        np.testing.assert_allclose(step.slack, steps[0].slack, rtol=0, atol=1e-6, err_msg=name)


# ---------------------------------------------------------------- closed loop, every backend


@pytest.fixture(scope="module", params=PAPER)
def comparison(request, tmp_path_factory):
    """`compare` of every installed backend on one paper trajectory: (folder, summaries by backend)."""
    out = tmp_path_factory.mktemp(request.param)
    names = installed()
    compare(names, "mpo700", request.param, out)
    tables = os.environ.get("SWMRCTL_COMPARISON_TABLES")  # .ci/run prints them after the tests
    if tables:
        Path(tables).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "comparison.md", Path(tables) / f"{request.param}.md")
    return out, {name: json.loads((out / name / "summary.json").read_text()) for name in names}


def test_every_backend_keeps_the_guarantees(comparison):
    _, summaries = comparison
    for name, summary in summaries.items():
        assert summary["solver"] == name
        assert summary["fsm_states"] == FULL_RUN, name
        assert summary["bounds"]["violations"] == 0, name
        assert summary["singularity"]["steering_flips"] == 0, name
        assert summary["final"]["e_p"] < 0.02, name


def test_backends_track_alike(comparison):
    _, summaries = comparison
    for (a, sa), (b, sb) in itertools.combinations(summaries.items(), 2):
        for key, floor in (("e_p_avg", 1e-3), ("e_theta_avg", 1e-3)):
            x, y = sa["tracking"][key], sb["tracking"][key]
            assert abs(x - y) <= max(0.2 * max(x, y), floor), f"{key}: {a} {x:.5f}, {b} {y:.5f}"


def test_comparison_tables_have_a_row_per_backend(comparison):
    out, summaries = comparison
    with open(out / "comparison.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["solver"] for r in rows] == list(summaries)
    for row in rows:
        summary = summaries[row["solver"]]
        assert row["run"] == "ok"
        assert float(row["e_p avg [m]"]) == pytest.approx(summary["tracking"]["e_p_avg"])
        assert float(row["step p99 [ms]"]) == pytest.approx(summary["timing_ms"]["step_p99"])
    table = (out / "comparison.md").read_text()
    assert all(f"| {name} |" in table for name in summaries)


# ---------------------------------------------------------------- installation


def test_full_casadi_beside_acados():
    """comma-deps-acados brings a cut-down casadi; the project's install puts the full one back."""
    require("acados-rti")
    import acados  # noqa: F401
    import casadi

    assert casadi.has_nlpsol("ipopt")


@pytest.mark.parametrize("name", ["cvxpy-sqp", "acados-rti"])
def test_absent_backend_exits_2_naming_its_extra(name, monkeypatch, tmp_path):
    monkeypatch.setattr(solvers.BackendInfo, "installed", lambda info: info.name != name)
    extra = solvers.BACKENDS[name].extra
    result = invoke("track", "--solver", name, "--out", str(tmp_path / "run"), "-q")
    assert result.exit_code == 2
    assert f"pip install -e '.[{extra}]'" in result.output
    assert not (tmp_path / "run").exists()
    with pytest.raises(BadInput, match=rf"'\.\[{extra}\]'"):
        resolve_solvers(f"clarabel-rti,{name}")
    assert name not in resolve_solvers("all")


def test_solvers_lists_every_backend():
    result = invoke("solvers", env={"COLUMNS": "200"})
    assert result.exit_code == 0
    for name in ("clarabel-rti", "casadi-ipopt", "cvxpy-sqp", "acados-rti"):
        assert name in result.output

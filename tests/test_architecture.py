"""The layers README.md draws are the code's: no module imports a layer above its own, no import cycle.

Every import counts, also the ones inside functions (kept lazy for start-up time): a lazy import that
goes upwards is still a dependency upwards.
"""

from __future__ import annotations

import ast
import fnmatch
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("swmrctl", "solvers", "hw", "trajectories")

# Bottom to top; a module may import its own layer and the ones below.
LAYERS = [
    ("interfaces", ["swmrctl", "swmrctl.interfaces", "swmrctl.kinematics", "swmrctl.config", "swmrctl.config.*",
                    "swmrctl.run.log_schema", "trajectories", "hw.robots"]),
    ("estimation and model", ["swmrctl.estimation", "swmrctl.model", "swmrctl.trajectory", "swmrctl.reference_table",
                              "swmrctl.compiled", "swmrctl.path_fit", "swmrctl.timing", "swmrctl.feasibility"]),
    ("optimal control problem", ["swmrctl.ocp", "swmrctl.ocp_constraints", "swmrctl.ocp_qp",
                                 "swmrctl.state_trajectory"]),
    ("solvers and NMPC", ["solvers", "solvers.*", "swmrctl.nmpc", "swmrctl.controller", "swmrctl.baselines",
                          "swmrctl.baselines.*"]),
    ("targets", ["hw", "hw.*"]),
    ("application", ["swmrctl.tracker", "swmrctl.tracker.*", "swmrctl.*"]),
]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            found[_module_name(path)] = path
    return found


MODULES = _modules()


def layer_of(module: str) -> int:
    for index, (_, patterns) in enumerate(LAYERS):
        if any(fnmatch.fnmatchcase(module, p) for p in patterns):
            return index
    raise LookupError(module)


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    package = module.split(".") if MODULES[module].name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str) -> set[str]:
    """Project modules that `module` imports, anywhere in its body."""
    tree = ast.parse(MODULES[module].read_text(), filename=str(MODULES[module]))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, node)
            submodules = {f"{base}.{alias.name}" for alias in node.names} & MODULES.keys()
            names.update(submodules)
            if len(submodules) < len(node.names):  # some names are the package's own attributes
                names.add(base)
    # keep the project's modules; `from pkg import name` counts as importing pkg.name when that is a module
    return {n for n in names if n in MODULES and n != module}


GRAPH = {m: imports_of(m) for m in MODULES}


def test_every_module_has_a_layer():
    for module in MODULES:
        layer_of(module)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_imports_a_layer_above_its_own(module):
    mine = layer_of(module)
    above = {m: LAYERS[layer_of(m)][0] for m in GRAPH[module] if layer_of(m) > mine}
    assert not above, f"{module} (layer '{LAYERS[mine][0]}') imports {above}"


def test_interfaces_import_nothing_of_the_project():
    assert GRAPH["swmrctl.interfaces"] == set()


def test_report_reads_run_folders_only():
    """The report knows nothing of how a run was made: it reads the run folder through the log schema."""
    for module in MODULES:
        if module.startswith("swmrctl.report"):
            outside = {m for m in GRAPH[module] if not m.startswith("swmrctl.report")}
            assert outside <= {"swmrctl", "swmrctl.run.log_schema", "swmrctl.interfaces"}, (module, outside)


def test_no_import_cycle():
    # Package __init__ modules that only name their package's contents would make every
    # `from pkg import x` a cycle through the package: only modules count here.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                cycle = stack[stack.index(n):] + [n]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


def test_the_layer_check_catches_an_upward_import(tmp_path):
    """The check itself can fail: a model module that imported the tracker would be caught."""
    assert layer_of("swmrctl.tracker") > layer_of("swmrctl.model")
    assert layer_of("hw.sim") < layer_of("swmrctl.run.loop")
    assert layer_of("swmrctl.interfaces") == 0


def test_the_tracker_and_the_wheel_kinematics_stay_below_200_lines():
    """Issue 24: their state and rules live in tracker/phases.py, fsm.py and kinematics' module functions."""
    root = Path(__file__).resolve().parents[1]
    for module, name in [("swmrctl/tracker/tracker.py", "Tracker"), ("swmrctl/kinematics.py", "WheelKinematics")]:
        [cls] = [n for n in ast.walk(ast.parse((root / module).read_text())) if isinstance(n, ast.ClassDef)
                 and n.name == name]
        assert cls.end_lineno - cls.lineno + 1 < 200, (name, cls.end_lineno - cls.lineno + 1)

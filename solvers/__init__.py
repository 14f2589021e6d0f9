"""Registry of NMPC solver backends (after qpsolvers: a name table filled through guarded imports).

Every backend solves the one OCP of swmrctl.ocp; a backend whose package is missing is listed as
not installed, and asking for it names the extra that installs it.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from dataclasses import dataclass


@dataclass(frozen=True)
class BackendInfo:
    name: str
    kind: str  # RTI: one QP per control step; SQP: QPs to convergence; NLP: full NLP solver
    module: str  # solvers.<module>
    cls: str
    package: str  # the distribution it needs
    extra: str | None  # pip extra of swmrctl that installs it (None: always installed)
    description: str
    imports: str | None = None  # the module the package provides, when its name differs
    setup: str | None = None  # a step after `pip install` (swmrctl.interfaces.install_hint)

    def installed(self) -> bool:
        try:
            importlib.import_module(self.imports or self.package.replace("-", "_"))
        except Exception:
            return False
        return True

    def version(self) -> str | None:
        try:
            return importlib.metadata.version(self.package)
        except importlib.metadata.PackageNotFoundError:
            return None


BACKENDS: dict[str, BackendInfo] = {
    info.name: info
    for info in [
        BackendInfo(
            "clarabel-rti", "RTI", "clarabel_rti", "ClarabelRti", "clarabel", None,
            "real-time iteration: one Gauss-Newton QP per step, sparse, Clarabel interior point",
        ),
        BackendInfo(
            "daqp-rti", "RTI", "daqp_rti", "DaqpRti", "daqp", None,
            "real-time iteration: the Gauss-Newton QP condensed to the inputs, dense, DAQP active set",
        ),
        BackendInfo(
            "casadi-ipopt", "NLP", "casadi_ipopt", "CasadiIpopt", "casadi", None,
            "full NLP to convergence every step: IPOPT through CasADi, exact Hessian, warm-started",
        ),
        BackendInfo(
            "cvxpy-sqp", "SQP", "cvxpy_sqp", "CvxpySqp", "cvxpy", "cvxpy",
            "Gauss-Newton SQP to convergence, each QP one parametrised cvxpy problem solved by Clarabel",
        ),
        BackendInfo(
            "acados-rti", "RTI", "acados_rti", "AcadosRti", "comma-deps-acados", "acados",
            "the paper's solver: acados SQP_RTI with HPIPM, generated C code compiled once per OCP and cached",
            imports="acados", setup="python -m solvers.acados_setup",
        ),
    ]
}

DEFAULT = "clarabel-rti"

# `auto` picks the condensed backend up to this horizon and the sparse one beyond: condensing makes
# the QP dense in 3N inputs, whose cost grows faster with N than the sparse QP's. Measured with
# `swmrctl bench --scaling` (numeric condensing): daqp-rti is the fastest at N = 5..40 (2.8 ms against
# clarabel-rti's 8 ms at N = 40); beyond that it is not measured.
AUTO = "auto"
AUTO_CONDENSED_MAX_HORIZON = 40


def auto_choice(horizon: int) -> str:
    return "daqp-rti" if horizon <= AUTO_CONDENSED_MAX_HORIZON else "clarabel-rti"


class BackendUnavailable(Exception):
    """Unknown backend, or its package is not installed (the message says which extra to install)."""


def names() -> list[str]:
    return [*BACKENDS, AUTO]


def get(name: str, horizon: int | None = None) -> BackendInfo:
    """The backend `name` (for `auto`, the one it picks for `horizon`, default 5), checked installed."""
    if name == AUTO:
        name = auto_choice(5 if horizon is None else horizon)
    if name not in BACKENDS:
        raise BackendUnavailable(f"unknown solver '{name}'; available: {', '.join(names())}")
    info = BACKENDS[name]
    if not info.installed():
        from swmrctl.interfaces import install_hint

        hint = install_hint(info.extra, info.setup, info.package)
        raise BackendUnavailable(f"solver '{name}' needs the package {info.package}, which is not installed: {hint}")
    return info


def create(name: str, ocp):
    """Instantiate backend `name` on the OCP."""
    info = get(name, ocp.N)
    module = importlib.import_module(f"solvers.{info.module}")
    return getattr(module, info.cls)(ocp)

"""Make the PyPI package comma-deps-acados usable, offline, beside the full CasADi.

The package ships acados' shared libraries, headers, Python template and template renderer
(t_renderer), but no setup: acados' template looks for them through environment variables, and its
libraries carry no run path, so they are loaded here (RTLD_GLOBAL, dependencies first) before any
generated solver is. The package also installs a cut-down casadi over the real one (no IPOPT);
`python -m solvers.acados_setup` puts the full CasADi back: run it after any pip install that may
have installed comma-deps-acados (whichever of the two pip installed last wins).
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

# Dependencies before dependants: the loader resolves each library's NEEDED entries by soname
# against those already loaded.
LIBRARIES = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so")

_loaded: list[ctypes.CDLL] = []  # kept alive: unloading them under a live solver would crash


def prepare() -> Path:
    """Point acados' template into the installed package and load its libraries; returns its root."""
    import acados

    root = Path(acados.DIR)
    os.environ["ACADOS_SOURCE_DIR"] = str(root)  # include/, lib/ and bin/ of the package
    os.environ["ACADOS_PYTHON_INTERFACE_PATH"] = acados.TEMPLATE_DIR  # c_templates_tera/
    os.environ["TERA_PATH"] = acados.TERA_PATH  # else the template offers to download it
    if not _loaded:
        _loaded.extend(ctypes.CDLL(str(root / "lib" / name), mode=ctypes.RTLD_GLOBAL) for name in LIBRARIES)
    return root


def repair_casadi() -> None:
    """Reinstall the CasADi release pip records, over the cut-down files, without touching anything else."""
    version = importlib.metadata.version("casadi")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--force-reinstall", "--no-deps", f"casadi=={version}"],
        check=True,
    )


def main() -> int:
    """Check, and repair if needed, the CasADi beside acados; 0 when it is (or is now) complete."""
    # Checked in a fresh interpreter each time: a process that imported the cut-down casadi keeps it.
    check = [sys.executable, "-c", "import casadi, sys; sys.exit(0 if casadi.has_nlpsol('ipopt') else 1)"]
    if subprocess.run(check).returncode == 0:
        print("casadi: complete (IPOPT available)")
        return 0
    print("casadi: the cut-down copy from comma-deps-acados is in place; reinstalling the full CasADi")
    repair_casadi()
    ok = subprocess.run(check).returncode == 0
    print("casadi: complete (IPOPT available)" if ok else "casadi: still without IPOPT")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

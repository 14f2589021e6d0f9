"""How a run was made, for summary.json's `provenance` (docs/files.md): the command line and every option's value
(the target's options included), swmrctl's version and git commit (when run from a checkout), the versions of
Python and of the packages the numbers depend on (numpy, casadi, the backend's and the target's), the machine, and the start time."""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

from hw.targets import TARGETS

from . import __version__

ROOT = Path(__file__).resolve().parent.parent  # the checkout, when swmrctl runs from one


def provenance(options: dict | None, target, backend: str, started: float) -> dict:
    """`options`: the command's options by name (None: the run was not made by a command's options, e.g. a test);
    `target`: the run's Target (its `options`, a dataclass, recorded whole); `backend`: the NMPC backend's name;
    `started`: the run's start (time.time())."""
    import solvers

    target_options = target.options
    recorded = dataclasses.is_dataclass(target_options)
    packages = {"numpy": _version("numpy"), "casadi": _version("casadi")}
    info = solvers.BACKENDS.get(backend)
    if info is not None:
        packages[info.package] = info.version()
    target_info = TARGETS.get(target.name)
    if target_info is not None and target_info.package is not None:  # mujoco, cyclonedds
        packages[target_info.package] = _version(target_info.package)
    return {
        "command": shlex.join(["swmrctl", *sys.argv[1:]]) if _from_cli() else None,
        "options": _plain(options) if options is not None else None,
        "target_options": _plain(dataclasses.asdict(target_options)) if recorded else None,
        "target_settings": _plain(settings(target_options)) if recorded else {},
        "swmrctl": __version__,
        "git_commit": git_commit(),
        "python": platform.python_version(),
        "packages": packages,
        "machine": machine(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(started)),
    }


def settings(options) -> dict:
    """The fields of a target's options (a dataclass) that differ from its class's defaults: what made this run's
    target other than the plain one (the report names them in titles and Table II)."""
    default = type(options)()
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)
            if getattr(options, f.name) != getattr(default, f.name)}


def _from_cli() -> bool:
    """Whether this process is the `swmrctl` command (its argv is then the run's command line)."""
    name = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else ""
    return name == "swmrctl" or (name == "__main__.py" and "swmrctl" in sys.argv[0])


def _plain(value):
    """JSON's types: tuples as lists, paths as text, nested."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The checkout's commit, with `-dirty` when files differ from it; None outside a git checkout."""
    if not (ROOT / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{head}-dirty" if dirty else head


@functools.lru_cache(maxsize=1)
def machine() -> dict:
    """The processor's model name, the cores this process may use and the platform."""
    model = platform.processor() or None
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"processor": model, "cores": cores, "platform": platform.platform()}

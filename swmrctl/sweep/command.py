"""`swmrctl sweep SPEC --out DIR`: plan the runs, run those without a row on the engine, write every row and
run folder as it comes, and the report at the end."""

from __future__ import annotations

import shutil
from pathlib import Path

from ..errors import BadInput, Interrupted
from .engine import EngineOptions, run_specs
from .plan import RunSpec, plan_runs
from .results import CSV_FILE, Results, columns_for, read_rows

LOGS = ("none", "failed", "all")


class SweepInterrupted(Exception):
    """Ctrl-C: the sweep stopped with every finished row written."""


def keep_files(folder: Path, files: dict) -> None:
    """A run folder's files, as the worker returned them, into `folder` (replaced)."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for name, data in files.items():
        (folder / name).write_bytes(data)


def sweep(spec_path: Path, out: Path, engine: EngineOptions, *, logs: str = "failed", resume: bool = False,
          report: bool = True, shuffle: bool = False) -> list[dict]:
    """The sweep; returns every row (earlier ones too when resumed). Raises BadInput, SweepInterrupted."""
    from ..config import ConfigError
    from .spec import load_spec

    if logs not in LOGS:
        raise BadInput(f"--logs must be one of {', '.join(LOGS)}, got '{logs}'")
    try:
        loaded = load_spec(spec_path)
    except ConfigError as exc:
        raise BadInput(str(exc)) from None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out} is a file, not a folder")
    if (out / CSV_FILE).is_file() and not resume:
        raise BadInput(f"--out {out} holds the results of a sweep already: add --resume to run only the runs "
                       "without a row, or give another folder")
    out.mkdir(parents=True, exist_ok=True)
    try:
        runs = plan_runs(loaded, out.resolve(), logs)
    except ConfigError as exc:
        raise BadInput(str(exc)) from None
    (out / "spec.yaml").write_text(loaded.text, encoding="utf-8")
    earlier = read_rows(out) if resume else []
    planned = {r.run_id for r in runs}
    done = {row["run_id"] for row in earlier if row.get("run_id") in planned}
    todo = [r for r in runs if r.run_id not in done]
    if shuffle:  # a sweep cut short is then a random sample of the whole (the same order every time)
        import random

        random.Random(0).shuffle(todo)
    results = Results(out, columns_for(list(loaded.spec.overrides)), earlier)
    print(f"{len(runs)} runs" + (f", {len(done)} with a row already: running {len(todo)}" if resume else ""),
          flush=True)

    def on_result(spec: RunSpec, result: dict) -> None:
        row = result["row"]
        if result["files"]:
            keep_files(out / "runs" / spec.name, result["files"])
        if result["files"] or (out / "runs" / spec.name / "summary.json").is_file():
            row["run_dir"] = f"runs/{spec.name}"
        row["command"] = spec.command()
        results.add(row)

    try:
        run_specs(todo, engine, on_result, folder_of=lambda spec: out / "runs" / spec.name)
    except (KeyboardInterrupt, Interrupted):
        results.close()
        raise SweepInterrupted(f"interrupted: {len(results.rows)} of {len(runs)} runs have their row in "
                               f"{out / CSV_FILE}; `swmrctl sweep {spec_path} --out {out} --resume` runs the "
                               "rest") from None
    results.close()
    if report:
        from .report import make_report

        make_report(out, print_tables=engine.progress)
    return results.rows

"""`swmrctl tune SPEC.yaml --trials N --out DIR`: an Optuna study of robot-file keys, every trial a small sweep.

    robot: my_robot.yaml
    parameters:                      # dotted robot-file keys; a list key is tuned element-wise
      control.kp: {low: [0.5, 0.5, 0.25], high: [10, 10, 5]}
      nmpc.w_state: {low: 0.01, high: 100, log: true}
      nmpc.horizon: {low: 5, high: 20}  # integers: an integer key
    trajectories: [slalom]
    conditions: {realistic: {steer_lag: 0.05, latency: 1, noise_steering: 0.002}}
    seeds: [1, 2]
    objective: [e_p_avg]             # several: a multi-objective study

Each trial's value is the mean of each objective over its runs (trajectories x conditions x seeds x targets);
its constraint is the number of commands beyond the wheel limits, steering flips, and runs that raised, timed
out or did not end (a trial with any is infeasible). The first trial of a new study is the robot file's own
values (where they lie in the ranges): the baseline. The study lives in DIR/study.journal (a stopped study
resumes) or in `--storage URL` (any Optuna RDB URL), which several processes may share. After every trial:
DIR/trials.csv (every trial of the study) and DIR/best.yaml (the robot file with the best feasible trial's
values).
"""

from __future__ import annotations

import copy
import csv
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, field_validator

from ..config.errors import ConfigError, invalid, show
from ..config.yaml_nodes import Section
from ..errors import BadInput
from .command import SweepInterrupted
from .engine import EngineOptions, dask_client, run_specs
from .spec import Conditions, Names, Seeds, Targets, Trajectories

TUNE_FILE = "tune spec"
JOURNAL = "study.journal"
OBJECTIVES = ("e_p_avg", "e_p_max", "e_theta_avg", "e_theta_max", "final_e_p", "final_e_theta", "final_true_e_p",
              "final_true_e_theta", "e_p_avg_true", "e_theta_avg_true", "slip_max", "step_p50_ms", "step_p99_ms")


class Parameter(Section):
    low: Any
    high: Any
    log: bool = False

    @field_validator("low", "high")
    @classmethod
    def _number_or_list(cls, value: Any) -> Any:
        items = value if isinstance(value, list) else [value]
        if not items or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                for v in items):
            raise invalid(f"must be a finite number or a list of them, got {show(value)}")
        return value


class TuneSpec(Section):
    robot: str
    parameters: dict[str, Parameter]
    trajectories: Trajectories
    conditions: Conditions = Field(default_factory=lambda: {"ideal": {}})
    seeds: Seeds = Field(default_factory=lambda: [0])
    targets: Targets = Field(default_factory=lambda: ["sim"])
    solvers: Names = Field(default_factory=lambda: ["clarabel-rti"])
    controllers: Names = Field(default_factory=lambda: ["nmpc"])
    objective: Names

    @field_validator("objective")
    @classmethod
    def _known(cls, value: list[str]) -> list[str]:
        for i, name in enumerate(value):
            if name not in OBJECTIVES:
                raise invalid(f"unknown objective '{name}'; choose from: {', '.join(OBJECTIVES)}", i)
        return value

    @field_validator("parameters")
    @classmethod
    def _some(cls, value: dict) -> dict:
        if not value:
            raise invalid("must name at least one robot-file key to tune")
        return value


def _config_value(robot, key: str):
    """The value of a dotted key in a validated robot (its default where the file leaves it out), None if unknown."""
    node = robot
    for part in key.split("."):
        node = getattr(node, part, None)
        if node is None:
            return None
    return list(node) if isinstance(node, tuple) else node


def _dimensions(loaded, robot) -> list[tuple]:
    """(name, key, element or None, low, high, log, integer) of every tuned number; ConfigError for a bad range
    or a key the robot file does not have."""
    dims = []
    for key, p in loaded.spec.parameters.items():
        where = ("parameters", key)
        if isinstance(p.low, list) != isinstance(p.high, list) or (isinstance(p.low, list) and
                                                                   len(p.low) != len(p.high)):
            raise loaded.error(where, "low and high must both be numbers or lists of the same length")
        lows, highs = (p.low, p.high) if isinstance(p.low, list) else ([p.low], [p.high])
        for i, (lo, hi) in enumerate(zip(lows, highs)):
            if not lo < hi or (p.log and lo <= 0):
                raise loaded.error(where, f"needs low < high{' and low > 0 (log)' if p.log else ''}, got {lo}, {hi}")
            integer = isinstance(lo, int) and isinstance(hi, int)
            element = i if isinstance(p.low, list) else None
            name = f"{key}[{i}]" if element is not None else key
            dims.append((name, key, element, lo, hi, p.log, integer))
        current = _config_value(robot, key)
        if current is None or isinstance(current, (str, dict)) or not (
                isinstance(current, (int, float)) or all(isinstance(v, (int, float)) for v in current)):
            raise loaded.error(where, "is not a numeric key of the robot file (docs/files.md lists them)")
    return dims


def _apply(base: dict, robot, dims, values: dict) -> dict:
    from .plan import _set_dotted

    data = copy.deepcopy(base)
    lists: dict[str, list] = {}
    for name, key, element, *_ in dims:
        if element is None:
            _set_dotted(data, key, values[name])
            continue
        if key not in lists:
            current = _config_value(robot, key)
            size = sum(1 for d in dims if d[1] == key)
            lists[key] = list(current) if isinstance(current, list) else [current] * size
        lists[key][element] = values[name]
    for key, value in lists.items():
        _set_dotted(data, key, value)
    return data


def _baseline(robot, dims) -> dict | None:
    """The robot file's own values as a trial's parameters, or None when one lies outside its range."""
    out = {}
    for name, key, element, lo, hi, log, integer in dims:
        value = _config_value(robot, key)
        value = value[element] if element is not None and isinstance(value, list) else value
        if not isinstance(value, (int, float)) or not lo <= value <= hi:
            return None
        out[name] = value
    return out


def _storage(out: Path, url: str | None):
    import optuna

    if url is None:
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        return JournalStorage(JournalFileBackend(str(out / JOURNAL)))
    import random
    import time

    kwargs = {"engine_kwargs": {"connect_args": {"timeout": 60}}} if url.startswith("sqlite") else {}
    for attempt in range(6):
        try:
            return optuna.storages.RDBStorage(url, **kwargs)
        except Exception as exc:  # a malformed URL, a driver not installed, a server not reached
            # two processes that start a study at once both create its tables: the later one finds them made
            if type(exc).__name__ in ("OperationalError", "IntegrityError") and attempt < 5:
                time.sleep(0.5 + random.random())
                continue
            raise BadInput(f"--storage {url}: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None


def _feasible(trial) -> bool:
    import optuna

    return trial.state == optuna.trial.TrialState.COMPLETE and trial.user_attrs.get("infeasible", 1) == 0


def best_trial(study):
    """The best feasible complete trial (multi-objective: the Pareto front's best on the first objective)."""
    trials = [t for t in study.get_trials(deepcopy=False) if _feasible(t)]
    if not trials:
        return None
    if len(study.directions) == 1:
        return min(trials, key=lambda t: t.value)
    front = [t for t in trials if not any(all(a <= b for a, b in zip(o.values, t.values)) and o.values != t.values
                                          for o in trials)]
    return min(front, key=lambda t: t.values[0])


def write_trials(study, path: Path, objectives: list[str]) -> None:
    trials = study.get_trials(deepcopy=False)
    params = list(dict.fromkeys(k for t in trials for k in t.params))
    attrs = ("runs", "violations", "flips", "errors", "not_ok", "infeasible", "process")
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(["number", "state", *objectives, *params, *attrs, "started", "finished"])
        for t in trials:
            values = t.values or [None] * len(objectives)
            writer.writerow([t.number, t.state.name, *values, *(t.params.get(p) for p in params),
                             *(t.user_attrs.get(a) for a in attrs), t.datetime_start, t.datetime_complete])


def tune(spec_path: Path, out: Path, trials: int, engine: EngineOptions, *, storage: str | None = None,
         study_name: str | None = None) -> Path:
    """Run `trials` trials of the study; returns DIR/best.yaml. Raises BadInput."""
    import os
    import socket

    import optuna

    from ..config import load_robot
    from ..config.yaml_nodes import read_yaml
    from .plan import plan_runs
    from .results import Results, columns_for
    from .spec import LoadedSpec, RandomRobotsItem, SweepSpec, load_spec

    try:
        loaded = load_spec(spec_path, TuneSpec, TUNE_FILE)
        spec = loaded.spec
        from .plan import _relative

        robot = load_robot(_relative(loaded, spec.robot))
        base, _ = read_yaml(Path(robot.source), "robot file")
        dims = _dimensions(loaded, robot)
        from ..config import robot_from_dict

        for name, key, element, lo, hi, *_ in dims:  # both ends of every range give a valid robot file
            for end in (lo, hi):
                values = {d[0]: (end if d[0] == name else (_baseline(robot, [d]) or {}).get(d[0], d[3])) for d in dims}
                try:
                    robot_from_dict(_apply(base, robot, dims, values), robot.source)
                except ConfigError as err:
                    raise loaded.error(("parameters", key), f"{name} = {end}: robot file key `{err.key}`: "
                                                            f"{err.message}") from None
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        sweep_data = {"robots": [RandomRobotsItem(file=robot.source)], "trajectories": loaded.spec.trajectories, "solvers": spec.solvers,
                      "controllers": spec.controllers, "targets": spec.targets, "conditions": spec.conditions,
                      "seeds": spec.seeds}
        sweep_spec = SweepSpec.model_construct(**sweep_data, overrides={})
        runs = plan_runs(LoadedSpec(sweep_spec, loaded.path, loaded.lines, loaded.text), out.resolve(), "none")
    except ConfigError as exc:
        raise BadInput(str(exc)) from None
    objectives = spec.objective
    sampler = optuna.samplers.TPESampler(n_startup_trials=min(10, max(2, trials // 2)))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(storage=_storage(out, storage), sampler=sampler, load_if_exists=True,
                                study_name=study_name or Path(spec_path).stem,
                                directions=["minimize"] * len(objectives))
    if len(study.directions) != len(objectives):
        raise BadInput(f"the study {study.study_name} has {len(study.directions)} objectives, the spec "
                       f"{len(objectives)}: give another --study or --storage")
    baseline = _baseline(robot, dims)
    if baseline is not None and not study.get_trials(deepcopy=False):
        study.enqueue_trial(baseline, user_attrs={"baseline": True})
    process = f"{socket.gethostname()}:{os.getpid()}"
    trials_dir = out / "trials"

    def objective(trial):
        values = {}
        for name, key, element, lo, hi, log, integer in dims:
            values[name] = (trial.suggest_int(name, lo, hi, log=log) if integer else
                            trial.suggest_float(name, float(lo), float(hi), log=log))
        data = _apply(base, robot, dims, values)
        folder = trials_dir / f"trial-{trial.number}"
        folder.mkdir(parents=True, exist_ok=True)
        text = yaml.safe_dump(data, sort_keys=False)
        (folder / "robot.yaml").write_text(text, encoding="utf-8")
        specs = [replace(r, robot_text=text, robot_file=str((folder / "robot.yaml").resolve())) for r in runs]
        results = Results(folder, columns_for(()), [])

        def on_result(run, result):
            result["row"]["command"] = run.command()
            results.add(result["row"])

        try:
            run_specs(specs, replace(engine, label=f"trial {trial.number}"), on_result, client=client)
        finally:
            results.close()
        rows = results.rows
        tally = {"runs": len(rows), "violations": sum(r.get("violations") or 0 for r in rows),
                 "flips": sum(r.get("flips") or 0 for r in rows), "errors": sum(bool(r.get("error")) for r in rows),
                 "not_ok": sum(not r.get("ok") for r in rows), "process": process}
        tally["infeasible"] = tally["violations"] + tally["flips"] + tally["errors"]
        for k, v in tally.items():
            trial.set_user_attr(k, v)
        trial.set_constraint("infeasible", float(tally["infeasible"]))  # > 0: infeasible
        means = []
        for name in objectives:
            got = [r[name] for r in rows if r.get(name) is not None and math.isfinite(r[name])]
            means.append(sum(got) / len(got) if got else float("inf"))
        return means if len(means) > 1 else means[0]

    def after(study, trial):
        write_trials(study, out / "trials.csv", objectives)
        best = best_trial(study)
        if best is not None:
            data = _apply(base, robot, dims, best.params)
            header = (f"# best of study {study.study_name}: trial {best.number}, "
                      + ", ".join(f"{o} {v:.6g}" for o, v in zip(objectives, best.values)) + " (swmrctl tune)\n")
            (out / "best.yaml").write_text(header + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")

    with dask_client(engine) as client:
        try:
            study.optimize(objective, n_trials=trials, callbacks=[after], catch=())
        except KeyboardInterrupt:
            raise SweepInterrupted(f"interrupted: the study keeps its finished trials ({out / 'trials.csv'}); run "
                                   "`swmrctl tune` again to go on") from None
    best = out / "best.yaml"
    if not best.is_file():
        raise BadInput(f"no feasible trial yet in study {study.study_name} (every one had violations, flips or "
                       f"errors): see {out / 'trials.csv'}")
    print(f"best: {best}; trials: {out / 'trials.csv'}")
    return best

"""A sweep's runs: the spec's cross product, each a RunSpec (file contents and options, never objects), and the
files a run is repeated from (DIR/robots/, DIR/trajectories/), written before any run starts."""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..config.errors import ConfigError
from .spec import SWEEP_FILE, TRACK_FLAGS, LoadedSpec

AXES = ("robot", "trajectory", "solver", "controller", "target", "condition", "seed")


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs for one run: the files' texts and the options of `swmrctl track`."""

    axes: dict  # robot, trajectory, solver, controller, target, condition, seed, and each override key
    robot_text: str  # the robot file, overrides applied
    robot_file: str  # where the sweep wrote it (the repeat command names it)
    trajectory_text: str
    trajectory_file: str
    files: dict = field(default_factory=dict)  # other files beside the trajectory (a samples CSV): name -> text
    condition: dict = field(default_factory=dict)  # the condition's simulator options (spec keys)
    duration: float = 0.0  # s, the reference's
    feasible: bool | None = None  # the reference within the robot's bounds (feasible.shortest_duration)
    logs: str = "failed"  # none | failed | all: whether the run folder keeps log.csv
    without: tuple = ()  # FSM states removed (ablations, as `swmrctl track --without`)

    @property
    def run_id(self) -> str:
        """A hash of what the run is made of: the same run in another sweep, or resumed, has the same id."""
        body = json.dumps([self.robot_text, self.trajectory_text, sorted(self.files.items()), self.axes["solver"],
                           self.axes["controller"], self.axes["target"], sorted(self.condition.items()),
                           self.axes["seed"], *([sorted(self.without)] if self.without else [])], sort_keys=True)
        return hashlib.sha256(body.encode()).hexdigest()[:16]

    @property
    def name(self) -> str:
        """The run's folder name under DIR/runs/."""
        a = self.axes
        parts = [a["robot"], a["trajectory"], a["solver"], a["controller"], a["target"], a["condition"],
                 f"s{a['seed']}", self.run_id[:8]]
        return re.sub(r"[^A-Za-z0-9_.+-]", "_", "-".join(str(p) for p in parts))

    def command(self, out: str | None = None) -> str:
        """The one `swmrctl track ...` command that repeats this run alone."""
        a = self.axes
        words = ["swmrctl", "track", "--robot", self.robot_file, "--trajectory", self.trajectory_file,
                 "--solver", a["solver"], "--controller", a["controller"], "--target", a["target"]]
        for key, value in self.condition.items():
            if a["target"] == "mujoco" and key in ("steer_lag", "drive_lag"):
                continue  # the physics' servos have their own dynamics (worker.py)
            words += [TRACK_FLAGS[key], f"{value:g}"]
        words += ["--seed", str(a["seed"])]
        for state in self.without:
            words += ["--without", state]
        if out:
            words += ["--out", out]
        import shlex

        return " ".join(shlex.quote(w) for w in words)


def _get_dotted(data: dict, key: str) -> Any:
    """The value at a dotted key of a robot file's data, None where it is not set."""
    from ..run.log_schema import dotted_value

    return dotted_value(data, key)


def _set_dotted(data: dict, key: str, value: Any) -> None:
    node = data
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise KeyError(part)
    node[parts[-1]] = value


def _robot_bases(loaded: LoadedSpec, out: Path) -> list[tuple[str, dict, str, int]]:
    """(name, data, text, spec index) of every robot before overrides; random ones written to out/robots/."""
    from ..config import load_robot
    from ..config.yaml_nodes import read_yaml
    from .randoms import random_robot

    robots = []
    for i, entry in enumerate(loaded.spec.robots):
        if entry.random is not None:
            r = entry.random
            rng = np.random.default_rng(r.seed)
            for k in range(r.count):
                name = f"random{r.seed}-{k}"
                data = random_robot(rng, r.wheels, name)
                robots.append((name, data, yaml.safe_dump(data, sort_keys=False), i))
            continue
        ref = _relative(loaded, entry.file)
        robot = load_robot(ref)  # ConfigError naming the robot file
        data, _ = read_yaml(Path(robot.source), "robot file")
        robots.append((Path(entry.file).name.removesuffix(".yaml"), data,
                       Path(robot.source).read_text(encoding="utf-8"), i))
    names = [r[0] for r in robots]
    dupes = {n for n in names if names.count(n) > 1}
    if dupes:
        raise loaded.error(("robots",), f"names the robot {sorted(dupes)[0]} twice")
    return robots


def _relative(loaded: LoadedSpec, ref: str) -> str:
    """A file named in the spec, relative to the spec's folder when it is there; else as given (a shipped name)."""
    here = loaded.path.parent / ref
    return str(here) if here.is_file() else ref


def _override_sets(loaded: LoadedSpec) -> list[dict]:
    keys = list(loaded.spec.overrides)
    return [dict(zip(keys, values)) for values in itertools.product(*(loaded.spec.overrides[k] for k in keys))]


def _robots(loaded: LoadedSpec, out: Path) -> list[tuple[str, dict, str, str]]:
    """(axis name, overrides, robot text, file written) of every robot and override set; each validated."""
    from ..config import robot_from_dict

    folder = out / "robots"
    folder.mkdir(parents=True, exist_ok=True)
    result = []
    for name, data, text, index in _robot_bases(loaded, out):
        for overrides in _override_sets(loaded):
            body = copy.deepcopy(data)
            for key, value in overrides.items():
                try:
                    _set_dotted(body, key, value)
                except KeyError:
                    raise loaded.error(("overrides", key), f"robot {name} has no mapping at this key") from None
            label = " ".join(f"{k}={json.dumps(v)}" for k, v in overrides.items())
            try:
                robot_from_dict(body, f"{name} with {label}" if label else name)
            except ConfigError as err:
                where = ("overrides", next(iter(overrides))) if overrides else ("robots", index)
                raise loaded.error(where, f"robot {name}{' with ' + label if label else ''}: key `{err.key}`: "
                                          f"{err.message}") from None
            if overrides:
                digest = hashlib.sha256(label.encode()).hexdigest()[:8]
                file = folder / f"{name}--{digest}.yaml"
                body_text = f"# {name} with {label} (swmrctl sweep)\n" + yaml.safe_dump(body, sort_keys=False)
            else:
                file = folder / f"{name}.yaml"
                body_text = text
            file.write_text(body_text, encoding="utf-8")
            result.append((name, overrides, body_text, str(file)))
    return result


@dataclass
class _Trajectory:
    name: str
    text: str
    file: str
    files: dict
    feasible: bool | None
    duration: float


def _trajectories(loaded: LoadedSpec, out: Path, robots: dict[str, Any]) -> dict[str, list[_Trajectory]]:
    """Per robot name, its trajectories: the spec's files, and random ones made for that robot (written to
    out/trajectories/NAME--ROBOT.yaml)."""
    from ..config import load_trajectory
    from ..trajectory import build_reference
    from .feasible import shortest_duration
    from .randoms import random_trajectory

    folder = out / "trajectories"
    folder.mkdir(parents=True, exist_ok=True)
    given = []
    for i, entry in enumerate(loaded.spec.trajectories):
        if entry.random is not None:
            given.append((i, entry.random))
            continue
        cfg = load_trajectory(_relative(loaded, entry.file))
        reference = build_reference(cfg)
        files = {}
        if getattr(cfg.path, "file", None):
            files = {Path(cfg.path.file).name: Path(cfg.path.file).read_text(encoding="utf-8")}
        given.append((i, (cfg, reference, files)))
    per_robot: dict[str, list[_Trajectory]] = {}
    for robot_name, robot in robots.items():
        mine = per_robot.setdefault(robot_name, [])
        for i, entry in given:
            if isinstance(entry, tuple):
                cfg, reference, files = entry
                if cfg.start_steering is not None and len(cfg.start_steering) != robot.n:
                    raise loaded.error(("trajectories", i), f"trajectory {cfg.name} sets start_steering for "
                                       f"{len(cfg.start_steering)} wheels, robot {robot_name} has {robot.n}")
                mine.append(_Trajectory(cfg.name, Path(cfg.source).read_text(encoding="utf-8"), cfg.source, files,
                                        reference.duration >= shortest_duration(robot, reference, margin=1.0),
                                        reference.duration))
                continue
            # the same seed gives the same trajectories for the same robot
            rng = np.random.default_rng([entry.seed, int(hashlib.sha256(robot_name.encode()).hexdigest()[:8], 16)])
            for k in range(entry.count):
                name = f"random{entry.seed}-{k}"
                stem = f"{name}--{robot_name}"
                try:
                    made = random_trajectory(rng, robot, k, name, entry.size, entry.infeasible, f"{stem}.csv",
                                             folder, entry.max_duration)
                except RuntimeError as exc:
                    raise loaded.error(("trajectories", i, "random"), f"for robot {robot_name}: {exc}; give a "
                                       "larger max_duration or a smaller size") from None
                text = (f"# {name}, drawn for robot {robot_name} (swmrctl sweep); "
                        f"{'within' if made.feasible else 'beyond'} its bounds\n" + yaml.safe_dump(made.data,
                                                                                                sort_keys=False))
                file = folder / f"{stem}.yaml"
                file.write_text(text, encoding="utf-8")
                files = {f"{stem}.csv": made.samples} if made.samples is not None else {}
                mine.append(_Trajectory(name, text, str(file), files, made.feasible,
                                        float(made.data["timing"]["duration"])))
    return per_robot


def single_run(robot_ref, trajectory_ref, solver: str, *, controller: str = "nmpc", target: str = "sim",
               without=(), logs: str = "all") -> RunSpec:
    """The RunSpec of one `swmrctl track` run of these files (compare, paper); raises ConfigError."""
    from ..config import load_robot, load_trajectory
    from ..trajectory import build_reference

    robot, traj = load_robot(robot_ref), load_trajectory(trajectory_ref)
    reference = build_reference(traj)
    files = {}
    if getattr(traj.path, "file", None):
        files = {Path(traj.path.file).name: Path(traj.path.file).read_text(encoding="utf-8")}
    axes = {"robot": robot.name, "trajectory": traj.name, "solver": solver, "controller": controller, "target": target,
            "condition": "default", "seed": 0}
    return RunSpec(axes, Path(robot.source).read_text(encoding="utf-8"), str(robot.source),
                   Path(traj.source).read_text(encoding="utf-8"), str(traj.source), files, {}, reference.duration,
                   None, logs, tuple(without))


def plan_runs(loaded: LoadedSpec, out: Path, logs: str = "failed") -> list[RunSpec]:
    """Every run of the spec, in the order of its keys; writes DIR/robots/ and DIR/trajectories/. Raises
    ConfigError (a file named in the spec, or the spec itself, at its key and line)."""
    import solvers as registry

    from ..baselines import CONTROLLERS
    from ..config import robot_from_dict

    spec = loaded.spec
    for i, solver in enumerate(spec.solvers):
        try:
            registry.get(solver)
        except registry.BackendUnavailable as exc:
            raise loaded.error(("solvers", i), str(exc)) from None
        except (KeyError, LookupError):
            raise loaded.error(("solvers", i), f"unknown solver '{solver}'; choose from: "
                                               f"{', '.join(registry.BACKENDS)}") from None
    for i, controller in enumerate(spec.controllers):
        if controller not in CONTROLLERS:
            raise loaded.error(("controllers", i), f"unknown controller '{controller}'; choose from: "
                                                   f"{', '.join(CONTROLLERS)}")
    if "mujoco" in spec.targets:
        import importlib.util

        if importlib.util.find_spec("mujoco") is None:
            raise loaded.error(("targets", spec.targets.index("mujoco")),
                               "target mujoco needs the package mujoco: pip install 'swmrctl[mujoco]'")
    robots = _robots(loaded, out)
    configs = {}
    for name, overrides, text, file in robots:
        configs.setdefault(name, robot_from_dict(yaml.safe_load(text), name))
    trajectories = _trajectories(loaded, out, configs)
    runs = []
    for name, overrides, text, file in robots:
        for traj in trajectories[name]:
            for solver, controller, target, (condition, options), seed in itertools.product(
                    spec.solvers, spec.controllers, spec.targets, spec.conditions.items(), spec.seeds):
                axes = {"robot": name, "trajectory": traj.name, "solver": solver, "controller": controller,
                        "target": target, "condition": condition, "seed": seed, **overrides}
                runs.append(RunSpec(axes, text, file, traj.text, traj.file, traj.files, dict(options), traj.duration,
                                    traj.feasible, logs))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        seen = {}
        for r in runs:
            if r.run_id in seen:
                raise ConfigError(loaded.path, f"two runs are the same run ({seen[r.run_id]} and {r.axes}): "
                                  "a robot or trajectory listed twice under other names?", None, 1, SWEEP_FILE)
            seen[r.run_id] = r.axes
    return runs

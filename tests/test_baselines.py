"""The ablations (`--without starting|stopping`), the baseline controllers (`--controller kinematic|dfl`),
`compare --controllers` and `swmrctl paper`, on the simulator. The fakes of the ROS targets run them in
test_mpo700.py and test_ros2_control.py."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from swmrctl.scenario import build_scenario, execute, make_target
from swmrctl.baselines import CONTROLLERS
from swmrctl.baselines.kinematic import TwistFollower
from swmrctl.config import load_robot
from swmrctl.interfaces import State
from swmrctl.kinematics import WheelKinematics
from swmrctl.run.log_schema import LOG_FILE, SUMMARY_FILE
from swmrctl.tracker import fsm

from conftest import FULL_RUN, invoke, shipped_data, write_yaml

ROBOT = load_robot("mpo700")
BOUNDS = ROBOT.bounds
TOL = 1e-9


def run(trajectory: str, controller: str = "nmpc", without=()):
    scenario = build_scenario("mpo700", trajectory, "clarabel-rti", controller=controller, without=without)
    target = make_target("sim", scenario)
    log, summary = execute(scenario, target, "clarabel-rti", "sim", keep_rows=True)
    return log, summary


def assert_sent_within_bounds(log) -> None:
    for row in log.rows:
        assert np.all(np.abs(row.cmd.steer_rate) <= BOUNDS.steer_velocity[1] + TOL)
        assert np.all(np.abs(row.cmd.drive_velocity) <= BOUNDS.drive_velocity[1] + TOL)


def short_line(folder, duration=4.0, name="short-line"):
    data = shipped_data("trajectory", "line")
    data["name"] = name
    data["path"]["to"] = [0.6, 0.3]
    data["timing"] = {"duration": duration, "profile": "smooth", "ramp": 1.0}
    return write_yaml(folder, f"{name}.yaml", data)


# --- the rule tables ---------------------------------------------------------------------------------------------


def names(rules):
    return [rule.name for rule in rules]


def test_each_variant_is_the_paper_table_with_rules_removed_and_replaced():
    assert fsm.rule_table() is fsm.RULES
    without_starting = fsm.rule_table(without=frozenset({"starting"}))
    assert fsm.differences(without_starting) == {
        "removed": ["trajectory_available", "start_speed_reached", *fsm.FINAL_APPROACH_RULES],
        "added": ["moving_from_rest"]}
    assert names(without_starting).index("moving_from_rest") == fsm.RULE_NAMES.index("trajectory_available")
    without_stopping = fsm.rule_table(without=frozenset({"stopping"}))
    assert fsm.differences(without_stopping)["added"] == ["overrun_safety_stop", "no_plan_safety_stop"]
    assert not {"turns_back", "nearest_rest", "overrun", "no_plan"} & set(names(without_stopping))
    for variant in (without_starting, without_stopping, fsm.rule_table(kinematic=True)):
        assert not set(fsm.FINAL_APPROACH_RULES) & set(names(variant))  # the paper's states, nothing mends their ends
    both = fsm.rule_table(without=frozenset({"starting", "stopping"}))
    assert set(fsm.differences(both)["removed"]) == (set(fsm.differences(without_starting)["removed"])
                                                    | set(fsm.differences(without_stopping)["removed"]))
    kinematic = fsm.rule_table(kinematic=True)
    assert State.STARTING not in {rule.next for rule in kinematic}
    assert names(kinematic)[:4] == names(fsm.RULES)[:4]  # NoICR and Ready as the paper's
    with pytest.raises(ValueError):
        fsm.rule_table(kinematic=True, without=frozenset({"stopping"}))
    with pytest.raises(ValueError):
        fsm.rule_table(without=frozenset({"moving"}))


# --- the kinematic controller on its own -------------------------------------------------------------------------


def follower():
    return TwistFollower(WheelKinematics(ROBOT.positions, ROBOT.caster_offset), BOUNDS, ROBOT.control.kp, 1 / 75)


def test_the_follower_flips_to_the_nearest_angle_with_the_drive_reversed():
    f = follower()
    beta = np.full(4, np.pi)  # every wheel pointing backwards
    out = f.step(np.zeros(3), beta, np.zeros(3), np.array([0.3, 0.0, 0.0]))  # reference: forward at 0.3 m/s
    np.testing.assert_allclose(out.command.steer_rate, 0.0, atol=1e-12)  # no wheel turns by pi
    np.testing.assert_allclose(out.command.drive_velocity, -0.3, atol=1e-12)


def test_the_follower_holds_the_angle_at_low_speed_and_desaturates_by_one_factor():
    f = follower()
    beta = np.array([0.3, -0.2, 0.1, 0.0])
    out = f.step(np.zeros(3), beta, np.zeros(3), np.array([0.0, 0.001, 0.0]))  # 1 mm/s sideways: below the hold
    np.testing.assert_allclose(out.command.steer_rate, 0.0, atol=1e-12)
    fast = f.step(np.zeros(3), np.zeros(4), np.zeros(3), np.array([1.8, 0.0, 0.0]))  # twice the drive limit
    np.testing.assert_allclose(np.abs(fast.command.drive_velocity), BOUNDS.drive_velocity[1], rtol=1e-12)
    assert fast.desaturated
    np.testing.assert_allclose(fast.twist, [0.9, 0.0, 0.0], atol=1e-12)


def test_the_follower_sends_a_steering_position_target_as_a_one_period_rate():
    f = follower()
    out = f.step(np.zeros(3), np.zeros(4), np.zeros(3), np.array([0.0, 0.3, 0.0]))  # sideways: pi/2 away
    np.testing.assert_allclose(np.abs(out.command.steer_rate), (np.pi / 2) * 75, rtol=1e-9)
    np.testing.assert_array_equal(out.command.beta, np.zeros(4))  # beta: where the wheel is, as every command
    # the caster term carries what the wheel's drive can reach, the steering bound
    assert np.max(np.abs(out.command.drive_velocity)) == pytest.approx(0.3 + ROBOT.caster_offset * 2.0)


# --- each controller in the simulator ----------------------------------------------------------------------------


@pytest.mark.parametrize("controller", ["kinematic", "dfl"])
def test_each_baseline_tracks_the_line_and_ends_at_rest(controller):
    log, summary = run("line", controller)
    assert summary["controller"] == controller and summary["solver"] == "none"
    expected = ["Ready", "Moving", "Ready"] if controller == "kinematic" else FULL_RUN
    assert summary["fsm_states"] == expected
    assert summary["tracking"]["e_p_max"] < 0.02 and summary["final"]["e_p"] < 0.01
    assert_sent_within_bounds(log)
    assert np.all(log.rows[-1].cmd.drive_velocity == 0.0)


def test_dfl_applies_algorithm_1s_first_input():
    log, _ = run("line", "dfl")
    moving = [r for r in log.rows if r.info.state is State.MOVING]
    assert moving and all(np.isnan(r.info.solve_ms) for r in moving)  # no backend was called


# --- the ablations -----------------------------------------------------------------------------------------------


def test_without_stopping_the_end_of_the_quick_slalom_asks_for_fast_steering():
    """Paper Fig. 7: the largest steering rate at the end is several times the full method's; nothing sent beyond
    the bounds; the run ends with the safety stop after the overrun."""
    _, full = run("quick-slalom")
    log, ablated = run("quick-slalom", without=("stopping",))
    assert ablated["without"] == ["stopping"]
    assert ablated["moving_ended_by"] == "overrun_safety_stop"
    assert ablated["end_of_run"]["steer_velocity_max_abs"] > 4 * full["end_of_run"]["steer_velocity_max_abs"]
    assert ablated["solver_failures"] == 0 and ablated["fallback_steps"] == 0
    assert_sent_within_bounds(log)
    assert ablated["fsm_states"][-1] == "Ready" and np.all(log.rows[-1].cmd.drive_velocity == 0.0)
    # the safety stop decelerates within the bound
    a_max = BOUNDS.drive_acceleration[1]
    stops = [r for r in log.rows if r.info.state is State.STOPPING]
    assert stops and all(abs(r.info.u[0]) <= a_max for r in stops)


def test_without_starting_the_nmpc_fails_from_rest_and_the_run_exits_1_with_a_complete_folder(tmp_path):
    out = tmp_path / "run"
    result = invoke("track", "--trajectory", "quick-slalom", "--without", "starting", "--out", str(out), "-q")
    assert result.exit_code == 1
    message = result.output.strip()
    assert "v_1S = 0" in message and "Traceback" not in message
    summary = json.loads((out / SUMMARY_FILE).read_text())
    assert summary["without"] == ["starting"] and summary["solver_failures"] >= 1
    assert summary["moving_ended_by"] == "no_plan" and summary["bounds"]["violations"] == 0
    with open(out / LOG_FILE) as fh:
        assert len(list(csv.reader(fh))) == summary["steps"] + 1


@pytest.mark.parametrize("args,needle", [
    (["--without", "moving"], "--without takes one of"),
    (["--controller", "pid"], "unknown controller"),
    (["--controller", "kinematic", "--without", "stopping"], "kinematic controller does not use"),
])
def test_bad_controller_options_exit_2(tmp_path, args, needle):
    result = invoke("track", *args, "--out", str(tmp_path / "never"), "-q")
    assert result.exit_code == 2 and needle in result.output
    assert not (tmp_path / "never").exists()


# --- compare --controllers and paper -----------------------------------------------------------------------------


def test_compare_controllers_writes_a_row_and_a_run_folder_each(tmp_path):
    trajectory = short_line(tmp_path)
    out = tmp_path / "cmp"
    result = invoke("compare", "--controllers", "nmpc,kinematic,dfl", "--trajectory", str(trajectory),
                    "--out", str(out), "--no-report")
    assert result.exit_code == 0, result.output
    with open(out / "comparison.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [row["controller"] for row in rows] == list(CONTROLLERS)
    assert all(row["run"] == "ok" for row in rows)
    for row in rows:
        summary = json.loads((out / row["controller"] / SUMMARY_FILE).read_text())
        assert summary["controller"] == row["controller"]
        assert int(row["violations"]) == summary["bounds"]["violations"]
    assert {"max slip [m/s]", "min joint speed [m/s]", "steering flips"} <= set(rows[0])
    assert "| nmpc | clarabel-rti | ok |" in (out / "comparison.md").read_text()


def test_paper_on_a_short_scenario_set_writes_every_figure_and_reuses_its_runs(tmp_path):
    from swmrctl.paper import FIGURES, Scenarios, paper

    line = str(short_line(tmp_path))
    scenarios = Scenarios(quick_slalom=line, circle_tangent=line, circle_inward=line, slalom=line, infeasible=line)
    out = tmp_path / "paper"
    index = paper(out, scenarios=scenarios, progress=False)
    text = index.read_text()
    for figure in FIGURES:
        assert (out / "figures" / f"{figure.stem}.png").is_file()
        assert figure.says in text
    assert "Table II" in text and "Without Stopping" in text and "Without Starting" in text
    assert "exits with status 1" in text  # the run without Starting fails as the paper says
    assert_table2_on_every_installed_target(out, text)
    summary = out / "runs" / "quick-slalom-nmpc" / SUMMARY_FILE
    made = summary.stat().st_mtime_ns
    paper(out, scenarios=scenarios, progress=False)
    assert summary.stat().st_mtime_ns == made  # reused
    paper(out, scenarios=scenarios, progress=False, force=True)
    assert summary.stat().st_mtime_ns != made
    with open(out / "baselines.csv") as fh:
        assert len(list(csv.reader(fh))) == 1 + 5 * len(CONTROLLERS)


def assert_table2_on_every_installed_target(out, text):
    """The page's Table II: each Table II trajectory on the simulator and, where the package is installed, in
    MuJoCo with odometry; every row holds the true pose's errors; `swmrctl report` of the folders gives the
    same rows."""
    import importlib.util

    from swmrctl.paper import TABLE2_ROLES, table2_runs
    from swmrctl.report import load_run
    from swmrctl.report.table2 import table2_markdown, table2_rows

    mujoco = importlib.util.find_spec("mujoco") is not None
    targets = ("sim", "mujoco") if mujoco else ("sim",)
    if not mujoco:
        assert "the package `mujoco` is not installed" in text
    runs = table2_runs(targets)
    assert [(run.role, run.target) for run in runs] == [(role, t) for role in TABLE2_ROLES for t in targets]
    loaded = [load_run(out / "runs" / run.name) for run in runs]
    assert [run.summary["target"] for run in loaded] == [run.target for run in runs]
    rows = table2_rows(loaded)
    assert [row.target for row in rows] == [run.target for run in runs]  # a short line: no paper row
    for row, run in zip(rows, loaded):
        truth = run.summary["tracking_true"]
        assert row.pose == "true"
        assert row.errors == (truth["e_p_avg"], truth["e_p_max"], truth["e_theta_avg"], truth["e_theta_max"])
    if mujoco:
        odometry = [run for run in loaded if run.summary["target"] == "mujoco"]
        assert len(odometry) == len(TABLE2_ROLES) and all(run.truth_differs for run in odometry)
        assert all(f"| {run.name} | mujoco |" in text for run in odometry)
    assert table2_markdown(rows) in text  # the rows `swmrctl report` gives of those folders

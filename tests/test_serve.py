"""`swmrctl serve`: the path checks, the tracker that can be told to stop, and the process itself on loopback DDS
(its own domain and namespace per test) following, rejecting, cancelling and replacing paths on the simulator,
the fake MPO-700 drive and the fake ros2_control base. Real time on a busy machine: generous timeouts, outcomes
asserted, never timings."""

from __future__ import annotations

import json
import math
import signal

import numpy as np
import pytest

from swmrctl.serve.paths import PathInput, PathRejected, check_path, start_problem

FRAMES = ("odom",)


def path_input(poses, times=None, frame="odom", quaternions=None) -> PathInput:
    poses = np.asarray(poses, float).reshape(-1, 3)
    m = len(poses)
    q = np.column_stack([np.zeros((m, 2)), np.sin(poses[:, 2] / 2), np.cos(poses[:, 2] / 2)])
    return PathInput(frame, 0.0, np.zeros(m) if times is None else np.asarray(times, float),
                     np.column_stack([poses[:, :2], np.zeros(m)]), q if quaternions is None else np.asarray(quaternions))


LINE = [[0.1 * k, 0.0, 0.0] for k in range(11)]


@pytest.mark.parametrize("make,reason", [
    (lambda: path_input([[0, 0, 0]]), "one pose"),
    (lambda: path_input([[0, 0, 0], [float("nan"), 0, 0]]), "pose 1 has a value that is not finite"),
    (lambda: path_input(LINE, times=[0, 1, 2, 3, 2.5, 5, 6, 7, 8, 9, 10]), "pose 4 is stamped"),
    (lambda: path_input(LINE, times=[0, 1, 1, 2, 3, 4, 5, 6, 7, 8, 9]), "must increase strictly"),
    (lambda: path_input(LINE, frame="map"), "unknown frame 'map'"),
    (lambda: path_input(LINE, quaternions=np.zeros((11, 4))), "zero quaternion"),
    (lambda: path_input([[1, 1, 0]] * 5), "every pose of the path is the same"),
    (lambda: path_input([[0, 0, 0], [2e4, 0, 0]]), "x and y must be in"),
])
def test_a_bad_path_is_rejected_with_its_reason(make, reason):
    with pytest.raises(PathRejected, match=reason):
        check_path(make(), FRAMES, 0.3, 0.5)


def test_a_geometric_path_is_timed_at_the_serve_speed():
    checked = check_path(path_input(LINE), FRAMES, 0.25, 0.5)
    assert not checked.timed
    # 1 m at 0.25 m/s: 4 s of cruise, and the smooth profile's ramps (duration / 4 each) on top.
    assert checked.duration == pytest.approx(4.0 * 4 / 3)
    assert checked.times[-1] == pytest.approx(4.0) and np.all(np.diff(checked.times) > 0)
    # A turn on the spot is timed by the angular speed.
    turn = check_path(path_input([[0, 0, 0], [0, 0, 1.0], [0, 0, 2.0]]), FRAMES, 0.25, 0.5)
    assert turn.times[-1] == pytest.approx(4.0) and len(turn.times) >= 4  # made up to the CSV's four rows


def test_a_timed_path_keeps_its_times_from_its_first_pose():
    checked = check_path(path_input(LINE, times=1000.0 + np.arange(11) * 0.5), FRAMES, 0.3, 0.5)
    assert checked.timed and checked.duration == pytest.approx(5.0)
    np.testing.assert_allclose(checked.times, np.arange(11) * 0.5)
    # Its trajectory file is a samples path with its own times (no timing), read back as the track's are.
    assert checked.trajectory("p", "path.csv") == {"name": "p", "path": {"type": "samples", "file": "path.csv"},
                                                   "smoothing": {"tolerance": 0.0}}


def test_headings_come_from_quaternions_of_any_norm_and_tilt():
    q = np.array([[0, 0, math.sin(0.4), math.cos(0.4)]] * 11) * 3.0  # not normalised: yaw 0.8 all the same
    checked = check_path(path_input(LINE, quaternions=q), FRAMES, 0.3, 0.5)
    np.testing.assert_allclose(checked.poses[:, 2], 0.8)


def test_start_tolerance():
    assert start_problem(np.array([0.05, 0.0, 0.1]), np.zeros(3), 0.1, 0.2) is None
    assert "does not start at the robot" in start_problem(np.array([0.5, 0.0, 0.0]), np.zeros(3), 0.1, 0.2)
    assert start_problem(np.array([0.0, 0.0, 2 * math.pi]), np.zeros(3), 0.1, 0.2) is None  # mod 2 pi


# ------------------------------------------------------------------------------------ the requested stop

@pytest.mark.parametrize("when", ["Starting", "Moving", "NoICR"])
def test_a_requested_stop_brings_the_base_to_rest_by_the_stop_planner(when):
    """Told to stop in Moving (or Starting), the tracker stops along the ICR of the moment within the drives'
    deceleration bound and the run ends at rest, short of the reference's end, no wheel beyond its limits; told to
    stop at rest (NoICR) it ends there."""
    from hw.sim import Simulator
    from swmrctl.scenario import build_scenario
    from swmrctl.interfaces import State
    from swmrctl.kinematics import WheelKinematics
    from swmrctl.run.loop import run_loop
    from swmrctl.serve.stops import StoppableTracker

    scenario = build_scenario("mpo700", "quick-slalom", "clarabel-rti")
    robot = scenario.robot
    tracker = StoppableTracker(scenario.controller, scenario.reference)
    beta = np.zeros(robot.n) + (0.0 if when != "NoICR" else 1.0)  # off the start configuration: NoICR first
    sim = Simulator(WheelKinematics(robot.positions, robot.caster_offset), robot.bounds, tracker.period,
                    scenario.start_pose, beta)
    seen = {"steps": 0}

    def on_step(t, state):
        seen["steps"] += 1
        moving_long = state == State.MOVING and tracker.reference_time(t) > 3.0
        if (state.value == when and (when != "Moving" or moving_long)) and tracker.stop_request is None:
            seen["at"] = t
            tracker.request_stop("test")

    log = run_loop(tracker, sim, 120.0, on_step=on_step, keep_rows=True)
    assert tracker.finished and "at" in seen
    states = [row.info.state for row in log.rows]
    assert states[-1] == State.READY
    after = states[states.index(State(when)) if when != "Moving" else 0:]
    if when == "NoICR":
        assert State.STARTING not in states and any("stop requested at rest" in e for _, e in log.events)
    else:
        assert State.STOPPING in after and any("stop requested: stopping" in e for _, e in log.events)
    assert log.violations == 0 and int(np.sum(log.steps["flips"])) == 0
    assert np.all(log.rows[-1].cmd.drive_velocity == 0.0)
    if when != "NoICR":  # (NoICR's wheels counter-roll as they steer: the caster offset; the base stays)
        # Within the deceleration bound: the drive commands change by no more than a_max a period (and a margin).
        drives = np.array([row.cmd.drive_velocity for row in log.rows])
        a_max = max(abs(v) for v in robot.bounds.drive_acceleration)
        assert np.max(np.abs(np.diff(drives, axis=0))) <= a_max * tracker.period * 1.05 + 1e-9
    final = scenario.reference.final_pose()
    assert math.hypot(*(sim.pose[:2] - final[:2])) > 0.5  # stopped short of the end
    if when == "NoICR":
        np.testing.assert_allclose(sim.pose, scenario.start_pose, atol=1e-9)  # the base never moved


# ------------------------------------------------------------------------------- the process, on the simulator

from conftest import LOADED_OVERRUN  # noqa: E402 (the loop-stall watchdog these runs tolerate)


def robot_file(tmp_path, name="mpo700", **hardware) -> str:
    """A copy of a shipped robot file with `hardware` keys changed (serve={...}, pose_source=...)."""
    import yaml

    from swmrctl.config import load_robot

    source = load_robot(name).source
    data = yaml.safe_load(open(source).read())
    for key, value in hardware.items():
        if isinstance(value, dict):
            data["hardware"].setdefault(key, {}).update(value)
        else:
            data["hardware"][key] = value
    path = tmp_path / f"{name}-serve.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


@pytest.fixture
def bus(sim_serve_bus):
    return sim_serve_bus


def test_serve_rejects_bad_paths_follows_good_ones_and_ends_on_sigterm(bus):
    """On the simulator: every kind of bad path is rejected with its reason while the robot stays at rest; a
    geometric path, then a timed one from where the first ended, are followed into run folders of their own (the
    status, the plan, the reference pose and the late-subscribed reference heard); SIGTERM ends serve, exit 0."""
    from cyclonedds.sub import DataReader
    from serve_bus import LATE_QOS, SERVE_TOPICS, Serve, arc_path, pose_stamped

    from hw.ros_types import Header, Path as PathMsg, Time

    serve = Serve(bus)
    idle = serve.statuses()[0]
    assert idle["state"] == "idle" and idle["pose"] == [0.0, 0.0, 0.0]
    good = arc_path()
    bad = {
        "one pose": PathMsg(Header(Time(), "odom"), good.poses[:1]),
        "not finite": PathMsg(Header(Time(), "odom"), [*good.poses[:3], pose_stamped(float("nan"), 0, 0, None, "odom")]),
        "must increase strictly": arc_path(duration=5.0).__class__(
            Header(Time(), "odom"), [pose_stamped(0.1 * k, 0, 0, t, "odom") for k, t in enumerate([3, 1, 2, 4])]),
        "unknown frame 'map'": arc_path(frame="map"),
        "does not start at the robot": arc_path(start=(2.0, 0.0, 0.0)),
    }
    for reason, path in bad.items():
        status = serve.outcome(serve.send(path))
        assert status["state"] == "rejected" and reason in status["reason"], status
        assert status["pose"] == [0.0, 0.0, 0.0]  # the robot stayed at rest
    assert serve.run_folders() == []

    since = serve.send(good)
    from serve_bus import wait_for

    wait_for(lambda: any(s["state"] == "moving" and (s["progress"] or 0) > 0.3 for s in serve.statuses()[since:]))
    # The plan: the NMPC's predicted poses while it moves (N+1 of them, dt apart, from about now on).
    moving_plans = serve.plans()
    status = serve.outcome(since)
    assert status["state"] == "succeeded", status
    assert status["errors"]["e_p"] < 0.05 and status["errors"]["e_p_true"] < 0.05, status
    heard = [s["state"] for s in serve.statuses()]
    assert "accepted" in heard and "moving" in heard and "stopping" in heard
    [run] = serve.run_folders()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["result"]["ok"] and summary["serve"]["timed"] is False and summary["serve"]["frame"] == "odom"
    assert summary["target"] == "sim" and (run / "log.csv").exists() and (run / "path.csv").exists()
    assert status["run_folder"] == str(run)
    full = [p for p in moving_plans if p.poses]
    assert full and len({len(p.poses) for p in full}) == 1 and len(full[0].poses) > 5
    stamps = [p.header.stamp.seconds() for p in full[-1].poses]
    assert np.all(np.diff(stamps) > 0) and full[-1].header.frame_id == "odom"
    assert all(not p.poses for p in serve.plans())  # at rest, after Moving: no plan
    poses = serve.reference_poses()
    end = good.poses[-1].pose.position
    assert math.hypot(poses[-1].pose.position.x - end.x, poses[-1].pose.position.y - end.y) < 1e-3
    # The reference, to a subscriber that comes after it was published (transient local).
    late = DataReader(bus.participant, bus.topic(SERVE_TOPICS["reference"], PathMsg), qos=LATE_QOS)
    got: list = []
    wait_for(lambda: got.extend(m for m in late.take(N=10) if isinstance(m, PathMsg)) or got, 30)
    reference = got[-1]
    assert len(reference.poses) > 10 and reference.header.frame_id == "odom"
    assert math.hypot(reference.poses[-1].pose.position.x - end.x, reference.poses[-1].pose.position.y - end.y) < 1e-6

    # A timed path from where the robot rests now.
    x, y, theta = serve.statuses()[-1]["pose"]
    status = serve.outcome(serve.send(arc_path(0.6, 0.1, start=(x, y, theta), duration=6.0)))
    assert status["state"] == "succeeded", status
    assert len(serve.run_folders()) == 2
    last = json.loads((serve.run_folders()[-1] / "summary.json").read_text())
    assert last["serve"]["timed"] is True
    assert serve.stop(signal.SIGTERM) == 0, bus.output("serve")
    assert serve.statuses()[-1]["state"] == "idle" and "SIGTERM" in serve.statuses()[-1]["reason"]
    assert serve.statuses()[-1]["paths"] == {"accepted": 2, "succeeded": 2, "failed": 0, "rejected": 5,
                                             "cancelled": 0}
    assert "Traceback" not in bus.output("serve")


def test_serve_cancels_on_an_empty_path_and_replaces_a_path_by_a_newer_one(bus):
    """An empty path stops the path being followed (cancelled, the robot at rest short of its end); a new path
    while one is followed brings that one to rest, then starts from there."""
    from serve_bus import Serve, arc_path, wait_for

    from hw.ros_types import Header, Path as PathMsg, Time

    serve = Serve(bus, "--robot", robot_file(bus.tmp, serve={"start_distance": 2.0, "start_angle": 1.0}))
    long = arc_path(3.0, 0.3)
    since = serve.send(long)
    first = serve.sent
    wait_for(lambda: any(s["state"] == "moving" and (s["progress"] or 0) > 0.2 for s in serve.statuses()[since:]))
    status = serve.outcome(serve.send(PathMsg(Header(Time(), "odom"), [])), stamp=first)
    assert status["state"] == "cancelled" and "empty path" in status["reason"], status
    assert status["errors"]["e_p"] > 0.5  # stopped short of the end
    [first] = serve.run_folders()
    assert json.loads((first / "summary.json").read_text())["serve"]["stopped_by"] == "an empty path was received"

    # Replaced: the second path starts where the first comes to rest (within the robot file's 2 m).
    x, y, theta = serve.statuses()[-1]["pose"]
    since = serve.send(arc_path(3.0, -0.3, start=(x, y, theta)))
    second = serve.sent
    wait_for(lambda: any(s["state"] == "moving" and (s["progress"] or 0) > 0.2 for s in serve.statuses()[since:]))
    x, y, theta = serve.statuses()[-1]["pose"]
    newer = arc_path(0.8, 0.1, start=(x, y, theta))
    since = serve.send(newer)
    replaced = serve.outcome(since, stamp=second)
    assert replaced["state"] == "cancelled" and "replaced by a newer path" in replaced["reason"], replaced
    status = serve.outcome(since, states=("succeeded", "failed", "rejected"))
    assert status["state"] == "succeeded", status
    assert len(serve.run_folders()) == 3
    assert serve.stop(signal.SIGINT) == 0, bus.output("serve")


# ------------------------------------------------------------------------------- the process, on a ROS robot

@pytest.mark.parametrize("target,robot,fake", [("mpo700", "mpo700", "fake_drive"),
                                               ("ros2-control", "swerve3", "fake_ros2_control")])
def test_serve_drives_a_ros_robot(tmp_path, target, robot, fake):
    """serve against the fake MPO-700 drive and the fake ros2_control base (their own processes): it holds the
    robot at rest (the drives get zero), follows a path to its end, and ends on SIGTERM with the drives at zero."""
    pytest.importorskip("cyclonedds")
    from serve_bus import Serve, arc_path, bus_for

    from hw.ros_types import Float64MultiArray, JointTrajectory, Odometry

    bus = bus_for(tmp_path, robot, target, fake)
    try:
        bus.start_fake()
        if target == "mpo700":
            commands = bus.spy("joint_trajectory", JointTrajectory)
            drive = lambda m: list(m.points[0].velocities[0::2])  # noqa: E731
        else:
            commands = bus.spy("drive_commands", Float64MultiArray)
            drive = lambda m: list(m.data)  # noqa: E731
        odometry = bus.spy("odom", Odometry)
        # At 0.15 m/s: the fake robots' tracking suffers from a starved CPU (load 14 on 2 cores: 0.3 m off at 0.3 m/s).
        # The loop-stall watchdog at 0.3 s (LOADED_OVERRUN): what this test asks is serve's, not that watchdog's.
        serve = Serve(bus, target=target, robot=robot_file(tmp_path, robot, serve={"speed": 0.15},
                                                           control_overrun=LOADED_OVERRUN))
        from serve_bus import wait_for

        wait_for(lambda: len(commands.messages) > 20)
        assert all(v == 0.0 for _, m in commands.messages for v in drive(m))  # at rest while idle
        status = serve.outcome(serve.send(arc_path(0.8, 0.15)))
        assert status["state"] == "succeeded", status
        assert status["errors"]["e_p"] < 0.05 and "e_p_true" not in status["errors"]
        assert any(abs(v) > 0.05 for _, m in commands.messages for v in drive(m))  # it moved
        [run] = serve.run_folders()
        summary = json.loads((run / "summary.json").read_text())
        assert summary["target"] == target and summary["result"]["ok"], summary["result"]
        assert odometry.messages and odometry.messages[-1][1].pose.pose.position.x > 0.7
        assert serve.stop(signal.SIGTERM) == 0, bus.output("serve")
        assert all(v == 0.0 for v in drive(commands.messages[-1][1]))
        assert "Traceback" not in bus.output("serve")
    finally:
        bus.close()


def test_track_on_a_ros_robot_publishes_the_streams(tmp_path):
    """`track --target mpo700` publishes the reference (transient local), the plan and the reference pose, as
    serve does, while it drives the fake MPO-700 drive."""
    pytest.importorskip("cyclonedds")
    from cyclonedds.sub import DataReader
    from dds_bus import quarter_turn
    from serve_bus import LATE_QOS, RECENT_QOS, SERVE_TOPICS, bus_for, wait_for

    from hw.ros_types import Path as PathMsg, PoseStamped

    bus = bus_for(tmp_path, "mpo700", "mpo700", "fake_drive")
    try:
        plans = DataReader(bus.participant, bus.topic(SERVE_TOPICS["plan"], PathMsg), qos=RECENT_QOS)
        poses = DataReader(bus.participant, bus.topic(SERVE_TOPICS["reference_pose"], PoseStamped), qos=RECENT_QOS)
        bus.start_fake()
        track = bus.start_track("--trajectory", str(quarter_turn(tmp_path)))
        heard: list = []
        wait_for(lambda: heard.extend(p for p in plans.read(N=5) if isinstance(p, PathMsg) and p.poses) or heard
                 or track.poll() is not None)
        late = DataReader(bus.participant, bus.topic(SERVE_TOPICS["reference"], PathMsg), qos=LATE_QOS)
        reference: list = []
        wait_for(lambda: reference.extend(m for m in late.take(N=5) if isinstance(m, PathMsg)) or reference)
        # (Its exit status is the run's: on this loaded machine a stalled loop may end it; the streams are tested.)
        assert track.wait(timeout=120) in (0, 1), bus.output("track")
        assert heard and len(heard[-1].poses) > 5 and heard[-1].header.frame_id == "odom"
        end = reference[-1].poses[-1].pose.position
        assert len(reference[-1].poses) > 10 and math.hypot(end.x - 0.8, end.y - 0.8) < 1e-6  # the quarter turn's end
        import csv

        last = [p for p in poses.read(N=5) if isinstance(p, PoseStamped)]
        with open(tmp_path / "run" / "log.csv", newline="") as f:
            row = list(csv.DictReader(f))[-1]
        assert last and math.hypot(last[-1].pose.position.x - float(row["x_ref"]),
                                   last[-1].pose.position.y - float(row["y_ref"])) < 1e-6
    finally:
        bus.close()


# ------------------------------------------------------------------------------------------ the map frame

class FakeLocalisation:
    """A localisation (AMCL's part in a stack): map -> odom on /tf at 20 Hz from a thread, `offset` (x, y, theta)
    changed at will (a jump), silent once `silent` is set."""

    def __init__(self, bus, offset):
        import threading

        from hw.ros_types import TFMessage

        self.offset = offset
        self.silent = False
        self.writer = bus.writer("/tf", TFMessage)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        import time

        from hw.ros_streams import quaternion
        from hw.ros_types import Header, TFMessage, Time, Transform, TransformStamped, Vector3

        while not self._stop.is_set():
            if not self.silent:
                x, y, theta = self.offset
                self.writer.write(TFMessage([TransformStamped(Header(Time.from_seconds(time.time()), "map"), "odom",
                                                              Transform(Vector3(x, y, 0.0), quaternion(theta)))]))
            time.sleep(0.05)

    def close(self):
        self._stop.set()
        self._thread.join()


def test_a_path_in_the_map_frame_is_followed_through_the_localisation(bus):
    """hardware.pose_source tf: the pose fed to the controller is map -> odom (from a fake localisation, with an
    offset, then a jump mid-path) composed with the odometry; the robot ends on the path's end in the map frame,
    and has moved in its odometry to make up for the jump. Without the transform a map path is rejected, and one
    that is lost while a path is followed stops the robot (failed)."""
    from serve_bus import Serve, arc_path, wait_for

    from swmrctl.serve.target import compose

    offset = (1.0, 0.5, 0.3)
    localisation = FakeLocalisation(bus, offset)
    try:
        serve = Serve(bus, "--robot", robot_file(bus.tmp, pose_source="tf", tf_timeout=0.5))
        start = compose(np.array(offset), np.zeros(3))
        path = arc_path(1.5, 0.2, start=tuple(start), frame="map")
        since = serve.send(path)
        wait_for(lambda: any(s["state"] == "moving" and (s["progress"] or 0) > 0.3 for s in serve.statuses()[since:]))
        jump = (1.06, 0.46, 0.32)
        localisation.offset = jump  # the localisation corrects itself by 7 cm and 0.02 rad
        status = serve.outcome(since)
        assert status["state"] == "succeeded", status
        end = path.poses[-1].pose.position
        assert status["frame"] == "map" and status["errors"]["e_p"] < 0.05, status
        assert math.hypot(status["pose"][0] - end.x, status["pose"][1] - end.y) < 0.05
        # In the odometry (the simulated world) the robot ended where the jumped transform puts the path's end,
        # not where the first one would have: it moved to make up for the jump.
        import time

        time.sleep(1.5)
        here = np.array(serve.statuses()[-1]["pose"])  # at rest: the odometry's pose
        seen_in_map = compose(np.array(jump), here)
        assert math.hypot(seen_in_map[0] - end.x, seen_in_map[1] - end.y) < 0.05
        before_jump = compose(np.array(offset), here)
        assert math.hypot(before_jump[0] - end.x, before_jump[1] - end.y) > 0.04

        # The localisation falls silent: a map path is rejected.
        localisation.silent = True
        time.sleep(1.0)
        status = serve.outcome(serve.send(arc_path(0.5, 0.0, start=tuple(seen_in_map), frame="map")))
        assert status["state"] == "rejected" and "no map -> odom transform" in status["reason"], status
        # Lost while a map path is followed: the robot is stopped, the path failed, serve goes on.
        localisation.silent = False
        time.sleep(0.5)
        since = serve.send(arc_path(2.0, 0.0, start=tuple(compose(np.array(jump), np.array(here))), frame="map"))
        wait_for(lambda: any(s["state"] == "moving" and (s["progress"] or 0) > 0.2 for s in serve.statuses()[since:]))
        localisation.silent = True
        status = serve.outcome(since)
        assert status["state"] == "failed" and "no map -> odom transform" in status["reason"], status
        assert serve.stop(signal.SIGTERM) == 1, bus.output("serve")  # a path failed
    finally:
        localisation.close()


# ------------------------------------------------------------------------------------------ against ROS itself

@pytest.mark.parametrize("target,robot,fake", [("mpo700", "mpo700", "fake_drive"),
                                               ("ros2-control", "swerve3", "fake_ros2_control")])
def test_a_ros_node_sends_a_path_and_hears_what_serve_does(tmp_path, target, robot, fake):
    """A real rclpy node (Fast DDS, the ROS test venv) publishes a nav_msgs/Path to serve driving the fake robot
    and hears its status, reference (transient local), plan and reference pose, with ROS's own types."""
    pytest.importorskip("cyclonedds")
    from dds_bus import NO_ROS, WIRE_NODE
    from dds_loopback import ROS_PYTHON, ros_node_env
    from serve_bus import Serve, bus_for

    if not ROS_PYTHON.exists():
        pytest.skip(NO_ROS)
    bus = bus_for(tmp_path, robot, target, fake)
    try:
        bus.start_fake()
        serve = Serve(bus, target=target, robot=robot_file(tmp_path, robot, serve={"speed": 0.15},
                                                           control_overrun=LOADED_OVERRUN))
        node = bus.start("ros", str(WIRE_NODE.parent / "ros_serve_node.py"), "--namespace", bus.namespace,
                         executable=str(ROS_PYTHON), env=ros_node_env(bus.domain, tmp_path / "fastdds.xml"))
        assert node.wait(timeout=240) == 0, bus.output("ros")
        lines = [json.loads(line) for line in (tmp_path / "ros.out").read_text().splitlines()]
        statuses, heard = [line["status"] for line in lines[:-1]], lines[-1]
        ours = [s for s in statuses if s["path_stamp"] == 42.0]
        assert ours and ours[-1]["state"] == "succeeded", (ours[-1:], bus.output("serve"))
        assert {"accepted", "moving"} <= {s["state"] for s in ours}
        assert heard["full_plans"] > 10 and heard["last_plan"]["frame"] == "odom" and heard["last_plan"]["poses"] > 5
        assert heard["reference_poses"] > 10
        assert heard["reference"]["poses"] > 10 and math.hypot(heard["reference"]["end"][0] - 0.8,
                                                               heard["reference"]["end"][1]) < 1e-6
        ns = "/" + bus.namespace
        for topic, kind in [("status", "std_msgs/msg/String"), ("path", "nav_msgs/msg/Path"),
                            ("reference", "nav_msgs/msg/Path"), ("plan", "nav_msgs/msg/Path"),
                            ("reference_pose", "geometry_msgs/msg/PoseStamped"),
                            ("limits", "std_msgs/msg/Float64MultiArray")]:
            assert heard["topics"][f"{ns}/swmrctl/{topic}"] == [kind]
        # The robot's limits, in joint units (a drive joint's spin, a steer joint's rate): the minima, the maxima.
        from hw.ros_streams import limits_message
        from swmrctl.config import load_robot

        expected = limits_message(load_robot(robot))
        assert heard["limits"]["data"] == pytest.approx(expected.data)
        assert heard["limits"]["labels"] == [d.label for d in expected.layout.dim]
        n = len(expected.data) // 4
        assert all(lo < 0 < hi for lo, hi in zip(expected.data[:2 * n], expected.data[2 * n:]))
        assert serve.stop(signal.SIGTERM) == 0, bus.output("serve")
    finally:
        bus.close()


def test_serve_on_mujoco_follows_a_path_and_knows_the_truth(bus):
    """--target mujoco: serve listens on DDS as on a robot; the status's final errors include the true pose's."""
    pytest.importorskip("mujoco")
    from serve_bus import Serve, arc_path

    serve = Serve(bus, target="mujoco")
    status = serve.outcome(serve.send(arc_path(0.8, 0.15)))
    assert status["state"] == "succeeded", status
    assert status["errors"]["e_p_true"] < 0.05
    [run] = serve.run_folders()
    assert json.loads((run / "summary.json").read_text())["target"] == "mujoco"
    assert serve.stop(signal.SIGTERM) == 0, bus.output("serve")


# ------------------------------------------------------------------------------------------ --strict, bad input

def test_strict_rejects_a_path_beyond_the_wheels_limits():
    """A timed path twice as fast as the MPO-700's drives: beyond its drive_velocity (swmrctl check); slowly: within."""
    from swmrctl.config import load_robot, trajectory_from_dict
    from swmrctl.feasibility import check
    from swmrctl.trajectory import build_reference

    robot = load_robot("mpo700")

    def reference(duration, tmp):
        checked = check_path(path_input([[0.1 * k, 0.0, 0.0] for k in range(21)],
                                        times=np.linspace(0, duration, 21)), FRAMES, 0.3, 0.5)
        csv, data = checked.write(tmp, "p")
        return build_reference(trajectory_from_dict(data, base_dir=tmp), robot)

    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        fast = check(robot, reference(1.0, Path(tmp)))  # 2 m in 1 s: 2 m/s against 0.9
        assert not fast.feasible and fast.worst["quantity"] == "drive_velocity" and "beyond its limit" in fast.describe()
        assert check(robot, reference(10.0, Path(tmp))).feasible


@pytest.mark.parametrize("args,message", [
    (["--target", "nope"], "unknown target 'nope'"),
    (["--robot", "no-such-robot"], "no-such-robot"),
    (["--solver", "nope"], "nope"),
    (["--start-pose", "nan", "0", "0"], "--start-pose must be three finite numbers"),
    (["--domain-id", "400"], "--domain-id must be in 0..232"),
    (["--namespace", "bad name"], "--namespace"),
])
def test_serve_bad_options_exit_2_with_one_message(tmp_path, args, message):
    import subprocess
    import sys

    pytest.importorskip("cyclonedds")
    out = subprocess.run([sys.executable, "-m", "swmrctl.cli", "serve", "--out", str(tmp_path / "runs"), *args],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr


def test_serve_strict_rejects_a_too_fast_path_and_goes_on(bus):
    from serve_bus import Serve, arc_path

    serve = Serve(bus, "--strict")
    status = serve.outcome(serve.send(arc_path(2.0, 0.0, duration=1.5)))
    assert status["state"] == "rejected" and "drive_velocity" in status["reason"], status
    assert "--strict" in status["reason"] and serve.run_folders() == []
    assert serve.stop(signal.SIGTERM) == 0, bus.output("serve")


def test_the_emergency_stop_ends_serve_with_exit_1(tmp_path):
    """The e-stop (the fake drive's EMSTOP, 3 s after the first command: one of serve's rest commands) ends serve as
    it ends a run: the robot brought to rest, the last status says why, exit 1."""
    pytest.importorskip("cyclonedds")
    from serve_bus import Serve, bus_for

    bus = bus_for(tmp_path, "mpo700", "mpo700", "fake_drive")
    try:
        bus.start_fake("--emergency-stop-after", "3")
        serve = Serve(bus, target="mpo700")
        assert serve.process.wait(timeout=120) == 1, bus.output("serve")
        last = serve.statuses()[-1]
        assert last["state"] == "idle" and "emergency stop is EMSTOP" in last["reason"], last
        assert "Traceback" not in bus.output("serve")
    finally:
        bus.close()

"""Target ros2-control over DDS, on loopback only: the robot file's ros2_control hardware section, a 3-wheeled base
behind the forward command controllers' topics (the fake ros2_control base, its own process) in closed loop, its
safety behaviour, the dry run, and the odometry a real ROS 2 node hears. Each test has its own DDS domain and
namespace (dds_bus.py).
"""

from __future__ import annotations

import json
import math
import signal
import time

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from dds_bus import (  # noqa: E402  (sets CYCLONEDDS_URI)
    Bus, assert_dry_run_table, assert_in_real_time, assert_ramped_to_rest, last_logged_pose, quarter_turn, second_writer_tests,
    stop_tests, target_tests, wait_until,
)
from hw.ros_types import Bool, Float64MultiArray, JointState, Odometry, TFMessage, dds_topic  # noqa: E402
from swmrctl.config import ConfigError, load_robot  # noqa: E402
from swmrctl.kinematics import wrap_angle  # noqa: E402

from conftest import FULL_RUN, edited, invoke, shipped_text, with_approaches, write_file  # noqa: E402

ROBOT = load_robot("swerve3")
STEER_JOINTS = [w.steer.joint for w in ROBOT.hardware.wheels]


@pytest.fixture
def bus(tmp_path):
    b = Bus(tmp_path, ROBOT, "ros2-control", "fake_ros2_control")
    yield b
    b.close()


def robot_file(bus: Bus, *edits: tuple[str, str]) -> str:
    return str(write_file(bus.tmp, "robot.yaml", edited(shipped_text("robot", "swerve3"), *edits)))


def with_emergency_stop(bus: Bus) -> str:
    return robot_file(bus, ("  # topics:                  # relative", "  topics: {emergency_stop: emergency_stop}\n  #"))


def lengths(spy) -> set[int]:
    return {len(msg.data) for _, msg in spy.messages}


def moving(drive) -> bool:
    return any(abs(v) > 1e-3 for _, msg in drive.messages for v in msg.data)


def assert_brought_to_rest(bus: Bus, drive, steering, states) -> None:
    """The last commands stop every drive and hold every steering angle where the wheels are."""
    assert list(drive.messages[-1][1].data) == [0.0] * ROBOT.n
    last = states.messages[-1][1]
    measured = [last.position[last.name.index(joint)] for joint in STEER_JOINTS]
    held = np.array(steering.messages[-1][1].data)
    assert np.max(np.abs(wrap_angle(held - np.array(measured)))) < 0.05


# ---------------------------------------------------------------------------------------------- robot file


def test_the_ros2_control_defaults():
    hw = ROBOT.hardware
    assert hw.interface == "ros2_control" and ROBOT.n == 3
    assert (hw.topics.joint_states, hw.topics.steering_commands, hw.topics.drive_commands) == (
        "joint_states", "steering_controller/commands", "drive_controller/commands")
    assert hw.topics.emergency_stop is None and hw.topics.joint_trajectory is None
    odometry = hw.odometry
    assert (odometry.publish, odometry.topic, odometry.broadcast_tf, odometry.tf_topic) == (True, "odom", True, "/tf")
    assert (odometry.odom_frame, odometry.base_frame) == ("odom", "base_link")
    assert load_robot("mpo700").hardware.interface == "neobotix"


@pytest.mark.parametrize("old,new,key,words", [
    ("interface: ros2_control", "interface: canopen", "hardware.interface", "one of neobotix, ros2_control"),
    ("  # topics:                  # relative", "  topics: {joint_trajectory: cmd}\n  #", "hardware.topics.joint_trajectory",
     "not a topic of interface ros2_control"),
    ("  # odometry:                # what", "  odometry: {odom_frame: /odom}\n  #", "hardware.odometry.odom_frame",
     "no leading /"),
    ("  # odometry:                # what", "  odometry: {base_frame: odom}\n  #", "hardware.odometry.base_frame",
     "must differ from odom_frame"),
    ("  # odometry:                # what", "  odometry: {pose_covariance_diagonal: [1, 1, 1]}\n  #",
     "hardware.odometry.pose_covariance_diagonal", "6 variances in [0, 1e+09]"),
    ("  # odometry:                # what", "  odometry: {tf_topic: 'tf 2'}\n  #", "hardware.odometry.tf_topic",
     "ROS 2 topic name"),
])
def test_bad_ros2_control_sections_are_rejected(tmp_path, old, new, key, words):
    path = write_file(tmp_path, "robot.yaml", edited(shipped_text("robot", "swerve3"), (old, new)))
    with pytest.raises(ConfigError) as caught:
        load_robot(path)
    assert caught.value.key == key and words in caught.value.message, str(caught.value)


@pytest.mark.parametrize("target,robot,needle", [
    ("ros2-control", "mpo700", "has hardware.interface neobotix: target ros2-control drives a robot of interface "
                               "ros2_control"),
    ("mpo700", "swerve3", "has hardware.interface ros2_control: target mpo700 drives a robot of interface neobotix"),
    ("ros2-control", "tri3", "has no `hardware` section: target ros2-control needs the joint names"),
])
def test_a_robot_file_of_another_interface_exits_2(target, robot, needle):
    result = invoke("track", "--target", target, "--robot", robot, "-q")
    assert result.exit_code == 2, result.output
    assert needle in result.output and "Traceback" not in result.output


# -------------------------------------------------------------------------------------------- closed loop


def test_a_three_wheeled_base_turns_and_translates_to_its_end(bus):
    steering = bus.spy("steering_commands", Float64MultiArray)
    drive = bus.spy("drive_commands", Float64MultiArray)
    states = bus.spy("joint_states", JointState)
    odometry, tf = bus.spy("odom", Odometry), bus.spy("/tf", TFMessage)
    track = bus.start_track("--trajectory", str(quarter_turn(bus.tmp)))
    time.sleep(1.5)  # swmrctl waits for the base; it must not publish meanwhile
    assert track.poll() is None, bus.output("track")
    assert steering.messages == drive.messages == odometry.messages == []
    bus.start_fake()
    assert track.wait(timeout=60) == 0, bus.output("track")

    summary = json.loads((bus.tmp / "run" / "summary.json").read_text())
    print(f"3-wheel closed loop: final e_p {summary['final']['e_p'] * 1000:.1f} mm, "
          f"e_theta {summary['final']['e_theta']:.4f} rad, e_p_max {summary['tracking']['e_p_max'] * 1000:.1f} mm")
    # The fake base's wheels stand at 0 rad, not in the quarter turn's start configuration: steered there first.
    assert summary["target"] == "ros2-control"
    assert summary["fsm_states"] == with_approaches(["Ready", "NoICR", *FULL_RUN], summary)
    assert summary["final"]["e_p"] < 0.02 and summary["tracking"]["e_p_max"] < 0.05
    assert summary["bounds"]["violations"] == 0
    assert_in_real_time(summary, ROBOT.control.rate_hz)  # one step per period, behind only by late steps counted
    # It turned a quarter and went 0.8 m along x and y.
    x, y, theta = last_logged_pose(bus.tmp / "run")
    assert (x, y, theta) == pytest.approx((0.8, 0.8, math.pi / 2), abs=0.03)

    time.sleep(0.3)
    assert len(steering.messages) == len(drive.messages) == summary["steps"]
    assert lengths(steering) == lengths(drive) == {ROBOT.n}  # never a command of the wrong length
    assert "rejected" not in bus.output("fake") and "non-finite" not in bus.output("fake")
    # Nothing before the first joint state (each spy's own thread stamps arrivals: they may lag one another by a
    # few GIL switches on a loaded machine, 0.107 s once in CI; the silence before the robot started is checked above).
    assert drive.messages[0][0] > states.messages[0][0] - 0.5
    assert_brought_to_rest(bus, drive, steering, states)

    # Odometry and /tf at the control rate, in the trajectory's frame; the last pose is the run's.
    assert len(odometry.messages) == len(tf.messages) == summary["steps"]
    last = odometry.messages[-1][1]
    assert (last.header.frame_id, last.child_frame_id) == ("odom", "base_link")
    assert (last.pose.pose.position.x, last.pose.pose.position.y) == pytest.approx((x, y), abs=1e-8)
    assert 2 * math.atan2(last.pose.pose.orientation.z, last.pose.pose.orientation.w) == pytest.approx(
        math.remainder(theta, 2 * math.pi), abs=1e-8)
    assert tf.messages[-1][1].transforms[0].transform.translation.x == pytest.approx(x, abs=1e-8)


# each baseline along the quarter turn; the odometry and /tf a ROS 2 node hears (dds_bus.target_tests)
test_each_baseline_on_the_fake_base, test_a_ros2_node_hears_odometry_and_tf_during_a_run = target_tests(quarter_turn)

# one writer per input: a second joint-state writer mid-run stops the base, one at start refuses it (dds_bus)
test_a_second_joint_state_writer_stops_the_base, test_a_second_joint_state_writer_refuses_the_start = \
    second_writer_tests(quarter_turn)

# a lost joint-state stream and a failing controller: the drives ramped to rest from what they do (dds_bus)
test_a_lost_joint_state_stream_ramps_the_base_to_rest, test_a_failing_controller_ramps_the_base_to_rest = \
    stop_tests(quarter_turn)


# ------------------------------------------------------------------------------------------------- safety


def start_moving(bus, *fake_args: str, robot: str | None = None, **loaded):
    spies = bus.spy("steering_commands", Float64MultiArray), bus.spy("drive_commands", Float64MultiArray), \
        bus.spy("joint_states", JointState)
    fake = bus.start_fake(*fake_args, robot=robot)
    track = bus.start_track("--trajectory", str(quarter_turn(bus.tmp)), *(("--robot", robot) if robot else ()),
                            **loaded)
    wait_until(lambda: moving(spies[1]) or track.poll() is not None, 30)
    assert track.poll() is None, bus.output("track")
    return spies, fake, track


def test_silent_joint_states_stop_the_base(bus):
    (steering, drive, states), fake, track = start_moving(bus, state_timeout=None)  # the watchdog at its 0.1 s
    killed = time.monotonic()
    fake.kill()
    assert track.wait(timeout=30) == 1
    output = bus.output("track")
    assert "JointStatesLost during the run: no joint state on" in output and "brought to rest" in output
    assert "(hardware.joint_state_timeout 0.1 s)" in output and "Traceback" not in output
    assert_brought_to_rest(bus, drive, steering, states)
    assert_ramped_to_rest(bus, drive, killed, ROBOT.hardware.joint_state_timeout + 0.1)


def test_the_emergency_stop_stops_the_base(bus):
    robot = with_emergency_stop(bus)
    estop = bus.spy("emergency_stop", Bool)
    (steering, drive, states), fake, track = start_moving(bus, "--emergency-stop-after", "1.0", robot=robot)
    assert track.wait(timeout=30) == 1
    output = bus.output("track")
    topic = dds_topic(bus.namespace, "emergency_stop")
    assert f"EmergencyStop during the run: the robot's emergency stop is on ({topic} is true)" in output
    assert "brought to rest" in output and "Traceback" not in output
    assert estop.messages[-1][1].data is True
    assert_brought_to_rest(bus, drive, steering, states)
    # The base stops its wheels itself; the commands ramp down from what they measurably do (dds_bus).
    pressed = next(t for t, msg in estop.messages if msg.data)
    assert_ramped_to_rest(bus, drive, pressed, 0.2, states)


def test_sigterm_stops_the_base_and_odometry_can_be_off(bus):
    robot = robot_file(bus, ("  # odometry:                # what", "  odometry: {publish: false}\n  #"))
    odometry, tf = bus.spy("odom", Odometry), bus.spy("/tf", TFMessage)
    (steering, drive, states), fake, track = start_moving(bus, robot=robot)
    track.send_signal(signal.SIGTERM)
    assert track.wait(timeout=30) == 1
    assert "interrupted; the robot was brought to rest" in bus.output("track")
    assert_brought_to_rest(bus, drive, steering, states)
    assert odometry.messages == tf.messages == []


def test_nothing_is_published_before_the_emergency_stop_is_heard(bus):
    # The robot file names an e-stop topic; this base has none: swmrctl waits, gives up and sends nothing.
    robot = with_emergency_stop(bus)
    robot = edited(open(robot).read(), ("  # startup_timeout: 5.0", "  startup_timeout: 1.0"))
    robot = str(write_file(bus.tmp, "robot.yaml", robot))
    steering, drive = bus.spy("steering_commands", Float64MultiArray), bus.spy("drive_commands", Float64MultiArray)
    bus.start_fake()  # the shipped swerve3: no e-stop topic
    track = bus.start_track("--robot", robot)
    assert track.wait(timeout=30) == 1
    output = bus.output("track")
    assert "did not answer within 1 s: no emergency stop state on " + dds_topic(bus.namespace, "emergency_stop") \
        in output
    assert "no joint states" not in output and "Nothing was commanded" in output
    time.sleep(0.2)
    assert steering.messages == drive.messages == []
    assert not (bus.tmp / "run").exists()


def test_dry_run_reads_the_base_and_sends_nothing(bus):
    # Signs and offsets apply both ways: the fake reports, and swmrctl reads back, beta = 0.3 everywhere.
    robot = robot_file(
        bus,
        ("steer: {joint: rear_left_steering_joint}", "steer: {joint: rear_left_steering_joint, sign: -1, offset: 1.5}"),
        ("drive: {joint: front_wheel_joint}", "drive: {joint: front_wheel_joint, sign: -1}"),
    )
    steering, drive = bus.spy("steering_commands", Float64MultiArray), bus.spy("drive_commands", Float64MultiArray)
    odometry = bus.spy("odom", Odometry)
    bus.start_fake("--steering", "0.3,0.3,0.3", robot=robot)
    track = bus.start_track("--robot", robot, "--trajectory", "line", "--dry-run")
    assert track.wait(timeout=30) == 0, bus.output("track")
    output = bus.output("track")
    assert (f"Would publish on {dds_topic(bus.namespace, 'steering_controller/commands')} and "
            f"{dds_topic(bus.namespace, 'drive_controller/commands')} (nothing was sent)") in output
    assert "no emergency stop topic" in output
    assert_dry_run_table(output, ROBOT, ("steer", "position", "drive", "velocity", "beta"), shifted=2)
    time.sleep(0.3)
    assert steering.messages == drive.messages == odometry.messages == []
    assert not (bus.tmp / "run").exists()


# ------------------------------------------------------------------------------------------------ the fake


def test_the_fake_base_rejects_commands_of_the_wrong_length_loudly(bus):
    states = bus.spy("joint_states", JointState)
    bus.start_fake()
    steering, drive = bus.writer("steering_commands", Float64MultiArray), bus.writer("drive_commands", Float64MultiArray)
    wait_until(lambda: steering.get_matched_subscriptions() and drive.get_matched_subscriptions(), 10)
    drive_joints = [w.drive.joint for w in ROBOT.hardware.wheels]

    def drive_velocities():
        msg = states.messages[-1][1]
        return [msg.velocity[msg.name.index(joint)] for joint in drive_joints]

    for _ in range(10):
        steering.write(Float64MultiArray(data=[0.0] * 3))
        drive.write(Float64MultiArray(data=[2.0] * 3))
        time.sleep(0.02)
    time.sleep(0.1)
    assert drive_velocities() == pytest.approx([2.0] * 3)  # held: a forward controller has no timeout
    drive.write(Float64MultiArray(data=[2.0] * 2))
    wait_until(lambda: "rejected Float64MultiArray" in bus.output("fake"), 5)
    assert (f"drive controller: rejected Float64MultiArray on drive_controller/commands: command size 2 does not "
            f"match number of interfaces 3; stopping") in bus.output("fake")
    time.sleep(0.1)
    assert drive_velocities() == [0.0] * 3
    steering.write(Float64MultiArray(data=[0.0] * 4))
    wait_until(lambda: "steering controller: rejected Float64MultiArray on steering_controller/commands: command "
                       "size 4" in bus.output("fake"), 5)

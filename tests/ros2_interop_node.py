"""A real ROS 2 node (rclpy, Jazzy wheels) for test_mpo700's interop test; runs in the ROS test venv.

It publishes sensor_msgs/JointState on <ns>/drives/joint_states at 100 Hz (the given joints, steering
positions as given, all else zero), subscribes trajectory_msgs/JointTrajectory on <ns>/drives/joint_trajectory,
prints every command it receives as one JSON line, and after --commands of them prints the ROS graph's
topics and types as a last JSON line and exits (or after --timeout seconds). It prints {"ready": true} once
subscribed. `--topic` publishes the joint states on another topic; `--publish-on-sigusr1` creates their publisher
only when the node gets SIGUSR1 (a second writer appearing on a running robot's topic).
"""

import argparse
import json
import signal
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--namespace", required=True)
    parser.add_argument("--joints", required=True, help="comma-separated joint names, drive then steer per wheel")
    parser.add_argument("--steer-positions", required=True, help="comma-separated, one per wheel [rad]")
    parser.add_argument("--commands", type=int, default=5)
    parser.add_argument("--timeout", type=float, default=30.0)
    parser.add_argument("--topic", default="drives/joint_states")
    parser.add_argument("--publish-on-sigusr1", action="store_true")
    args = parser.parse_args()
    if args.publish_on_sigusr1:  # blocked in every thread (rclpy's start later): only sigwait takes it
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR1})
    joints = args.joints.split(",")
    steer = [float(v) for v in args.steer_positions.split(",")]

    rclpy.init()
    node = rclpy.create_node("swmrctl_interop", namespace=args.namespace)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                     history=HistoryPolicy.KEEP_LAST)
    received = []

    def on_command(msg: JointTrajectory) -> None:
        point = msg.points[0]
        received.append(1)
        print(json.dumps({
            "joint_names": list(msg.joint_names), "points": len(msg.points),
            "positions": list(point.positions), "velocities": list(point.velocities),
            "time_from_start": point.time_from_start.sec + 1e-9 * point.time_from_start.nanosec,
        }), flush=True)

    node.create_subscription(JointTrajectory, "drives/joint_trajectory", on_command, qos)
    print(json.dumps({"ready": True}), flush=True)
    if args.publish_on_sigusr1:
        signal.sigwait({signal.SIGUSR1})
    publisher = node.create_publisher(JointState, args.topic, qos)
    positions = [steer[k // 2] if k % 2 else 0.0 for k in range(len(joints))]
    start = time.monotonic()
    while len(received) < args.commands and time.monotonic() - start < args.timeout:
        msg = JointState(name=joints, position=positions, velocity=[0.0] * len(joints), effort=[0.0] * len(joints))
        msg.header.stamp = node.get_clock().now().to_msg()
        publisher.publish(msg)
        rclpy.spin_once(node, timeout_sec=0.01)
    print(json.dumps({"topics": {name: types for name, types in node.get_topic_names_and_types()}}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()

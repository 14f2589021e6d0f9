"""A real ROS 2 node (rclpy, Jazzy wheels) that uses `swmrctl serve` as a stack would, for test_serve.py; runs in
the ROS test venv (.venv-ros).

It subscribes swmrctl/status (std_msgs/String), swmrctl/reference (nav_msgs/Path, transient local),
swmrctl/plan (nav_msgs/Path), swmrctl/reference_pose (geometry_msgs/PoseStamped) and swmrctl/limits
(std_msgs/Float64MultiArray, transient local) in --namespace; once it
hears a status it publishes one geometric nav_msgs/Path on swmrctl/path (in odom: --length m along x, a bend
of --bend m, --poses poses with zero stamps), prints every status as a JSON line, and once the path's status is
succeeded, failed or rejected (or after --timeout s) prints one last JSON line: how many plans (with poses) and
reference poses it heard, the reference's pose count and end, the last plan, the last limits (data and the
labels of their layout), and the ROS graph's topics and
types; then it exits.
"""

import argparse
import json
import math
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--namespace", required=True)
    parser.add_argument("--length", type=float, default=0.8)
    parser.add_argument("--bend", type=float, default=0.15)
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("swmrctl_serve_user", namespace=args.namespace)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                     history=HistoryPolicy.KEEP_LAST)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
    heard = {"statuses": [], "plans": 0, "full_plans": 0, "last_plan": None, "reference_poses": 0,
             "reference": None, "limits": None}

    def on_status(msg: String) -> None:
        status = json.loads(msg.data)
        heard["statuses"].append(status)
        print(json.dumps({"status": status}), flush=True)

    def on_plan(msg: Path) -> None:
        heard["plans"] += 1
        if msg.poses:
            heard["full_plans"] += 1
            heard["last_plan"] = {"frame": msg.header.frame_id, "poses": len(msg.poses),
                                  "first": [msg.poses[0].pose.position.x, msg.poses[0].pose.position.y]}

    def on_reference(msg: Path) -> None:
        end = msg.poses[-1].pose.position
        heard["reference"] = {"poses": len(msg.poses), "end": [end.x, end.y], "frame": msg.header.frame_id}

    def on_reference_pose(msg: PoseStamped) -> None:
        heard["reference_poses"] += 1

    node.create_subscription(String, "swmrctl/status", on_status, qos)
    node.create_subscription(Path, "swmrctl/plan", on_plan, qos)
    node.create_subscription(Path, "swmrctl/reference", on_reference, latched)
    node.create_subscription(PoseStamped, "swmrctl/reference_pose", on_reference_pose, qos)

    def on_limits(msg: Float64MultiArray) -> None:
        heard["limits"] = {"data": list(msg.data), "labels": [d.label for d in msg.layout.dim]}

    node.create_subscription(Float64MultiArray, "swmrctl/limits", on_limits, latched)
    publisher = node.create_publisher(Path, "swmrctl/path", qos)
    start = time.monotonic()
    sent_at = None
    done = False
    while not done and time.monotonic() - start < args.timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
        if sent_at is None and heard["statuses"] and publisher.get_subscription_count() > 0:
            path = Path()
            path.header.frame_id = "odom"
            path.header.stamp.sec = 42
            for k in range(args.poses):
                u = k / (args.poses - 1)
                pose = PoseStamped()
                pose.header.frame_id = "odom"
                pose.pose.position.x = args.length * u
                pose.pose.position.y = args.bend * math.sin(math.pi * u)
                pose.pose.orientation.w = 1.0
                path.poses.append(pose)
            publisher.publish(path)
            sent_at = len(heard["statuses"])
        if sent_at is not None:
            done = any(s["path_stamp"] == 42.0 and s["state"] in ("succeeded", "failed", "rejected")
                       for s in heard["statuses"][sent_at:])
    for _ in range(20):  # what is still in flight
        rclpy.spin_once(node, timeout_sec=0.05)
    heard.pop("statuses")
    heard["topics"] = {name: types for name, types in node.get_topic_names_and_types()}
    print(json.dumps(heard), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()

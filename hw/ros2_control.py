"""Target `ros2-control`: any ros2_control swerve base with n >= 2 steerable wheels, through two forward command
controllers (forward_command_controller/ForwardCommandController) and joint_state_broadcaster.

Over plain DDS (ros_target.py), with the topics of the robot file's `hardware` section (interface `ros2_control`),
relative to the namespace by default:

- in: `joint_states` (sensor_msgs/JointState, joint_state_broadcaster): every wheel's joints, matched by name;
  `emergency_stop` (std_msgs/Bool, true: stop; silent for `hardware.emergency_stop_timeout`: stop) only if the
  robot file names that topic;
- out: `steering_controller/commands` (std_msgs/Float64MultiArray): one steering position [rad] per wheel, in the
  robot file's wheel order, the angle the wheel is to have reached at the end of the control period;
  `drive_controller/commands` (Float64MultiArray): one wheel spin rate [rad/s] per wheel, same order; and the
  odometry (`odom`, `/tf`) as every ROS target.

A forward command controller holds its last command for ever (it has no timeout): the safety of ros_target.py
(nothing before the first joint state and, if named, the first e-stop state; watchdog, e-stop, SIGINT, SIGTERM
and any failure of the loop -> zero drive velocity with the steering held, exit 1) is all there is between a
crashed loop and a moving base, so give the base a watchdog of its own where it has one.
"""

from __future__ import annotations

import numpy as np

from swmrctl.interfaces import WheelCommand

from .ros_dds import refuse_non_finite
from .ros_target import RosTarget
from .ros_types import Bool, Float64MultiArray


class Ros2Control(RosTarget):
    name = "ros2-control"
    interface = "ros2_control"
    driver = "ros2_control base (joint_state_broadcaster and the steering and drive forward command controllers)"

    def _open(self) -> None:
        """The two controllers' writers, and the e-stop reader only if the robot file names its topic."""
        self._drive = self._writer("drive_commands", Float64MultiArray)
        self._steering = self._writer("steering_commands", Float64MultiArray)
        self.emergency_stop: bool | None = None  # the last e-stop state heard (None: none yet)
        self._emergency = self._robot_input("emergency_stop", Bool) if "emergency_stop" in self.topics else None
        self.emergency_topic = self.topics.get("emergency_stop")

    def _take_extra(self) -> None:
        if self._emergency is None:
            return
        batch = [msg.data for msg in self._emergency.take(N=100) if isinstance(msg, Bool)]
        if batch:
            self._emergency_stop_heard()
            # A stop anywhere in the batch counts, however short it was.
            self.emergency_stop = any(batch)

    def _waiting_for(self) -> list[str]:
        if self._emergency is not None and self.emergency_stop is None:
            return [f"no emergency stop state on {self.topics['emergency_stop']}"]
        return []

    def _stop_reason(self) -> str | None:
        if self.emergency_stop:
            return f"the robot's emergency stop is on ({self.topics['emergency_stop']} is true)"
        return None

    def joint_commands(self, cmd: WheelCommand) -> tuple[list[float], list[float]]:
        """The two controllers' commands for one period: steering positions [rad] and drive spin rates [rad/s],
        one per wheel in the robot file's order."""
        steering = self.joints.steer_position(self.steer_target(cmd))
        drive = self.joints.drive_joint_velocity(cmd.drive_velocity)
        if steering.shape != (self.n,) or drive.shape != (self.n,):  # the controllers would reject it
            raise ValueError(f"a command for {self.n} wheels has {steering.size} steering and {drive.size} drive "
                             "values; it was not sent")
        return steering.tolist(), drive.tolist()

    def _publish(self, cmd: WheelCommand) -> None:
        steering, drive = self.joint_commands(cmd)
        refuse_non_finite("the steering and drive commands", steering, drive)
        # Drive first: a rest command stops the wheels before anything else.
        self._drive.write(Float64MultiArray(data=drive))
        self._steering.write(Float64MultiArray(data=steering))

    def describe(self, meas, cmd: WheelCommand, state: str) -> str:
        """A dry run's report: the measured wheels and the commands that would be published, per wheel."""
        steering, drive = self.joint_commands(cmd)
        if self._emergency is None:
            estop = "no emergency stop topic"
        else:
            estop = f"emergency stop {'on' if self.emergency_stop else 'off'} ({self.topics['emergency_stop']})"
        lines = [
            f"dry run on {self.where}: joint states from {self.topics['joint_states']}, {estop}; "
            f"tracker state {state}.",
            f"Would publish on {self.topics['steering_commands']} and {self.topics['drive_commands']} "
            "(nothing was sent):",
            f"{'wheel':>5}  {'steer joint':<28}{'position':>10}  {'drive joint':<28}{'velocity':>10}"
            f"  {'measured beta':>13}",
        ]
        for i in range(self.n):
            lines.append(
                f"{i + 1:>5}  {self.joints.steer_joints[i]:<28}{steering[i]:>10.4f}  "
                f"{self.joints.drive_joints[i]:<28}{drive[i]:>10.4f}  {meas.beta[i]:>13.4f}")
        lines.append("positions and angles in rad, velocities in rad/s; wheels in the robot file's order.")
        return "\n".join(lines)

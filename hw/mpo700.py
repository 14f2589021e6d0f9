"""Target `mpo700`: the Neobotix MPO-700 over ROS 2, through Neobotix's drive driver.

swmrctl takes the place of Neobotix's kinematics node (`neo_omnidrive_node`) and talks to
`neo_omnidrive_socketcan_node` directly, over plain DDS (the `cyclonedds` package, optional extra `mpo700`):

- out: `drives/joint_trajectory` (trajectory_msgs/JointTrajectory), one point per control step: for every
  wheel its drive joint's velocity [rad/s] and its steer joint's position [rad], the angle the wheel is
  to have reached at the end of the period; and, as neo_omnidrive_node did, `odom` and `/tf` (odometry_out.py);
- in: `drives/joint_states` (sensor_msgs/JointState): steering angles, and through wheel odometry the pose
  and body twist (`swmrctl.estimation`); `emergency_stop_state` (neo_msgs2/EmergencyStopState).

Joint names, the order of the wheels, signs, offsets, topics and timeouts come from the robot file's
`hardware` section (interface `neobotix`). Safety as every ROS target's (ros_target.py), plus: nothing is
published before the e-stop state has arrived, a state other than EMFREE stops the run, and so does no e-stop
state for `hardware.emergency_stop_timeout`. If the loop itself
stalls, the driver zeroes the drive velocities after its `trajectory_timeout` (0.1 s) without a command.
"""

from __future__ import annotations

import time

from swmrctl.interfaces import WheelCommand

from .ros_dds import refuse_non_finite
from .ros_target import RosTarget
from .ros_types import (
    EMERGENCY_STATE_NAMES,
    EMFREE,
    Duration,
    EmergencyStopState,
    Header,
    JointTrajectory,
    JointTrajectoryPoint,
    Time,
)


def _emergency_cause(state: EmergencyStopState) -> str:
    causes = [name for name, on in [
        ("button", state.emergency_button_stop), ("scanner", state.scanner_stop),
        ("software", state.software_stop),
    ] if on]
    name = EMERGENCY_STATE_NAMES.get(state.emergency_state, f"unknown state {state.emergency_state}")
    return f"{name} ({', '.join(causes)})" if causes else name


class Mpo700(RosTarget):
    name = "mpo700"
    interface = "neobotix"
    driver = "MPO-700 driver (neo_omnidrive_socketcan_node)"

    def _open(self) -> None:
        self.emergency_state: EmergencyStopState | None = None
        self._emergency = self._robot_input("emergency_stop_state", EmergencyStopState)
        self.emergency_topic = self.topics["emergency_stop_state"]
        self._commands = self._writer("joint_trajectory", JointTrajectory)

    def _take_extra(self) -> None:
        for msg in self._emergency.take(N=100):
            if isinstance(msg, EmergencyStopState):
                self._emergency_stop_heard()
                # Keep the first non-free state of the batch: a short stop between two steps still counts.
                if self.emergency_state is None or self.emergency_state.emergency_state == EMFREE:
                    self.emergency_state = msg

    def _waiting_for(self) -> list[str]:
        if self.emergency_state is None:
            return [f"no emergency stop state on {self.topics['emergency_stop_state']}"]
        return []

    def _stop_reason(self) -> str | None:
        if self.emergency_state.emergency_state != EMFREE:
            return f"the robot's emergency stop is {_emergency_cause(self.emergency_state)}"
        return None

    def trajectory_message(self, cmd: WheelCommand) -> JointTrajectory:
        """The driver's command for one control period: each steer joint at the angle the wheel reaches at
        the end of the period, each drive joint at its wheel's spin rate."""
        # The drive joints' positions are not read by the driver: the measured wheel angles.
        positions, velocities = self.joints.to_joints(
            self.rolling_angle, self.steer_target(cmd), cmd.steer_rate, cmd.drive_velocity)
        point = JointTrajectoryPoint(
            positions=positions.tolist(), velocities=velocities.tolist(),
            time_from_start=Duration(0, int(round(self.period * 1e9))),
        )
        return JointTrajectory(Header(Time.from_seconds(time.time()), ""), list(self.joints.names), [point])

    def _publish(self, cmd: WheelCommand) -> None:
        msg = self.trajectory_message(cmd)
        refuse_non_finite("the joint trajectory", msg.points[0].positions, msg.points[0].velocities)
        self._commands.write(msg)

    def describe(self, meas, cmd: WheelCommand, state: str) -> str:
        """A dry run's report: the measured wheels and the message that would be published, per paper wheel."""
        msg = self.trajectory_message(cmd)
        point = msg.points[0]
        lines = [
            f"dry run on {self.where}: joint states from {self.topics['joint_states']}, emergency stop "
            f"{_emergency_cause(self.emergency_state)}; tracker state {state}.",
            f"Would publish on {self.topics['joint_trajectory']} (nothing was sent):",
            f"{'wheel':>5}  {'drive joint':<34}{'velocity':>10}  {'steer joint':<34}{'position':>10}"
            f"  {'measured beta':>13}",
        ]
        for i in range(self.n):
            lines.append(
                f"{i + 1:>5}  {self.joints.drive_joints[i]:<34}{point.velocities[2 * i]:>10.4f}  "
                f"{self.joints.steer_joints[i]:<34}"
                f"{point.positions[2 * i + 1]:>10.4f}  {meas.beta[i]:>13.4f}")
        lines.append("velocities in rad/s, positions and angles in rad; wheels in the paper's order.")
        return "\n".join(lines)

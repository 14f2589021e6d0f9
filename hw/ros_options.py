"""How to reach a robot over ROS 2: the options every ROS target takes (the command line's --namespace,
--domain-id and --dry-run)."""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

from swmrctl.interfaces import TargetOptionError


@dataclass(frozen=True, kw_only=True)
class RosOptions:
    namespace: str | None = None  # ROS namespace of the robot's nodes; None: the robot file's `hardware.namespace`
    domain_id: int | None = None  # ROS 2 / DDS domain id, 0..232; None: 0 (`swmrctl track` resolves $ROS_DOMAIN_ID)
    dry_run: bool = False  # read the robot, print the first command, send nothing

    def checked(self) -> RosOptions:
        """These options with the domain id resolved (given, $ROS_DOMAIN_ID, else 0), or TargetOptionError."""
        from swmrctl.config import ros_name_problem

        if self.namespace is not None and ros_name_problem(self.namespace, namespace=True):
            raise TargetOptionError("namespace", ros_name_problem(self.namespace, namespace=True))
        resolved = self
        if self.domain_id is None:
            env = os.environ.get("ROS_DOMAIN_ID", "").strip()
            if env and not env.isdigit():
                raise TargetOptionError(None, f"ROS_DOMAIN_ID must be a whole number, got '{env}'")
            resolved = replace(self, domain_id=int(env) if env else 0)
        if not 0 <= resolved.domain_id <= 232:  # the largest domain whose RTPS ports fit in 16 bits
            raise TargetOptionError("domain_id", f"must be in 0..232, got {resolved.domain_id}")
        return resolved

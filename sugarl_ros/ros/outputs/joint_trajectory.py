"""trajectory_msgs/JointTrajectory for a joint trajectory controller: one point 1/rate_hz ahead, at the
integrated positions with their velocities (the safe command: the held position, velocity 0)."""
from __future__ import annotations

from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

MESSAGE = JointTrajectory
TOPIC = "/joint_trajectory_controller/joint_trajectory"


def velocity(cfg) -> bool:
    return False


def message(command, cfg, stamp_ns: int) -> JointTrajectory:
    ahead = int(round(cfg.period * 1e9))
    point = JointTrajectoryPoint(positions=[float(v) for v in command.positions],
                                 velocities=[float(v) for v in command.velocities],
                                 time_from_start=Duration(sec=ahead // 1_000_000_000, nanosec=ahead % 1_000_000_000))
    msg = JointTrajectory(joint_names=list(cfg.joint_names), points=[point])
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000
    return msg

"""Twist passthrough for a velocity-controlled head: pan rate on angular.z, tilt rate on angular.y, after the
limits and smoothing (`core.pan_tilt`); linear components are never sent."""
from __future__ import annotations

from geometry_msgs.msg import Twist

MESSAGE = Twist
TOPIC = "/head/cmd_vel"


def velocity(cfg) -> bool:
    return True


def message(command, cfg, stamp_ns: int) -> Twist:
    msg = Twist()
    msg.angular.z, msg.angular.y = float(command.velocities[0]), float(command.velocities[1])
    return msg

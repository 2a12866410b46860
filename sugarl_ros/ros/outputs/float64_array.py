"""std_msgs/Float64MultiArray for a ros2_control forward command controller: the joints' positions
(`command_mode` position: integrated from the Twist) or velocities, in `joint_names` order."""
from __future__ import annotations

from std_msgs.msg import Float64MultiArray

MESSAGE = Float64MultiArray
TOPIC = "/forward_position_controller/commands"


def velocity(cfg) -> bool:
    return cfg.command_mode == "velocity"


def message(command, cfg, stamp_ns: int) -> Float64MultiArray:
    values = command.velocities if velocity(cfg) else command.positions
    return Float64MultiArray(data=[float(v) for v in values])

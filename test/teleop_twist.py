"""Twist messages built the way sugarl-teleop builds them."""
from sugarl_ros.tools.teleop import make_twist


def twist(linear_x=0.0, linear_y=0.0, linear_z=0.0, yaw_rate=0.0, pitch_rate=0.0):
    return make_twist([linear_x, linear_y, linear_z, yaw_rate, pitch_rate])

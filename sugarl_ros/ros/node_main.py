"""The one `main` of every node: init, build, spin, clean exit on Ctrl-C and on external shutdown.

Exit codes: 0 after a clean shutdown, 2 when the node refuses its parameters (the error names the
parameter). `--params-file F` without `--ros-args` is accepted, as `ros2 run` users type it.
"""
from __future__ import annotations

import signal
from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from sugarl_ros.ros.ros_io import ros_argv

BAD_PARAMETERS = 2


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def run_node(make_node: Callable[[], Node], name: str, argv: list[str] | None = None) -> int:
    """Run the node `make_node()` builds until Ctrl-C or shutdown; returns the process exit code.

    SIGINT and SIGTERM end the spin with the ROS context still valid, so `destroy_node` can finish its
    work (the recorder closes its bags) and still log through rosout; rclpy's own handlers would shut
    the context down first. Every node has a timer of at most a second, so the spin notices promptly.
    """
    rclpy.init(args=ros_argv(argv), signal_handler_options=SignalHandlerOptions.NO)    # Jazzy: returns None
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        node = make_node()
    except (ValueError, TypeError, ParameterException) as exc:
        rclpy.logging.get_logger(name).fatal(f"bad configuration: {exc}")
        rclpy.try_shutdown()
        return BAD_PARAMETERS
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0

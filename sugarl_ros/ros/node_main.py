"""The one `main` of every node: init, build, spin, clean exit on Ctrl-C and on external shutdown
(`run_node`; `run_nodes` for several nodes composed into one process).

Exit codes: 0 after a clean shutdown, 2 when the node refuses its parameters (the error names the
parameter). `--params-file F` without `--ros-args` is accepted, as `ros2 run` users type it.
"""
from __future__ import annotations

import signal
from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from sugarl_ros.ros.ros_io import ros_argv

BAD_PARAMETERS = 2


class _Stop:
    """Set by SIGINT/SIGTERM; the spin loop checks it between callbacks, so no callback is cut short."""

    def __init__(self) -> None:
        self.signal: str | None = None

    def __call__(self, signum, frame) -> None:
        self.signal = signal.Signals(signum).name


def run_node(make_node: Callable[[], Node], name: str, argv: list[str] | None = None) -> int:
    """Run the node `make_node()` builds until Ctrl-C, SIGTERM or shutdown; returns the process exit code.

    SIGINT and SIGTERM stop the spin between two callbacks, with the ROS context still valid, so
    `destroy_node` can finish its work (the recorder closes its bags, the trainer saves a checkpoint of
    a finished update) and still log through rosout; rclpy's own handlers would shut the context down
    first and interrupt whatever ran. A signal during start-up ends the node before it spins.
    """
    return run_nodes([(name, make_node)], argv)


def run_nodes(makers: list[tuple[str, Callable[[], Node]]], argv: list[str] | None = None) -> int:
    """`run_node` for several nodes in one process and one executor (ROS 2 composition): built in
    order, spun together, destroyed in reverse order. A node that refuses its parameters ends the
    process with exit code 2 (the nodes built before it are destroyed first)."""
    stop = _Stop()
    rclpy.init(args=ros_argv(argv), signal_handler_options=SignalHandlerOptions.NO)    # Jazzy: returns None
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    nodes: list[Node] = []
    for name, make_node in makers:
        try:
            nodes.append(make_node())
        except (ValueError, TypeError, ParameterException) as exc:
            rclpy.logging.get_logger(name).fatal(f"bad configuration: {exc}")
            for node in reversed(nodes):
                node.destroy_node()
            rclpy.try_shutdown()
            return BAD_PARAMETERS
    executor = SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        while stop.signal is None and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    finally:
        for node in reversed(nodes):
            executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0

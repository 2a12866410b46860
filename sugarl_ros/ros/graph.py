"""Start a sim_bridge process and a SimClient beside it: the small graph the demo and benchmarks drive."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from typing import Iterator

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.context import Context

from sugarl_ros.ros.sim_client import SimClient


@contextlib.contextmanager
def ros_domain() -> Iterator[int]:
    """The caller's ROS_DOMAIN_ID, or a free one from domain_coordinator when none is set."""
    if "ROS_DOMAIN_ID" in os.environ:
        yield int(os.environ["ROS_DOMAIN_ID"])
        return
    from domain_coordinator import domain_id

    # Entered by hand: domain_id() is a generator that must not see our exceptions (it would retry).
    claim = domain_id()
    did = claim.__enter__()
    os.environ["ROS_DOMAIN_ID"] = str(did)
    try:
        yield did
    finally:
        del os.environ["ROS_DOMAIN_ID"]
        claim.__exit__(None, None, None)


class SpinningContext:
    """A private rclpy context whose executor spins in a background thread; nodes join with add()."""

    def __init__(self, context: Context, executor: SingleThreadedExecutor) -> None:
        self.context, self.executor, self.nodes = context, executor, []

    def add(self, node):
        self.executor.add_node(node)
        self.nodes.append(node)
        return node


@contextlib.contextmanager
def spinning_context(domain_id: int) -> Iterator[SpinningContext]:
    """Init a private context on `domain_id`, spin it in a thread; on exit destroy its nodes and shut down."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=context)  # spins beside other Python threads
    stopping = threading.Event()

    def spin() -> None:
        try:
            executor.spin()
        except Exception:
            # a callback that ends while the executor shuts down touches its destroyed guard condition
            # (rclpy raises InvalidHandle from the handler): expected then, a real failure before
            if not stopping.is_set():
                raise

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    holder = SpinningContext(context, executor)
    try:
        yield holder
    finally:
        stopping.set()
        executor.shutdown(timeout_sec=2)
        for node in holder.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        spinner.join(timeout=2)


@contextlib.contextmanager
def bridge_and_client(params: dict, quiet: bool = False, topics: dict | None = None) -> Iterator[SimClient]:
    """sim_bridge in its own process with `params`, and a spinning SimClient (of `topics`) in this one."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with ros_domain() as did:
        args = [sys.executable, "-m", "sim_bridge.node", "--ros-args"]
        for key, value in params.items():
            args += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
        out = subprocess.DEVNULL if quiet else None
        bridge = subprocess.Popen(args, stdout=out, stderr=out)
        try:
            with spinning_context(did) as ros:
                yield ros.add(SimClient(context=ros.context, topics=topics))
        finally:
            bridge.send_signal(signal.SIGINT)
            try:
                bridge.wait(timeout=10)
            except subprocess.TimeoutExpired:
                bridge.kill()

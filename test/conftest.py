"""Shared fixtures: an isolated ROS domain per test run, a private rclpy context, and a ready env."""
from __future__ import annotations

import os
import threading
from typing import Callable

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def ros_domain():
    """A ROS domain id no other process on this machine uses, held for the whole run."""
    from domain_coordinator import domain_id

    with domain_id() as did:
        os.environ["ROS_DOMAIN_ID"] = str(did)
        yield did


@pytest.fixture
def ros_context(ros_domain):
    """A private rclpy context (and an executor spinning it in a thread) for one test."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    executor = SingleThreadedExecutor(context=context)
    thread = threading.Thread(target=executor.spin, daemon=True)
    holder = {"context": context, "executor": executor, "nodes": []}

    def add(node):
        executor.add_node(node)
        holder["nodes"].append(node)
        return node

    holder["add"] = add
    thread.start()
    yield holder
    executor.shutdown(timeout_sec=2)
    for node in holder["nodes"]:
        node.destroy_node()
    rclpy.try_shutdown(context=context)
    thread.join(timeout=2)


def wait_until(predicate: Callable[[], bool], timeout: float = 20.0, what: str = "condition") -> None:
    """Poll until predicate() holds; fail the test naming what did not happen."""
    from sugarl_ros.sim_client import wait_until as poll

    poll(predicate, timeout, what)


@pytest.fixture(scope="session")
def lift_env():
    """One Lift env shared by the pure tests (construction takes seconds)."""
    from sim_bridge.env import make_env

    env = make_env()
    yield env
    env.close()

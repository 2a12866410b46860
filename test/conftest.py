"""Shared fixtures: an isolated ROS domain per test run, a private rclpy context, and a ready env."""
from __future__ import annotations

import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"   # the test graph stays on this machine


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
    from sugarl_ros.ros.graph import spinning_context

    with spinning_context(ros_domain) as ros:
        yield ros


@pytest.fixture(scope="session")
def lift_env():
    """One Lift env shared by the pure tests (construction takes seconds)."""
    from sim_bridge.env import make_env

    env = make_env()
    yield env
    env.close()

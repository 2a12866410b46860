"""Shared fixtures: an isolated ROS domain per test run, a private rclpy context, and a ready env."""
from __future__ import annotations

import os
import subprocess

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"   # the test graph stays on this machine

# modules whose tests start node processes without the ros_domain fixture (they pick their own domain)
GRAPH_MODULES = {"test_launch", "test_fuzz", "test_kill_matrix", "test_memory", "test_setup_and_teleop"}


def pytest_collection_modifyitems(items) -> None:
    """The graph tier (pytest.ini): every test that needs a ROS domain, or lives in a module that launches nodes."""
    for item in items:
        if {"ros_domain", "ros_context"} & set(item.fixturenames) or item.module.__name__ in GRAPH_MODULES:
            item.add_marker(pytest.mark.graph)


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


@pytest.fixture
def small_disk(tmp_path):
    """small_disk(size) -> the folder of a file system of that size (a tmpfs: needs root, else skipped),
    unmounted after the test; what a full disk does to a node is tested on it."""
    mounts = []

    def mount(size: str):
        folder = tmp_path / f"disk{len(mounts)}"
        folder.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                              capture_output=True, text=True)
        if done.returncode:
            pytest.skip(f"cannot mount a small tmpfs here (root needed): {done.stderr.strip()}")
        mounts.append(folder)
        return folder

    yield mount
    for folder in mounts:
        subprocess.run(["umount", "-l", str(folder)], check=True)


def fill(folder) -> int:
    """Write into `folder` until its file system is full; returns the bytes written."""
    written = 0
    with open(os.path.join(folder, "filler"), "wb", buffering=0) as f:
        try:
            while True:
                written += f.write(b"\0" * 4096)
        except OSError:
            return written

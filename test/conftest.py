"""Shared fixtures: an isolated ROS domain per test run, a private rclpy context, a ready env, and the two
recordings of a real graph the bag, trainer and Atari tests read (made once a run: once per worker of
`make test`'s pytest-xdist workers, each in its own ROS domain and temporary folder)."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"   # the test graph stays on this machine

# modules whose tests start node processes without the ros_domain fixture (they pick their own domain)
GRAPH_MODULES = {"test_launch", "test_fuzz", "test_kill_matrix", "test_setup_and_teleop"}


def pytest_collection_modifyitems(items) -> None:
    """The graph tier (pytest.ini): every test that needs a ROS domain, or lives in a module that launches nodes."""
    for item in items:
        if {"ros_domain", "ros_context"} & set(item.fixturenames) or item.module.__name__ in GRAPH_MODULES:
            item.add_marker(pytest.mark.graph)
    if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:   # the long tiers first: no long test is left for last
        items.sort(key=lambda item: 0 if item.get_closest_marker("slow") else 1 if item.get_closest_marker("graph") else 2)


def pytest_configure(config) -> None:
    """On one of several xdist workers, this worker's tests and the node processes they start take its share
    of the cores (OpenMP and BLAS threads), not every core each: threads that outnumber the cores spin."""
    if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
        from hardware import cores_of_this_worker

        share = str(cores_of_this_worker())
        for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(name, share)
        import torch

        torch.set_num_threads(int(share))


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


# --- the two recordings several test modules read (session-scoped: each is made once a run) -------------------
ROOT = Path(__file__).resolve().parents[1]
BOXING_UPDATES = 200
BOXING_SHARED = {"dqn_learning_starts": 100}   # Q learns within the short run (the inverse models from the first batch)


@pytest.fixture(scope="session")
def recorded(tmp_path_factory, ros_domain) -> Path:
    """Three 15-step Lift episodes recorded by the stack itself (uniform random actions: the warm-up)."""
    from launch_run import Launch, group_bags

    runs = tmp_path_factory.mktemp("runs")
    with Launch(runs, "nodes.sim_bridge.parameters.horizon=30", "nodes.recorder.parameters.max_episodes=3") as run:
        assert run.wait(240) == 0, run.output()[-3000:]
    (bag,) = group_bags(run.run_dir)
    return bag


@pytest.fixture(scope="session")
def boxing_run(tmp_path_factory, ros_domain) -> Path:
    """configs/atari_boxing.yaml, as shipped but short: ~100-step games (400 emulator frames) and 200 updates,
    the acting weights written every 10 updates, collecting and training alternating (max_due_updates 0)."""
    sets = ["nodes.sim_bridge.parameters.atari_max_frames=400", f"nodes.trainer.parameters.max_updates={BOXING_UPDATES}",
            "nodes.trainer.parameters.acting_every=10", "nodes.trainer.parameters.checkpoint_every=20",
            "nodes.trainer.parameters.watch_period=0.5", "nodes.policy_node.parameters.max_due_updates=0"]
    sets += [f"shared.{k}={v}" for k, v in BOXING_SHARED.items()]   # the config's shared block: policy and trainer alike
    from launch_run import Launch

    runs = tmp_path_factory.mktemp("runs")
    with Launch(runs, *sets, config=ROOT / "configs" / "atari_boxing.yaml", name="atari_boxing") as run:
        assert run.wait(400) == 0, run.output()[-3000:]
    (run.run_dir / "launch.log").write_text(run.output())
    return run.run_dir

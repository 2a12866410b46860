"""Simulation step throughput, measured side by side in one run.

1. This project's env (one active camera, effects off, one RGB+depth pass per agent step) vs
   Robosuite's default camera-observation loop for the same task and image size (sideview camera,
   default render settings, observations rendered on every control step of an action_repeat).
2. Steps/s through the ROS lockstep bridge (sim_bridge in its own process) vs the env called directly.

    .venv/bin/python bench/sim_step.py [--steps 200]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from sim_bridge.env import EnvConfig, make_env
from sugarl_ros.ros.graph import bridge_and_client
from sugarl_ros.ros.ros_io import sensory_action_twist


WARMUP = 100


def actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, 12))


def project_env_rate(n: int) -> float:
    env = make_env(horizon=100_000)
    env.reset(seed=0)
    acts = actions(n)
    for a in actions(WARMUP, seed=1):
        env.step(a)
    start = time.perf_counter()
    for a in acts:
        env.step(a)
    rate = n / (time.perf_counter() - start)
    env.close()
    return rate


def robosuite_default_rate(n: int, cfg: EnvConfig) -> float:
    import robosuite
    from robosuite.controllers import load_composite_controller_config

    controllers = load_composite_controller_config(controller="BASIC", robot=cfg.robot)
    env = robosuite.make(cfg.task, robots=cfg.robot, controller_configs=controllers,
                         has_renderer=False, has_offscreen_renderer=True, use_camera_obs=True, camera_names="sideview",
                         camera_heights=cfg.image_height, camera_widths=cfg.image_width, camera_depths=True,
                         reward_shaping=True, control_freq=cfg.control_freq, horizon=10_000, ignore_done=True)
    env.reset()
    acts = actions(n)[:, :7]
    for a in actions(WARMUP, seed=1)[:, :7]:
        env.step(a)
    start = time.perf_counter()
    for a in acts:
        for _ in range(cfg.action_repeat):
            obs, *_ = env.step(a)
        np.ascontiguousarray(obs["sideview_image"][::-1])  # robosuite's image is bottom row first
    rate = n / (time.perf_counter() - start)
    env.close()
    return rate


def ros_bridge_rate(n: int) -> float:
    from sensor_msgs.msg import Image
    from sugarl_msgs.msg import StepInfo

    # The policy side needs the image and the step outcome (depth still rendered and published).
    topics = {"camera/image_raw": Image, "sim/step_info": StepInfo}
    with bridge_and_client({"seed": 0, "horizon": 100_000}, quiet=True, topics=topics) as client:
        stamp = client.wait_for_bridge(timeout=120)
        for a in actions(WARMUP, seed=1):  # a fresh process: numba JIT and the first renders
            stamp = client.step(stamp, a[:7], twist_of(a))
        start = time.perf_counter()
        for a in actions(n):
            stamp = client.step(stamp, a[:7], twist_of(a))
        return n / (time.perf_counter() - start)


def twist_of(a: np.ndarray):
    """The Twist that asks for the normalised sensory action a[7:] over one agent step of the default env."""
    cfg = EnvConfig()
    return sensory_action_twist(a[7:], cfg.step_duration, cfg.camera)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=300)
    n = p.parse_args().steps
    cfg = EnvConfig()
    ours = project_env_rate(n)
    default = robosuite_default_rate(n, cfg)
    ros = ros_bridge_rate(n)
    direct = project_env_rate(n)  # again, right beside the ROS run
    print(f"\n{cfg.task} {cfg.robot}, {cfg.image_width}x{cfg.image_height}, action_repeat {cfg.action_repeat}, {n} agent steps each")
    print(f"  robosuite default camera-obs loop : {default:7.1f} agent steps/s")
    print(f"  sugarl_ros env (direct)           : {ours:7.1f} agent steps/s   ratio {ours / default:.2f}x (target >= 2)")
    print(f"  sugarl_ros env (direct, again)    : {direct:7.1f} agent steps/s")
    print(f"  through the ROS lockstep bridge   : {ros:7.1f} agent steps/s   ratio {ros / direct:.2f} of direct (target >= 0.9)")


if __name__ == "__main__":
    main()

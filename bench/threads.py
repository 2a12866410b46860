"""The trainer's torch threads: one SUGARL-DrQ update with 1 thread against 2, at each shipped config's sizes.

On 2 cores the actors of an alternating run (`max_due_updates` 0, or a trainer they wait for) need
little CPU while the trainer updates, so configs/look.yaml gives the trainer both (`torch_threads: 2`,
torch's own choice where it sees 2 cores). This prints, side by side in one run, the median seconds of
`SugarlAgent.update` at the agent block and image size of configs/look.yaml, configs/demo.yaml and
configs/train.yaml, alternating the thread count update by update on the same batches (so load swings
hit both alike), and the 2-thread speed-up. Random frames and identity camera poses fill the replay:
the time of an update does not depend on what the pixels show.

    .venv/bin/python bench/threads.py [--updates 8] [--configs configs/look.yaml ...]
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch

from sugarl_ros.core import params
from sugarl_ros.core.agents.drq import SugarlAgent
from sugarl_ros.core.camera import intrinsics
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.launch_config import load, parameters_of
from update import filled_replay   # bench/update.py: random frames in episodes

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ("configs/look.yaml", "configs/demo.yaml", "configs/train.yaml")
MOTOR_DIM = 7   # Panda OSC_POSE: 6 + gripper (as filled_replay's actions)


def sizes(config: Path) -> tuple[AgentConfig, int, int]:
    """The trainer's AgentConfig and the bridge's image size (width, height) of a launch config."""
    launch = load(str(config), [])[1]
    nodes = {n.name: parameters_of(launch, n.name) for n in launch.nodes}
    fields = {p.name for p in params.parameters(AgentConfig)}
    agent = params.from_parameters(AgentConfig, {k: v for k, v in nodes["trainer"].items() if k in fields})
    bridge = nodes["sim_bridge"]
    return agent, int(bridge.get("image_width", 84)), int(bridge.get("image_height", 84))


def compare(config: Path, updates: int) -> tuple[float, float, AgentConfig, tuple[int, int]]:
    """Median update seconds with 1 and with 2 torch threads, alternating on the same batches."""
    cfg, width, height = sizes(config)
    replay = filled_replay(cfg, 1500, size=(height, width), episode=100, poses=True)
    k = intrinsics(45.0, width, height)
    agents = {threads: SugarlAgent(MOTOR_DIM, height, cfg, intrinsics=k) for threads in (1, 2)}
    times = {1: [], 2: []}
    for i in range(updates + 2):
        batch = replay.sample(cfg.batch_size)
        for threads, agent in agents.items():
            torch.set_num_threads(threads)
            t0 = time.perf_counter()
            agent.update(batch)
            if i >= 2:                 # the first two are warm-up
                times[threads].append(time.perf_counter() - t0)
    return float(np.median(times[1])), float(np.median(times[2])), cfg, (width, height)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--updates", type=int, default=8)
    p.add_argument("--configs", nargs="+", default=list(CONFIGS))
    args = p.parse_args()
    print(f"{len(os.sched_getaffinity(0))} CPUs; median of {args.updates} updates each, 1 and 2 threads alternating")
    for name in args.configs:
        one, two, cfg, (width, height) = compare(ROOT / name, args.updates)
        print(f"  {name:20s} {width}x{height}, batch {cfg.batch_size}, hidden {cfg.hidden_dim}, inverse {cfg.inverse_input}: "
              f"1 thread {one:5.2f} s, 2 threads {two:5.2f} s per update ({one / two:.2f}x)")


if __name__ == "__main__":
    main()

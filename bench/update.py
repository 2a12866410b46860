"""SUGARL-DrQ update speed at batch 256: fp32 vs bfloat16 autocast (both channels_last), side by side.

Also prints the share of an update's wall time spent sampling the replay (stack and n-step rebuild).

    .venv/bin/python bench/update.py [--updates 10] [--batch 256]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from sugarl_ros.agent import SugarlAgent
from sugarl_ros.config import AgentConfig
from sugarl_ros.replay import ReplayBuffer


def filled_replay(steps: int = 2000, seed: int = 0) -> ReplayBuffer:
    """A replay of random 84x84 frames in episodes of 250 steps."""
    rng = np.random.default_rng(seed)
    replay = ReplayBuffer(steps + 10, (84, 84), motor_dim=7, seed=seed)
    frame = lambda: rng.integers(0, 256, (84, 84, 3), dtype=np.uint8)  # noqa: E731
    replay.add_first(frame())
    for t in range(steps):
        end = (t + 1) % 250 == 0
        replay.add_step(rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 5), rng.normal(), frame(), False, end)
        if end:
            replay.add_first(frame())
    return replay


def time_updates(cfg: AgentConfig, replay: ReplayBuffer, updates: int, batch: int) -> tuple[float, float]:
    """(agent.update calls per second, fraction of sample + update time spent sampling)."""
    torch.manual_seed(0)
    agent = SugarlAgent(7, 84, cfg)
    agent.update(replay.sample(batch))  # warm-up
    sampling = total = 0.0
    for _ in range(updates):
        t0 = time.perf_counter()
        b = replay.sample(batch)
        t1 = time.perf_counter()
        agent.update(b)
        t2 = time.perf_counter()
        sampling += t1 - t0
        total += t2 - t0
    return updates / (total - sampling), sampling / total


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--updates", type=int, default=10)
    p.add_argument("--batch", type=int, default=256)
    args = p.parse_args()
    replay = filled_replay()
    fp32, share32 = time_updates(AgentConfig(bf16=False, channels_last=True), replay, args.updates, args.batch)
    bf16, share16 = time_updates(AgentConfig(bf16=True, channels_last=True), replay, args.updates, args.batch)
    print(f"\nSUGARL-DrQ update, batch {args.batch}, 3x84x84 stack, {torch.get_num_threads()} threads, {args.updates} updates each")
    print(f"  fp32 channels_last : {fp32:6.2f} updates/s ({1 / fp32:.2f} s each), sampling {100 * share32:4.1f}% of the time")
    print(f"  bf16 channels_last : {bf16:6.2f} updates/s ({1 / bf16:.2f} s each), sampling {100 * share16:4.1f}% of the time")
    print(f"  bf16 / fp32        : {bf16 / fp32:.2f}x (target >= 3)")


if __name__ == "__main__":
    main()

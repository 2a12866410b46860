"""SUGARL-DrQ update speed at batch 256: fp32 vs bfloat16 convolutions, for both inverse-model inputs.

Prints, side by side in one run, the median update time of fp32 and bf16 (both channels_last) with
the inverse model on its own conv encoder (`inverse_input: own_encoder`, the default) and on the
shared encoder's detached features (`shared_features`), and the share of time spent sampling the
replay. For each inverse input the fp32 and the bf16 agent's updates are interleaved on the same
batches, so that the load swings of a shared machine hit both alike. (Interleaving all four agents
inflated the fp32 times by ~2x, cache and memory effects of four resident agents, so pairs only.)

    .venv/bin/python bench/update.py [--updates 10] [--batch 256] [--profile]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from sugarl_ros.core.agent import SugarlAgent
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.replay import ReplayBuffer


def filled_replay(cfg: AgentConfig, steps: int = 2000, seed: int = 0) -> ReplayBuffer:
    """A replay (built from the agent config) of random 84x84 frames in episodes of 250 steps."""
    rng = np.random.default_rng(seed)
    replay = ReplayBuffer(steps + 10, (84, 84), motor_dim=7, frame_stack=cfg.frame_stack, n_step=cfg.n_step, seed=seed)
    frame = lambda: rng.integers(0, 256, (84, 84, 3), dtype=np.uint8)  # noqa: E731
    replay.add_first(frame())
    for t in range(steps):
        end = (t + 1) % 250 == 0
        replay.add_step(rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 5), rng.normal(), frame(), False, end)
        if end:
            replay.add_first(frame())
    return replay


def time_interleaved(configs: dict,  replay: ReplayBuffer, updates: int, batch: int,
                     profile: bool = False) -> dict[str, tuple[float, float]]:
    """Median seconds per agent.update and the sampling share for each config, updates interleaved
    (A, B, A, B, ...) on the same batches, so that load swings on a shared machine hit every
    config alike."""
    agents = {name: SugarlAgent(7, 84, cfg) for name, cfg in configs.items()}
    for agent in agents.values():
        agent.update(replay.sample(batch))  # warm-up
    times = {name: [] for name in agents}
    sampling = 0.0
    for _ in range(updates):
        t0 = time.perf_counter()
        b = replay.sample(batch)
        sampling += time.perf_counter() - t0
        for name, agent in agents.items():
            t1 = time.perf_counter()
            agent.update(b)
            times[name].append(time.perf_counter() - t1)
    if profile:
        for name, agent in agents.items():
            with torch.profiler.profile() as prof:
                agent.update(replay.sample(batch))
            print(name, prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))
    per_sample = sampling / updates
    return {name: (float(np.median(t)), per_sample / (per_sample + float(np.median(t)))) for name, t in times.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--updates", type=int, default=10)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--profile", action="store_true", help="print a torch profile of one update of each path")
    args = p.parse_args()
    replay = filled_replay(AgentConfig())
    rows = {}
    for inverse in ("own_encoder", "shared_features"):   # fp32 and bf16 interleaved, one pair at a time
        pair = time_interleaved({bf16: AgentConfig(bf16=bf16, channels_last=True, inverse_input=inverse)
                                 for bf16 in (False, True)}, replay, args.updates, args.batch, args.profile)
        rows.update({(inverse, bf16): v for bf16, v in pair.items()})
    print(f"\nSUGARL-DrQ update, batch {args.batch}, 3x84x84 stack, {torch.get_num_threads()} threads, "
          f"{args.updates} updates each, interleaved; median (channels_last)")
    for (inverse, bf16), (seconds, share) in rows.items():
        print(f"  {inverse:15s} {'bf16' if bf16 else 'fp32'} : {seconds:5.2f} s/update, sampling {100 * share:4.1f}% of the time")
    for inverse in ("own_encoder", "shared_features"):
        print(f"  {inverse:15s} bf16 / fp32 speed-up : {rows[inverse, False][0] / rows[inverse, True][0]:.2f}x "
              "(target >= 3, aim 4)")
    print(f"  bf16 own_encoder / shared_features time : "
          f"{rows['own_encoder', True][0] / rows['shared_features', True][0]:.2f}x")

if __name__ == "__main__":
    main()

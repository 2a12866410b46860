"""The learner alone, at the paper's sizes, on recorded-shape data: what a trainer sustains on a device.

For each agent family (SUGARL-DrQ on Robosuite's 84x84 RGB stack of 3, batch 256; SUGARL-DQN on Atari's
84x84 grey canvases, stack of 4, batch 32) and each precision mode the device computes (fp32; bf16 where
it is native or emulated, with the agents' bf16 forced on; with `--compile`, bf16 with the networks under
torch.compile), it builds the agent through its family (`sugarl_ros.core.agents`) from the backend's
spaces, fills the family's own replay with random transitions of the shapes the bags hold, and prints,
side by side in one run:

- the median seconds of one update (after warm-up ones), and its ratio to fp32;
- the updates per second a learner sustains for `--seconds`, sampling from the replay as the trainer
  does, and the agent steps per second of collection that keep the paper's schedule (one update per
  `update_every` agent steps).

It imports no ROS, simulator, image or plotting library: `bench/gpu.sh` runs it with a bare Python and torch.

    python bench/learner.py [--device cpu|cuda] [--seconds 20] [--compile] [--quick]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sugarl_ros.core import agents  # noqa: E402
from sugarl_ros.core.agents.networks import bf16_unsupported, native_bf16  # noqa: E402
from sugarl_ros.core.backends.atari import AtariConfig  # noqa: E402
from sugarl_ros.core.spaces import Box, Discrete, Spaces  # noqa: E402

# the paper's shapes as the bags hold them: (family, its spaces, frames of the bags (C, H, W), episode length)
PAPER = {
    "drq": (Spaces("robosuite", Box(7), Box(5), 3, 84, "Lift", 2), 250),
    "dqn": (Spaces("atari", Discrete(18), Discrete(16), 1, 84, "boxing", 4, AtariConfig().grid), 500),
}


def recorded_replay(family, agent, spaces: Spaces, episode: int, steps: int, seed: int = 0):
    """The family's replay of `agent` filled with `steps` random transitions shaped like a bag's: frames of
    the spaces' channels and size, motor and sensory actions of their spaces, episodes of `episode` steps."""
    rng = np.random.default_rng(seed)
    replay = family.replay(agent, seed)
    frame = lambda: rng.integers(0, 256, (spaces.size, spaces.size, spaces.channels), dtype=np.uint8)  # noqa: E731

    def action(space) -> np.ndarray:
        return np.array([rng.integers(space.n)], np.float32) if isinstance(space, Discrete) else \
            rng.uniform(-1, 1, space.size).astype(np.float32)

    replay.add_first(frame())
    for t in range(steps):
        end = (t + 1) % episode == 0
        replay.add_step(action(spaces.motor), action(spaces.sensory), float(rng.normal()), frame(), False, end)
        if end:
            replay.add_first(frame())
    return replay


def build(name: str, mode: str, device: str):
    family = agents.family(name)
    spaces, episode = PAPER[name]
    import dataclasses

    cfg = dataclasses.replace(family.config_type(), learning_starts=0, bf16=mode != "fp32")
    agent = family.build(cfg, spaces, device, seed=0)
    agent.step = 10 ** 6   # past the warm-up and learning_starts: every update is a whole one
    if mode == "bf16 compiled":   # every network in place (inductor); the update's Python glue stays eager
        for module in agent.MODULES:
            getattr(agent, module).compile()
    return family, agent, spaces, episode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seconds", type=float, default=20.0, help="sustained-throughput window per family and mode")
    parser.add_argument("--compile", action="store_true", help="also bf16 with the networks under torch.compile")
    parser.add_argument("--quick", action="store_true", help="a smoke run: a short replay, 2 timed updates, 2 s windows")
    parser.add_argument("--families", nargs="+", default=list(PAPER), choices=list(PAPER))
    args = parser.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit(f"bench/learner.py: no CUDA device visible to torch {torch.__version__}")
    unsupported = bf16_unsupported(device)
    modes = ["fp32"] + ([] if unsupported else ["bf16"] + (["bf16 compiled"] if args.compile else []))
    where = torch.cuda.get_device_name() if device.type == "cuda" else "CPU"
    bf16 = f"not computable: skipped ({unsupported})" if unsupported else "native" if native_bf16(device) else "emulated, forced on"
    print(f"learner alone on {where} (torch {torch.__version__}, {torch.get_num_threads()} threads); bf16 {bf16}")
    import sugarl_ros.core.agents.dqn as dqn
    import sugarl_ros.core.agents.drq as drq

    drq.native_bf16 = dqn.native_bf16 = lambda d: not unsupported   # measure bf16 wherever it computes at all
    timed, window, steps, warmup = (1, 0.1, 600, 1) if args.quick else (10, args.seconds, 5000, 3)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    for name in args.families:
        results = {}
        for mode in modes:
            family, agent, spaces, episode = build(name, mode, str(device))
            replay = recorded_replay(family, agent, spaces, episode, steps)
            for _ in range(warmup + (2 if mode == "bf16 compiled" else 0)):   # warm-up (and compilation)
                agent.update(replay.sample())
            sync()
            seconds = []
            for _ in range(timed):
                batch = replay.sample()
                t0 = time.perf_counter()
                agent.update(batch)
                sync()
                seconds.append(time.perf_counter() - t0)
            done, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < window:
                agent.update(replay.sample())
                done += 1
            sync()
            results[mode] = (statistics.median(seconds), done / (time.perf_counter() - t0), agent.cfg.update_every,
                             agent.cfg.batch_size)
        print(f"\n{family.title} ({name}), batch {results['fp32'][3]}, {spaces.channels}x{spaces.size}x{spaces.size} frames:")
        for mode, (median, rate, every, _) in results.items():
            print(f"  {mode:14s} {median:7.4f} s/update ({results['fp32'][0] / median:4.2f}x fp32); sustained "
                  f"{rate:7.1f} updates/s = {rate * every:8.1f} agent steps/s of collection on the paper's schedule")


if __name__ == "__main__":
    main()

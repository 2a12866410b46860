"""SUGARL-DrQ update speed at batch 256: fp32 vs bfloat16 convolutions, for both inverse-model inputs.

Prints, side by side in one run:
- the median update time of fp32 and bf16 (both channels_last) with the inverse model on its own conv
  encoder (`inverse_input: own_encoder`, the default) and on the shared encoder's detached features
  (`shared_features`), and the share of time spent sampling the replay. For each inverse input the
  fp32 and the bf16 agent's updates are interleaved on the same batches, so that the load swings of
  a shared machine hit both alike. (Interleaving all four agents inflated the fp32 times by ~2x,
  cache and memory effects of four resident agents, so pairs only.)
- the same own_encoder pair with glibc's default allocator, before `retain_freed_memory` (what the
  trainer turns on, `retain_memory`), so its gain is measured in the same run;
- where each path's time goes (a torch profile of one update: convolutions, fp32 linear layers, the
  rest) and the largest bf16/fp32 ratio the fp32 layers leave possible;
- the replay layout: the one gather from the channel-first store into shifted channels_last windows
  (what the agent does) vs the same from a channel-last (HWC) store.

    .venv/bin/python bench/update.py [--updates 10] [--batch 256] [--profile]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from sugarl_ros.core.agent import SugarlAgent, random_shift
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.memory import retain_freed_memory
from sugarl_ros.core.replay import ReplayBuffer

CONV_OPS = ("conv",)              # mkldnn_convolution, convolution_backward, mkldnn::_convolution_pointwise
LINEAR_OPS = ("aten::addmm", "aten::mm")


def filled_replay(cfg: AgentConfig, steps: int = 2000, seed: int = 0, size: tuple[int, int] = (84, 84),
                  episode: int = 250, poses: bool = False) -> ReplayBuffer:
    """A replay (built from the agent config) of random frames of `size` (height, width) in episodes of
    `episode` steps; with `poses`, identity camera poses too (what inverse_stabilise reads)."""
    rng = np.random.default_rng(seed)
    replay = ReplayBuffer(steps + 10, size, motor_dim=7, frame_stack=cfg.frame_stack, n_step=cfg.n_step, seed=seed,
                          store_poses=poses)
    frame = lambda: rng.integers(0, 256, (*size, 3), dtype=np.uint8)  # noqa: E731
    pose = np.eye(4) if poses else None
    replay.add_first(frame(), pose=pose)
    for t in range(steps):
        end = (t + 1) % episode == 0
        replay.add_step(rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 5), rng.normal(), frame(), False, end, pose=pose)
        if end:
            replay.add_first(frame(), pose=pose)
    return replay


def time_interleaved(configs: dict, replay: ReplayBuffer, updates: int, batch: int,
                     profile: bool = False) -> dict[str, tuple[float, float, dict[str, float]]]:
    """For each config: median seconds per agent.update, the sampling share, and the profiled seconds of
    one update by kind (conv, linear, other); updates interleaved (A, B, A, B, ...) on the same batches,
    so that load swings on a shared machine hit every config alike."""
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
    kinds = {}
    for name, agent in agents.items():
        with torch.profiler.profile() as prof:
            agent.update(replay.sample(batch))
        events = prof.key_averages()
        if profile:
            print(name, events.table(sort_by="self_cpu_time_total", row_limit=15))
        total = sum(e.self_cpu_time_total for e in events) / 1e6
        conv = sum(e.self_cpu_time_total for e in events if any(k in e.key for k in CONV_OPS)) / 1e6
        linear = sum(e.self_cpu_time_total for e in events if e.key in LINEAR_OPS) / 1e6
        kinds[name] = {"conv": conv, "linear": linear, "other": total - conv - linear}
    per_sample = sampling / updates
    return {name: (float(np.median(t)), per_sample / (per_sample + float(np.median(t))), kinds[name])
            for name, t in times.items()}


def layout_comparison(replay: ReplayBuffer, batch: int, repeats: int = 5) -> tuple[float, float]:
    """Seconds of the agent's window gather + random shift (channel-first store: one gather of whole
    frames, then the shift into channels_last) vs the same windows from a channel-last store, where a
    pixel's 3B stacked channels are two strided axes (B, 3). Both outputs are checked equal."""
    cfg = AgentConfig()
    b = replay.sample(batch)
    slots = np.stack([b.obs_slots, b.next_slots])                           # (2, N, B): o_t and o_{t+n'}
    hwc_store = np.ascontiguousarray(replay.frames.transpose(0, 2, 3, 1))   # what an HWC replay would hold

    def chw(generator):
        frames = torch.as_tensor(b.gather_frames(slots))                    # (2, N, B, 3, H, W)
        return random_shift(frames.flatten(2, 3), cfg.shift_pad, generator, shared=False)

    def hwc(generator):
        frames = torch.as_tensor(hwc_store[slots])                          # (2, N, B, H, W, 3)
        k, n, _, h, w, _ = frames.shape
        offsets = torch.randint(-cfg.shift_pad, cfg.shift_pad + 1, (k, n, 2), generator=generator)
        rows = (torch.arange(h) + offsets[..., :1]).clamp_(0, h - 1)
        cols = (torch.arange(w) + offsets[..., 1:]).clamp_(0, w - 1)
        knhwbc = frames.permute(0, 1, 3, 4, 2, 5)
        out = knhwbc[torch.arange(k)[:, None, None, None], torch.arange(n)[None, :, None, None],
                     rows[:, :, :, None], cols[:, :, None, :]]                # (2, N, H, W, B, 3)
        return out.flatten(-2).permute(0, 1, 4, 2, 3)

    if not torch.equal(chw(torch.Generator().manual_seed(0)), hwc(torch.Generator().manual_seed(0))):
        raise AssertionError("the two layouts gave different windows")
    best = {}
    for name, fn in (("chw", chw), ("hwc", hwc)):
        runs = []
        for r in range(repeats):
            t0 = time.perf_counter()
            fn(torch.Generator().manual_seed(r))
            runs.append(time.perf_counter() - t0)
        best[name] = min(runs)
    return best["chw"], best["hwc"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--updates", type=int, default=10)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--profile", action="store_true", help="print a torch profile of one update of each path")
    args = p.parse_args()
    import sugarl_ros.core.agent as agent_module

    native = agent_module.native_bf16(torch.device("cpu"))
    how = 'natively (AMX or AVX512-BF16)' if native else 'only emulated (no AMX, no AVX512-BF16): agents run fp32 here unless forced'
    print(f"this CPU computes bfloat16 {how}")
    agent_module.native_bf16 = lambda device: True   # measure bf16 also where it is emulated
    replay = filled_replay(AgentConfig())
    pair = lambda inverse: {bf16: AgentConfig(bf16=bf16, channels_last=True, inverse_input=inverse)  # noqa: E731
                            for bf16 in (False, True)}
    # first, while the process still has glibc's default allocator (retaining cannot be undone)
    default = time_interleaved(pair("own_encoder"), replay, args.updates, args.batch)
    if not retain_freed_memory():
        print("(not glibc: retain_freed_memory has no effect here)")
    rows = {}
    for inverse in ("own_encoder", "shared_features"):   # fp32 and bf16 interleaved, one pair at a time
        rows.update({(inverse, bf16): v for bf16, v in
                     time_interleaved(pair(inverse), replay, args.updates, args.batch, args.profile).items()})
    chw, hwc = layout_comparison(replay, args.batch)

    print(f"\nSUGARL-DrQ update, batch {args.batch}, 3x84x84 stack, {torch.get_num_threads()} threads, "
          f"{args.updates} updates each, interleaved; median (channels_last), freed memory retained")
    for (inverse, bf16), (seconds, share, _) in rows.items():
        print(f"  {inverse:15s} {'bf16' if bf16 else 'fp32'} : {seconds:5.2f} s/update, sampling {100 * share:4.1f}% of the time")
    for inverse in ("own_encoder", "shared_features"):
        print(f"  {inverse:15s} bf16 / fp32 speed-up : {rows[inverse, False][0] / rows[inverse, True][0]:.2f}x "
              "(target >= 3, aim 4)")
    print(f"  bf16 own_encoder / shared_features time : "
          f"{rows['own_encoder', True][0] / rows['shared_features', True][0]:.2f}x")
    print("\nglibc's default allocator (own_encoder) vs retained freed memory, same run:")
    for bf16 in (False, True):
        before, after = default[bf16][0], rows["own_encoder", bf16][0]
        print(f"  {'bf16' if bf16 else 'fp32'} : {before:5.2f} -> {after:5.2f} s/update ({before / after:.2f}x faster)")
    print("\nwhere one update's time goes (torch profile, seconds; conv: forward and backward convolutions, "
          "linear: the fp32 trunks and heads):")
    for inverse in ("own_encoder", "shared_features"):
        k32, k16 = rows[inverse, False][2], rows[inverse, True][2]
        for bf16, k in ((False, k32), (True, k16)):
            print(f"  {inverse:15s} {'bf16' if bf16 else 'fp32'} : conv {k['conv']:5.2f}  linear {k['linear']:5.2f}  "
                  f"other {k['other']:5.2f}")
        bound = (k32["conv"] + k32["linear"]) / (k16["conv"] + k16["linear"])
        print(f"  {inverse:15s} convolutions alone: {k32['conv'] / k16['conv']:.1f}x faster in bf16; with the fp32 "
              f"linear layers and nothing else: at most {bound:.2f}x")
    print(f"\nreplay layout, window gather + random shift of {args.batch} samples (o_t and o_t+n'): channel-first "
          f"store {1000 * chw:5.1f} ms, channel-last store {1000 * hwc:5.1f} ms ({hwc / chw:.1f}x)")


if __name__ == "__main__":
    main()

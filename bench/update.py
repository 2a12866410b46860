"""SUGARL-DrQ update speed at the paper's sizes (84x84, batch 256, frame stack 3, the own_encoder inverse
model scoring all 3 steps of each n-step window), against what this machine can compute.

Prints, side by side in one run:
- the peak: GFLOP/s of a plain 2048^3 matmul in fp32 and, where the device computes it natively, in bf16
  (best of 5); the faster is the ceiling every phase is compared with;
- the median seconds per `SugarlAgent.update` of each precision mode (`AgentConfig.bf16`, `bf16_scope`),
  updates interleaved mode by mode on the same batches so that a shared machine's load swings hit all
  alike: fp32, bf16 `convs` (the default), bf16 `all_but_outputs`, and with
  `--compile` the same modes with the networks under torch.compile (inductor); the speed-up over fp32
  and the issue's target (<= 0.25 s);
- per phase (windows: gather, PVM fuse and random shift; encoder: the shared encoder's forward; inverse:
  the inverse models' forward, backward and step; targets: target actor and critic; critic: the critic's
  forward and backward, the encoder's backward and both steps; actor): median seconds, GFLOP
  (torch.utils.flop_counter, convolutions and matmuls with their backward), achieved GFLOP/s and its
  share of the peak;
- the convolutions alone: their FLOPs over their profiled time (torch.profiler self time of the
  convolution kernels, forward and backward), against the peak (the issue aims at >= 40%);
- which oneDNN kernels ran (ONEDNN_VERBOSE=1 in a child process that does 2 updates in the given mode):
  implementation names per primitive kind, e.g. brg_conv_fwd:avx512_core_amx (AMX tiles),
  ...avx512_core_bf16 (AVX512-BF16 dot products) or ...avx512_core (fp32 FMA);
- glibc's default allocator vs retained freed memory (the trainer's `retain_memory`), default mode;
- the replay layout: the one gather from the channel-first store into shifted channels_last windows
  (what the agent does) vs the same from a channel-last (HWC) store.

    .venv/bin/python bench/update.py [--updates 10] [--batch 256] [--compile] [--profile] [--quick]

Precision modes this device cannot compute at all (bf16 on an AVX2-only CPU) are skipped, and said;
SUGARL_NO_BF16=1 makes any machine behave so.
"""
from __future__ import annotations

import argparse
import collections
import os
import subprocess
import sys
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

import sugarl_ros.core.agents.drq as agent_module
import sugarl_ros.core.agents.networks as networks
from sugarl_ros.core.agents.drq import SugarlAgent, random_shift
from sugarl_ros.core.config import PRECISIONS, AgentConfig
from sugarl_ros.core.memory import retain_freed_memory
from sugarl_ros.core.replay import ReplayBuffer

import measure   # bench/measure.py: this script's folder is on sys.path

CONV_OPS = ("conv",)              # mkldnn_convolution, convolution_backward, mkldnn::_convolution_pointwise
MODES = PRECISIONS
BEFORE = "bf16 convs"             # the default before the all_but_outputs scope existed
TARGET_SECONDS = 0.25
# SugarlAgent methods timed as phases, outermost first; a phase's own time excludes the phases it calls
PHASES = {"windows": "training_windows", "encoder": "encode", "inverse": "update_inverse", "targets": "targets",
          "critic": "update_critic", "actor": "update_actor"}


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


DEVICE = torch.device("cpu")      # --device


def sync() -> None:
    measure.sync(DEVICE)


def matmul_peak(dtype: torch.dtype) -> float:
    return measure.matmul_peak(dtype, DEVICE)


def _seconds(fn) -> float:
    return measure.seconds(fn, DEVICE)


def build(mode: dict, compiled: bool = False) -> SugarlAgent:
    agent = SugarlAgent(7, 84, AgentConfig(channels_last=True, **mode), device=str(DEVICE))
    if compiled:   # the networks under inductor; the update's Python (sampling, targets, losses' glue) stays eager
        agent.encoder.compile()
        agent.actor.compile()
        for critic in (agent.critic, agent.critic_target):
            critic.heads = torch.compile(critic.heads)
        for model in agent.inverse.models:
            model.pairs = torch.compile(model.pairs)
    return agent


def PhaseTimer(agent: SugarlAgent, counter: FlopCounterMode | None = None) -> measure.PhaseTimer:   # noqa: N802
    return measure.PhaseTimer(agent, PHASES, counter, DEVICE)


def interleaved(agents: dict[str, SugarlAgent], replay: ReplayBuffer, updates: int, batch: int) -> dict[str, list[float]]:
    """Seconds per update of each agent, updates interleaved (A, B, C, A, B, C, ...) on the same batches."""
    for agent in agents.values():
        agent.update(replay.sample(batch))   # warm-up (and compilation)
    times = {name: [] for name in agents}
    for _ in range(updates):
        b = replay.sample(batch)
        for name, agent in agents.items():
            times[name].append(_seconds(lambda: agent.update(b)))   # noqa: B023
    return times


def count_flops(mode: dict, replay: ReplayBuffer, batch: int) -> tuple[dict[str, float], float]:
    """GFLOP of one update per phase, and of its convolutions (forward and backward). The fused no-grad
    conv+ReLU kernel is not one FlopCounterMode knows, so this pass runs those convolutions unfused."""
    fused, networks._FUSED_CONV_RELU = networks._FUSED_CONV_RELU, None
    try:
        agent = build(mode)
        agent.update(replay.sample(batch))
        with FlopCounterMode(display=False) as counter:
            timer = PhaseTimer(agent, counter)
            agent.update(replay.sample(batch))
    finally:
        networks._FUSED_CONV_RELU = fused
    conv = sum(v for op, v in counter.get_flop_counts()["Global"].items() if "convolution" in str(op))
    return {phase: timer.flops[phase] / 1e9 for phase in PHASES}, conv / 1e9


def conv_seconds(agent: SugarlAgent, replay: ReplayBuffer, batch: int, show: bool) -> float:
    """Profiled self time of the convolution kernels in one update (on CUDA: their device time)."""
    cuda = DEVICE.type == "cuda"
    activities = [torch.profiler.ProfilerActivity.CPU] + ([torch.profiler.ProfilerActivity.CUDA] if cuda else [])
    with torch.profiler.profile(activities=activities) as prof:
        agent.update(replay.sample(batch))
        sync()
    events = prof.key_averages()
    key = "self_device_time_total" if cuda else "self_cpu_time_total"
    if show:
        print(events.table(sort_by=key, row_limit=15))
    return sum(getattr(e, key) for e in events if any(k in e.key.lower() for k in CONV_OPS)) / 1e6


def onednn_kernels(mode: str, batch: int = 256) -> dict[str, collections.Counter]:
    """Implementation names oneDNN reports (ONEDNN_VERBOSE=1) per primitive kind over 2 updates."""
    code = ("import sys; sys.path.insert(0, 'bench'); import update; update.agent_module.native_bf16 = lambda d: True; "
            f"r = update.filled_replay(update.AgentConfig(), steps=600); a = update.build(update.PRECISIONS[{mode!r}]); "
            f"[a.update(r.sample({batch})) for _ in range(2)]")
    env = dict(os.environ, ONEDNN_VERBOSE="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__)))).stdout
    kinds: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for line in out.splitlines():   # onednn_verbose,v1,primitive,exec,cpu,convolution,brg_conv_fwd:avx512_core_bf16,...
        fields = line.split(",")
        if len(fields) > 6 and fields[0] == "onednn_verbose" and "exec" in fields[1:4]:
            at = fields.index("exec")
            kind, impl = fields[at + 2], fields[at + 3]
            kinds[kind][impl] += 1
    return kinds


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
        best[name] = min(_seconds(lambda: fn(torch.Generator().manual_seed(r))) for r in range(repeats))  # noqa: B023
    return best["chw"], best["hwc"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--updates", type=int, default=10)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--compile", action="store_true", help="also each mode with its networks under torch.compile")
    p.add_argument("--profile", action="store_true", help="print a torch profile of one update of each mode")
    p.add_argument("--device", default="cpu", help="cpu | cuda (bench/gpu.sh)")
    p.add_argument("--quick", action="store_true", help="every part once, at batch 16 on a short replay (a smoke run)")
    args = p.parse_args()
    if args.quick:
        args.updates, args.batch = 1, 16
    global DEVICE
    DEVICE = torch.device(args.device)
    cpu = getattr(torch, "cpu", None)
    amx, avx512bf16 = (bool(getattr(cpu, f, lambda: False)()) for f in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"))
    native = agent_module.native_bf16(DEVICE)
    where = torch.cuda.get_device_name() if DEVICE.type == "cuda" else \
        f"this CPU: AMX tiles {'yes' if amx else 'no'}, AVX512-BF16 {'yes' if avx512bf16 else 'no'}"
    unsupported = networks.bf16_unsupported(DEVICE)
    bf16 = "native" if native else "not computable at all" if unsupported else \
        "emulated (the agents would run fp32 here; forced on to measure)"
    print(f"{where}; bf16 {bf16}; {torch.get_num_threads()} CPU threads")
    global MODES
    skipped = {name: unsupported for name, mode in PRECISIONS.items() if mode["bf16"] and unsupported}
    MODES = {name: mode for name, mode in PRECISIONS.items() if name not in skipped}
    for name, reason in skipped.items():
        print(f"skipped {name}: this device cannot compute bf16 convolutions ({reason})")
    agent_module.native_bf16 = lambda device: True   # measure bf16 also where it is emulated
    replay = filled_replay(AgentConfig(), steps=300 if args.quick else 2000)

    # first, while the process still has glibc's default allocator (retaining cannot be undone)
    default_mode = AgentConfig().bf16_scope
    default_name = next((n for n, m in MODES.items() if m.get("bf16_scope") == default_mode), "fp32")
    on_cpu = DEVICE.type == "cpu"
    glibc = interleaved({default_name: build(MODES[default_name])}, replay, max(3, args.updates // 2), args.batch) \
        if on_cpu else None
    if on_cpu and not retain_freed_memory():
        print("(not glibc: retain_freed_memory has no effect here)")
    # the ceiling is the fastest precision the device computes natively: an emulated bf16 matmul (AVX2) is
    # no ceiling, and 5 of them at 2048^3 take minutes there
    peak = {"fp32": matmul_peak(torch.float32), **({"bf16": matmul_peak(torch.bfloat16)} if native else {})}
    ceiling = max(peak, key=peak.get)
    names = list(MODES) + ([f"{n} compiled" for n in MODES] if args.compile else [])
    agents = {}
    for name in names:
        t0 = time.perf_counter()
        agents[name] = build(MODES[name.removesuffix(" compiled")], compiled=name.endswith("compiled"))
        if name.endswith("compiled"):
            agents[name].update(replay.sample(args.batch))
            print(f"  {name}: first update (compilation) {time.perf_counter() - t0:.0f} s")
    times = interleaved(agents, replay, args.updates, args.batch)
    timers = {name: PhaseTimer(agent) for name, agent in agents.items()}
    interleaved(agents, replay, args.updates, args.batch)
    flops = {name: count_flops(MODES[name], replay, args.batch) for name in MODES}
    convs = {name: conv_seconds(agents[name], replay, args.batch, args.profile) for name in MODES}
    kernels = {name: onednn_kernels(name, args.batch) for name in ("fp32", "bf16 all_but_outputs") if name in MODES} \
        if on_cpu else {}
    chw, hwc = layout_comparison(replay, args.batch)

    print("\npeak (2048^3 matmul, best of 5): " + ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in peak.items())
          + ("" if native else " (bf16 not measured: not native here)"))
    print(f"\nSUGARL-DrQ update, batch {args.batch}, 3x84x84 stack, own_encoder inverse model; {args.updates} "
          "updates per mode, interleaved; median, freed memory retained")
    before = float(np.median(times[BEFORE])) if BEFORE in times else None
    for name in names:
        s = float(np.median(times[name]))
        versus = f"  {before / s:4.2f}x {BEFORE}" if before else ""
        print(f"  {name:28s}: {s:5.3f} s/update  {float(np.median(times['fp32'])) / s:4.2f}x fp32{versus}  "
              f"{'meets' if s <= TARGET_SECONDS else 'misses'} the {TARGET_SECONDS} s target")
    print(f"\nper phase (own seconds, median of the updates; GFLOP of one update; achieved GFLOP/s; share of the {ceiling} peak)")
    print(f"  {'phase':9s}" + "".join(f"{name:>34s}" for name in MODES))
    for phase in PHASES:
        cells = []
        for name in MODES:
            s, g = float(np.median(timers[name].seconds[phase])), flops[name][0][phase]
            cells.append(f"{s:6.3f} s {g:6.2f} GF {g / s:6.0f} GF/s {100 * g / s / peak[ceiling]:3.0f}%")
        print(f"  {phase:9s}" + "".join(f"{c:>34s}" for c in cells))
    total = {name: sum(flops[name][0].values()) for name in MODES}
    print(f"  {'total':9s}" + "".join(f"{f'{total[n]:6.2f} GF, {total[n] / float(np.median(times[n])):4.0f} GF/s overall':>34s}"
                                       for n in MODES))
    print("\nthe convolutions (forward and backward, profiled self time of one update):")
    for name in MODES:
        g = flops[name][1]
        print(f"  {name:22s}: {g:6.2f} GFLOP in {convs[name]:5.3f} s = {g / convs[name]:5.0f} GFLOP/s, "
              f"{100 * g / convs[name] / peak[ceiling]:3.0f}% of the {ceiling} peak (aim >= 40%)")
    print("\noneDNN kernels that ran (ONEDNN_VERBOSE=1, 2 updates; executions per implementation):" if kernels else "")
    for name, kinds in kernels.items():
        for kind, impls in sorted(kinds.items()):
            print(f"  {name:22s} {kind:14s} " + ", ".join(f"{impl} x{n}" for impl, n in impls.most_common()))
    if glibc:
        after, g = float(np.median(times[default_name])), float(np.median(glibc[default_name]))
        print(f"\nglibc's default allocator vs retained freed memory ({default_name}): {g:5.3f} -> {after:5.3f} s/update "
              f"({g / after:.2f}x faster)")
    print(f"\nreplay layout, window gather + random shift of {args.batch} samples (o_t and o_t+n'): channel-first "
          f"store {1000 * chw:5.1f} ms, channel-last store {1000 * hwc:5.1f} ms ({hwc / chw:.1f}x)")


if __name__ == "__main__":
    main()

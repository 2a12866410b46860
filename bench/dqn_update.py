"""SUGARL-DQN speed at the paper's Atari sizes (84x84 grey canvases, a PVM stack of 4, batch 32, 18 game
actions, 16 cells), measured side by side in one run so that the machine's load swings hit every
variant alike (updates interleaved variant by variant on the same batches).

Prints:
- the median seconds of one `SugarlDqnAgent.update` (two held-out inverse models, Q, its target) per
  variant, and its ratio to the default (bf16 convolutions, fused Adam): fp32, bf16 convolutions with
  the for-each Adam (the loop of element-wise kernels fused Adam replaces), bf16 convolutions without
  r_sugarl (the no_sugarl baseline: Q alone), and the paper profile (fp32, one inverse model scoring its
  own samples from its training forward, 4-channel canvases);
- acting: median ms of one greedy `act` on a PVM observation (what the policy node does each step);
- the env: agent steps/s of `ActiveAtariEnv` (frame skip 4, max of two screens, resize, crop) on random
  actions;
- what a run costs: the paper's 1M agent steps are 250k updates, so hours = 250k x update + 1M x
  (act + env step), on this machine with these threads;
- against what the machine can compute: the CPU; the peak GFLOP/s of a 2048^3 matmul with 1 and 2 threads
  in fp32 and, where native, bf16 (the faster native one is the ceiling); one update's GFLOP
  (torch.utils.flop_counter: convolutions and matmuls with their backward) per phase (inputs: gather and
  PVM fuse; inverse: both inverse models' forward, backward and step; target: the target network; q: Q's
  forward, backward and step; other: the rest of `update`, the target copy among it), each phase's median
  own seconds, its GFLOP/s and share of the ceiling; the update's network passes alone (the same modules
  at the same batch sizes, nothing around them: the kernels' own bound, as GFLOP/s and share of the
  ceiling); and the bound the ceiling sets: 250k updates at the peak.

    .venv/bin/python bench/dqn_update.py [--updates 20] [--threads 1]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np
import torch

from torch.utils.flop_counter import FlopCounterMode

import measure   # bench/measure.py: this script's folder is on sys.path
from sim_bridge.atari_env import ActiveAtariEnv, AtariConfig
from sugarl_ros.core.agents.dqn import SugarlDqnAgent
from sugarl_ros.core.backends.atari import profile
from sugarl_ros.core.agents.networks import native_bf16
from sugarl_ros.core.config import DqnConfig

# SugarlDqnAgent methods timed as phases (a phase's own time excludes the phases it calls)
PHASES = {"inputs": "inputs", "inverse": "update_inverse", "target": "target", "q": "update_q"}
UPDATES_1M = 250_000   # the paper's 1M agent steps at one update per 4


def filled(agent: SugarlDqnAgent, steps: int = 3000, episode: int = 500, seed: int = 0):
    """The agent's replay filled with random canvases (of the agent's channels), game actions and cells."""
    rng = np.random.default_rng(seed)
    replay = agent.replay(seed=seed)
    frame = lambda: rng.integers(0, 256, (84, 84, agent.channels), dtype=np.uint8)  # noqa: E731
    replay.add_first(frame())
    for t in range(steps):
        end = (t + 1) % episode == 0
        replay.add_step(np.array([rng.integers(agent.motor)], np.float32), np.array([rng.integers(agent.sensory)], np.float32),
                        float(rng.integers(-1, 2)), frame(), False, end)
        if end:
            replay.add_first(frame())
    return replay


def variants() -> dict[str, tuple[DqnConfig, bool, int]]:
    """name -> (config, fused Adam, canvas channels). The paper profile: fp32, one in-sample inverse model,
    and canvases of the last 4 frames (4 channels) max-fused over 3 steps."""
    base = DqnConfig(learning_starts=0)
    atari, dqn = profile("paper")
    paper = dataclasses.replace(base, **dqn)
    return {"default (bf16 convs, fused Adam)": (base, True, 1), "fp32": (dataclasses.replace(base, bf16=False), True, 1),
            "bf16 convs, for-each Adam": (base, False, 1),
            "bf16, no r_sugarl (Q alone)": (dataclasses.replace(base, sugarl=False), True, 1),
            "paper profile (fp32, one inverse model)": (paper, True, atari["frame_history"])}


def build(cfg: DqnConfig, fused: bool, channels: int = 1) -> SugarlDqnAgent:
    agent = SugarlDqnAgent(18, AtariConfig().grid, channels, cfg, "boxing", "cpu", seed=0)
    agent.step = 10_000   # past learning_starts: every update trains Q too
    if not fused:
        agent.q_opt = torch.optim.Adam(agent.q.parameters(), lr=cfg.lr, foreach=True)
        agent.inverse_opt = torch.optim.Adam(agent.inverse.parameters(), lr=cfg.lr, foreach=True)
    return agent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=20, help="timed updates per variant (after 3 warm-up ones)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: one run per core, as sugarl-atari)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    agents = {name: build(cfg, fused, channels) for name, (cfg, fused, channels) in variants().items()}
    replays = {agent.channels: filled(agent) for agent in agents.values()}   # one replay per canvas shape
    replay = replays[1]
    seconds = {name: [] for name in agents}
    for i in range(args.updates + 3):
        batches = {channels: r.sample() for channels, r in replays.items()}
        for name, agent in agents.items():
            t0 = time.perf_counter()
            agent.update(batches[agent.channels])
            if i >= 3:
                seconds[name].append(time.perf_counter() - t0)
    default = statistics.median(seconds[next(iter(agents))])
    print(f"SUGARL-DQN update, batch 32, 84x84, stack of 4, {args.threads} thread(s), median of {args.updates}:")
    for name, times in seconds.items():
        median = statistics.median(times)
        print(f"  {name:34s} {median * 1000:7.1f} ms   x{median / default:.2f} of the default")

    agent = next(iter(agents.values()))
    obs = np.random.default_rng(1).integers(0, 256, (4, 84, 84), dtype=np.uint8)
    acts = []
    for i in range(60):
        t0 = time.perf_counter()
        agent.act(obs, explore=False)
        acts.append(time.perf_counter() - t0)
    act = statistics.median(acts[10:])

    env = ActiveAtariEnv(AtariConfig(game="boxing"), seed=0)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    t0, steps = time.perf_counter(), 2000
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step({"motor": int(rng.integers(18)), "sensory": int(rng.integers(16))})
        if terminated or truncated:
            env.reset()
    env_step = (time.perf_counter() - t0) / steps
    print(f"act (greedy, batch 1): {act * 1000:.2f} ms; env: {1 / env_step:.0f} agent steps/s ({env_step * 1000:.2f} ms)")
    hours = (UPDATES_1M * default + 1_000_000 * (act + env_step)) / 3600
    print(f"the paper's 1M agent steps (250k updates) here: {hours:.1f} h a run "
          f"({UPDATES_1M * default / 3600:.1f} h of updates, {1_000_000 * (act + env_step) / 3600:.1f} h acting and stepping)")
    against_the_peak(agents[next(iter(agents))], replay, args)


def against_the_peak(agent: SugarlDqnAgent, replay, args) -> None:
    """The default variant's update per phase against the peak this CPU computes natively."""
    device = torch.device("cpu")
    native = native_bf16(device)
    peak = {}
    for threads in sorted({1, 2, args.threads}):
        torch.set_num_threads(threads)
        for name, dtype in (("fp32", torch.float32),) + ((("bf16", torch.bfloat16),) if native else ()):
            peak[(name, threads)] = measure.matmul_peak(dtype, device)
    torch.set_num_threads(args.threads)
    ceiling = max((k for k in peak if k[1] == args.threads), key=peak.get)
    counter_agent = build(dataclasses.replace(agent.cfg, bf16=False), True)
    counter_agent.update(replay.sample())
    with FlopCounterMode(display=False) as counter:
        flops_timer = measure.PhaseTimer(counter_agent, PHASES, counter)
        counter_agent.update(replay.sample())
    total_flops = counter.get_total_flops() / 1e9
    timer = measure.PhaseTimer(agent, PHASES)
    totals = []
    for _ in range(args.updates):
        batch = replay.sample()
        totals.append(measure.seconds(lambda: agent.update(batch)))   # noqa: B023
    print(f"\n{measure.cpu_name()}; bf16 {'native' if native else 'not native (the agent runs fp32)'}")
    print("peak (2048^3 matmul, best of 5): " + ", ".join(f"{n} {t} thread{'s' if t > 1 else ''} {v:.0f} GFLOP/s"
                                                           for (n, t), v in peak.items()))
    print(f"one update: {total_flops:.2f} GFLOP; per phase, {args.threads} thread(s), median own seconds, against the "
          f"{ceiling[0]} peak at {args.threads} thread(s) ({peak[ceiling]:.0f} GFLOP/s):")
    own = {phase: statistics.median(timer.seconds[phase]) for phase in PHASES}
    own["other"] = max(0.0, statistics.median(totals) - sum(own.values()))
    gflop = {phase: flops_timer.flops[phase] / 1e9 for phase in PHASES}
    gflop["other"] = max(0.0, total_flops - sum(gflop.values()))
    for phase, sec in own.items():
        rate = gflop[phase] / sec if sec > 0 else 0.0
        print(f"  {phase:8s} {sec * 1000:7.1f} ms {gflop[phase]:6.2f} GFLOP {rate:6.1f} GFLOP/s {100 * rate / peak[ceiling]:4.0f}%")
    update = statistics.median(totals)
    print(f"  {'update':8s} {update * 1000:7.1f} ms {total_flops:6.2f} GFLOP {total_flops / update:6.1f} GFLOP/s "
          f"{100 * total_flops / update / peak[ceiling]:4.0f}% of the peak")
    bound = kernel_bound(agent, replay, args.updates)
    print(f"  {'layers alone':8s} {bound * 1000:7.1f} ms {total_flops:6.2f} GFLOP {total_flops / bound:6.1f} GFLOP/s "
          f"{100 * total_flops / bound / peak[ceiling]:4.0f}% of the peak: the update's network passes with nothing "
          f"around them, the most an update of these layers reaches with torch's kernels (250k: {UPDATES_1M * bound / 3600:.2f} h)")
    for (name, threads), value in peak.items():
        print(f"bound: 250k updates at the {name} peak on {threads} thread{'s' if threads > 1 else ''} take at least "
              f"{UPDATES_1M * total_flops / value / 3600:.2f} h (measured here: {UPDATES_1M * update / 3600:.2f} h at "
              f"{args.threads} thread(s))")


def network_passes(agent: SugarlDqnAgent, batch):
    """The update's network work alone, on the agent's own modules at the update's batch sizes: each
    inverse model's forward and backward on half the batch and its forward on the other half, Q's forward
    and backward on the batch, the target network's forward. No optimiser step, indexing, rewards or
    Python around them."""
    obs, next_obs, _, _ = agent.inputs(batch)
    inputs = agent.inverse[0].inputs(obs, next_obs)
    half, n = len(obs) // 2, len(obs)
    shares = ((slice(0, half), slice(half, n)), (slice(half, n), slice(0, half)))

    def passes() -> None:
        for model, (mine, scored) in zip(agent.inverse, shares):
            model.classify(inputs[mine]).sum().backward()
            with torch.no_grad():
                model.classify(inputs[scored])
        q_motor, q_sensory = agent.q(obs)
        (q_motor.sum() + q_sensory.sum()).backward()
        with torch.no_grad():
            agent.q_target(next_obs)
    return passes


def kernel_bound(agent: SugarlDqnAgent, replay, updates: int) -> float:
    """Median seconds of `network_passes`: an update of these layers can be no faster with torch's kernels."""
    passes = network_passes(agent, replay.sample())
    for _ in range(3):
        passes()
    return statistics.median(measure.seconds(passes) for _ in range(updates))


if __name__ == "__main__":
    main()

"""Does the inverse model learn inverse dynamics from what the camera sees? Its error on episodes it
never trained on, against the blind guess, over updates and data size, side by side in one run.

1. Record (through the graph): `sugarl-launch configs/look.yaml --only actors` with the camera held at
   sideview (sensory_policy fixed, start yaw 0), or with `--warmup` as look.yaml's warm-up collects
   (its start views and sweeping camera): the diagnostic random motor actions, in lockstep, into
   bags. `--bags DIR` reuses a recording.
2. Split by episode: the last `--heldout` episodes are never trained on.
3. Train the project's inverse models alone, through `SugarlAgent.update_inverse` (the trainer's code
   path: the same pairs, shared random shift, loss and optimiser), for each variant and data size.
   Every `--eval-every` updates: the mean squared error per motor dimension on the held-out episodes,
   and the blind guess's (the training data's mean action, which sees no image).
4. Print the table and the time each run needed to reach half the blind guess's error; write
   `curves.png` and `results.json` under `--out`.

    .venv/bin/python bench/inverse_learnability.py [--episodes 40] [--heldout 8] [--updates 1200]
    .venv/bin/python bench/inverse_learnability.py --warmup --episodes 35 --heldout 10 --updates 800 \
        --variants default pair      # look.yaml's warm-up data: the difference against the frame pair
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from sugarl_ros.core.agents.drq import SugarlAgent
from sugarl_ros.core.bags import finished_bags
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.ingest import read_episodes
from sugarl_ros.core.memory import retain_freed_memory
from sugarl_ros.core.replay import ReplayBuffer
from sugarl_ros.ros.graph import ros_domain
from sugarl_ros.tools.experiment import launch_until_done

ROOT = Path(__file__).resolve().parents[1]
LOOK = ROOT / "configs" / "look.yaml"
# The variants measured side by side: AgentConfig fields over the look.yaml agent (the product default first).
VARIANTS = {
    "default": {},
    "paper_lr": {"inverse_lr": 1e-4},
    "flatten_readout": {"inverse_readout": "flatten"},
    "pair": {"inverse_frames": "pair"},   # the frame pair itself (the paper's; look.yaml reads the difference)
}
SIZES = (0.5,)               # fractions of the training episodes, for the first variant run (1.0 is its main run)


def look_agent_config() -> AgentConfig:
    """The agent block of configs/look.yaml (the trainer's parameters, shared and its own, that are
    AgentConfig fields)."""
    from sugarl_ros.core.launch_config import load, parameters_of

    trainer = parameters_of(load(str(LOOK), [])[1], "trainer")
    fields = {f.name for f in dataclasses.fields(AgentConfig)}
    # only step t is scored (sugarl_nstep once): the bench needs no reward for the rest of a window
    return AgentConfig(**{**{k: v for k, v in trainer.items() if k in fields}, "sugarl_nstep": "once"})


def record(out: Path, episodes: int, seed: int, warmup: bool = False) -> Path:
    """Random-motor episodes, through sugarl-launch, into bags: from a camera held at sideview, or with
    `warmup` as look.yaml's warm-up collects them (its start views and warm-up camera, never learning)."""
    sets = {"runs_dir": out, "name": "recording", "seed": seed, "nodes.recorder.parameters.max_episodes": episodes,
            "nodes.policy_node.parameters.max_due_updates": -1}
    if warmup:
        sets["nodes.policy_node.parameters.learning_starts"] = 10 ** 9
    else:
        sets.update({"nodes.sim_bridge.parameters.start_yaw_deg": 0.0, "nodes.sim_bridge.parameters.start_yaw_range_deg": 0.0,
                     "nodes.policy_node.parameters.sensory_policy": "fixed"})
    log = out / "recording.log"
    with ros_domain():
        took = launch_until_done(LOOK, sets, log, timeout=3600, only="actors")
    bags = out / "recording" / "bags"
    print(f"recorded {episodes} episodes into {bags} in {took:.0f} s (log: {log})")
    return bags


def load(bags: Path, cfg: AgentConfig, heldout: int) -> tuple[list, list, int, np.ndarray | None]:
    """The recorded episodes, split into training and held-out ones (by order), the image size and K."""
    read = [read_episodes(b) for d in sorted(bags.iterdir()) for b in finished_bags(d)]
    episodes = [e for r in read for e in r.episodes if len(e) > cfg.n_step + 1]
    if len(episodes) <= heldout:
        raise SystemExit(f"{bags}: {len(episodes)} episodes, need more than --heldout {heldout}")
    k = next((r.intrinsics for r in read if r.intrinsics is not None), None)
    return episodes[:-heldout], episodes[-heldout:], episodes[0][0].rgb.shape[0], k


def replay_of(episodes: list, cfg: AgentConfig, size: int) -> ReplayBuffer:
    replay = ReplayBuffer.for_agent(dataclasses.replace(cfg, replay_size=sum(len(e) for e in episodes) + 10), (size, size),
                                    len(episodes[0][1].motor), seed=0)
    for k, episode in enumerate(episodes):
        replay.add_first(episode[0].rgb, pose=episode[0].pose, key=k)
        for obs in episode[1:]:
            replay.add_step(obs.motor, obs.sensory, obs.reward, obs.rgb, obs.terminated, obs.truncated, pose=obs.pose)
    return replay


def train(cfg: AgentConfig, train_eps: list, test: ReplayBuffer, size: int, updates: int, eval_every: int, seed: int,
          k: np.ndarray | None = None) -> dict:
    """One inverse-model run: held-out and blind errors every eval_every updates, with wall times."""
    torch.manual_seed(seed)
    agent = SugarlAgent(len(train_eps[0][1].motor), size, cfg, intrinsics=k, seed=seed)
    replay = replay_of(train_eps, cfg, size)
    valid = test.valid_indices()
    batches = [test.gather(valid[i:i + 256]) for i in range(0, len(valid), 256)]
    mean = torch.as_tensor(replay.motor[replay.valid_indices()].mean(0))
    targets = torch.cat([torch.as_tensor(b.motor) for b in batches])
    blind = float(((targets - mean) ** 2).mean())
    curve, train_s = [], 0.0
    for update in range(1, updates + 1):
        start = time.perf_counter()
        _, metrics = agent.update_inverse(replay.sample(), None, None)
        train_s += time.perf_counter() - start
        if update % eval_every == 0 or update == updates:
            with torch.no_grad():
                errors = torch.cat([agent.intrinsic_rewards(b, None, None)[2] for b in batches])
            curve.append({"update": update, "train_s": round(train_s, 1), "train_error": metrics["inverse_loss"],
                          "heldout_error": float(errors.mean()), "ratio": float(errors.mean()) / blind})
            print(f"    update {update:5d} ({train_s:5.0f} s): training {metrics['inverse_loss']:.3f}, held out "
                  f"{curve[-1]['heldout_error']:.3f} = {curve[-1]['ratio']:.2f} x the blind guess ({blind:.3f})", flush=True)
    half = next((c for c in curve if c["ratio"] <= 0.5), None)
    return {"blind_error": blind, "curve": curve, "transitions": len(replay.valid_indices()),
            "half_blind_at_s": half["train_s"] if half else None}


def plot(results: dict, path: Path) -> None:
    from sugarl_ros.core.plots import pyplot

    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, r in results.items():
        x = [c["train_s"] / 60 for c in r["curve"]]
        axes[0].plot(x, [c["ratio"] for c in r["curve"]], label=f"{name} ({r['transitions']} transitions)")
        axes[1].plot([c["update"] for c in r["curve"]], [c["train_error"] / r["blind_error"] for c in r["curve"]], label=name)
    for ax, title in zip(axes, ("held-out error / blind guess", "training error / blind guess")):
        ax.axhline(1.0, color="k", lw=0.6)
        ax.axhline(0.5, color="k", lw=0.6, ls="--")
        ax.set_title(title)
        ax.legend(fontsize=7)
    axes[0].set_xlabel("training minutes (2 cores)")
    axes[1].set_xlabel("update")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "inverse_learnability")
    p.add_argument("--bags", type=Path, help="reuse this recording (bags/<group>/...) instead of recording")
    p.add_argument("--episodes", type=int, default=40, help="episodes to record per actor group (100 agent steps each)")
    p.add_argument("--warmup", action="store_true", help="record as look.yaml's warm-up does (start views, sweeping "
                   "camera) instead of from a camera held at sideview")
    p.add_argument("--heldout", type=int, default=8, help="episodes never trained on")
    p.add_argument("--updates", type=int, default=1200)
    p.add_argument("--eval-every", type=int, default=100)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    torch.set_num_threads(os.cpu_count() or 1)
    retain_freed_memory()   # as the trainer does
    base = look_agent_config()
    bags = args.bags or record(args.out, args.episodes, args.seed, args.warmup)
    train_eps, test_eps, size, k = load(bags, base, args.heldout)
    test = replay_of(test_eps, base, size)
    print(f"{len(train_eps)} training episodes, {len(test_eps)} held out ({len(test.valid_indices())} transitions), "
          f"{size}x{size}")
    runs = [(name, VARIANTS[name], 1.0) for name in args.variants]
    first = args.variants[0]
    runs += [(f"{first}, {int(100 * f)}% of the data", VARIANTS[first], f) for f in SIZES]
    results = {}
    for name, overrides, fraction in runs:
        print(f"  {name}:")
        subset = train_eps[: max(1, int(round(fraction * len(train_eps))))]
        results[name] = train(dataclasses.replace(base, **overrides), subset, test, size, args.updates, args.eval_every,
                              args.seed, k)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps({"bags": str(bags), "results": results}, indent=1))
    plot(results, args.out / "curves.png")
    print(f"\nheld-out error / blind guess after {args.updates} updates (goal: <= 0.5 within 10 min of training):")
    for name, r in results.items():
        last = r["curve"][-1]
        reached = f"reached 0.5x after {r['half_blind_at_s'] / 60:.1f} min" if r["half_blind_at_s"] is not None else "never reached 0.5x"
        print(f"  {name:28s} {last['ratio']:.2f}  ({r['transitions']} transitions, {last['train_s'] / 60:.1f} min; {reached})")
    print(f"wrote {args.out / 'results.json'} and {args.out / 'curves.png'}")


if __name__ == "__main__":
    main()

"""Can SUGARL-DQN's inverse model read the game action from what the Atari crop shows? Its p(a | o, o') on
transitions it never trained on, against chance, for the views and inputs that `sugarl-atari`'s look method
could learn from, side by side in one run.

The 2D learning-to-look diagnostic (`sugarl-atari train --method look`) trains the crop by r_sugarl alone:
a view earns what the inverse model reads of the (random) game action from it. That can teach the crop to
find the player only where the model, given the player in view, reads the action better than chance. This
bench asks that question apart from the crop's learning:

1. Play random game actions (uniform over the game's actions, or `--actions movement`: those without FIRE;
   `--hold K`: each drawn action held for K steps) with the crop held on the player (`oracle`: the grid
   cell whose crop shows most of the player's box, read from RAM, chosen each step) or moved at random
   (`random`). Observations are the paper profile's (`sugarl-atari --profile paper`): the 4-frame history
   cut at the crop's position, max-fused over 3 PVM steps, on the frame-sized canvas.
2. Train one `InverseClassifier` (the agent's class, the agent's Adam) on the training seed's
   transitions for `--updates` batches of 32, the number a look run of `--steps` agent steps makes
   (one every 4 steps), and score held-out transitions (games of another seed) every `--eval-every`.
3. Print, per variant: the held-out p(a) of the taken action and the accuracy, on the steps whose new
   crop shows the player and on the others, beside chance; write results.json under `--out`.

Inputs: `pair` (o_t, o_t+1: the agent's) or `diff` (o_t+1 - o_t beside o_t+1, signed).

    .venv/bin/python bench/atari_inverse.py --game boxing --variants oracle random oracle:diff oracle:movement
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from sim_bridge.atari_env import ActiveAtariEnv
from sim_bridge.atari_objects import frame_box, object_boxes, overlap
from sim_bridge.backends.atari_runs import configs
from sugarl_ros.core.agents.dqn import InverseClassifier
from sugarl_ros.core.pvm import PVMBuffer

from measure import cpu_name   # bench/measure.py

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class Variant:
    view: str = "oracle"        # oracle (the crop on the player each step) | random (a uniform cell each step)
    inputs: str = "pair"        # pair (o_t, o_t+1) | diff (o_t+1 - o_t, o_t+1)
    actions: str = "all"        # all (the game's action set) | movement (those without FIRE)
    hold: int = 1               # steps each random action is held
    lr: float = 1e-4            # Adam learning rate (the paper's)

    @classmethod
    def parse(cls, text: str) -> "Variant":
        """'oracle', 'random:diff', 'oracle:movement:hold4:lr1e-3' (the fields in any order after the view)."""
        view, *rest = text.split(":")
        fields = {"view": view}
        for part in rest:
            if part in ("pair", "diff"):
                fields["inputs"] = part
            elif part in ("all", "movement"):
                fields["actions"] = part
            elif part.startswith("hold"):
                fields["hold"] = int(part[4:])
            elif part.startswith("lr"):
                fields["lr"] = float(part[2:])
            else:
                raise ValueError(f"variant {text!r}: unknown part {part!r}")
        if view not in ("oracle", "random"):
            raise ValueError(f"variant {text!r}: the view is oracle or random")
        return cls(**fields)

    @property
    def data_key(self) -> tuple:
        return (self.view, self.actions, self.hold)


def player_cell(env: ActiveAtariEnv) -> int:
    """The grid cell whose crop overlaps most of the player's box (RAM), its index (an absolute option)."""
    box = object_boxes(env.config.game, env.ale.getRAM())["player"]
    grid = env.grid
    if box is None:
        return int(env.rng.integers(grid.options))
    top, left, bottom, right = frame_box(box, grid)
    r, c = grid.positions[:, 0] + grid.fovea / 2, grid.positions[:, 1] + grid.fovea / 2
    centre = np.abs(r - (top + bottom) / 2) + np.abs(c - (left + right) / 2)
    return int(np.lexsort((centre, -overlap(box, grid.positions, grid)))[0])   # most overlap, then the most central


def collect(game: str, fovea: int, steps: int, seed: int, variant: Variant) -> dict:
    """`steps` transitions of random game actions through the variant's view: the PVM observations
    (T+1 per episode, uint8), the actions, each transition's (index of o_t, of o_t+1) and whether o_t+1's
    crop shows the player."""
    env_config, agent_config = configs("look", game, fovea, 0, 30_000, None, None, "paper")
    env = ActiveAtariEnv(dataclasses.replace(env_config, sensory_mode="absolute"), seed=seed)
    rng = np.random.default_rng(seed + 1)
    allowed = np.arange(len(env.actions)) if variant.actions == "all" else \
        np.array([i for i, name in enumerate(env.action_names) if "FIRE" not in name])
    pvm = PVMBuffer(agent_config.frame_stack, agent_config.pvm_mode)
    observations, motors, pairs, shown = [], [], [], []
    obs, _ = env.reset(seed=seed)
    episode, held, motor = 0, 0, 0
    pvm.add(episode, env.canvas(obs), None, np.eye(4))
    observations.append(pvm.observation())
    while len(motors) < steps:
        if held == 0:
            motor, held = int(rng.choice(allowed)), variant.hold
        held -= 1
        sensory = player_cell(env) if variant.view == "oracle" else int(rng.integers(env.grid.options))
        obs, _, terminated, truncated, info = env.step({"motor": motor, "sensory": sensory})
        pvm.add(episode, env.canvas(obs), None, np.eye(4))
        observations.append(pvm.observation())
        pairs.append((len(observations) - 2, len(observations) - 1))
        motors.append(motor)
        shown.append(bool(info["in_view"]["player"]))
        if terminated or truncated:
            episode += 1
            obs, _ = env.reset()
            pvm.add(episode, env.canvas(obs), None, np.eye(4))
            observations.append(pvm.observation())
    return {"obs": np.stack(observations), "motor": np.array(motors), "pairs": np.array(pairs),
            "shown": np.array(shown), "actions": len(env.actions), "allowed": len(allowed)}


def model_input(data: dict, index: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(o_t, o_t+1) of the transitions `index`, as the agent preps them (float in [0, 1])."""
    o = torch.from_numpy(data["obs"][data["pairs"][index, 0]]).float() / 255.0
    return o, torch.from_numpy(data["obs"][data["pairs"][index, 1]]).float() / 255.0


@torch.no_grad()
def score(model: InverseClassifier, data: dict) -> dict:
    """Held-out p(a) of the taken action and accuracy, on the steps whose crop shows the player and the others."""
    p, hit = [], []
    for start in range(0, len(data["motor"]), 256):
        index = np.arange(start, min(start + 256, len(data["motor"])))
        logits = model(*model_input(data, index))
        motor = torch.from_numpy(data["motor"][index])
        p.append(torch.softmax(logits, 1).gather(1, motor[:, None])[:, 0].numpy())
        hit.append((logits.argmax(1) == motor).numpy())
    p, hit, shown = np.concatenate(p), np.concatenate(hit), data["shown"]
    out = {"chance": 1.0 / data["allowed"], "in_view_share": float(shown.mean())}
    for name, where in (("in_view", shown), ("not_in_view", ~shown)):
        out[name] = {"p_action": float(p[where].mean()) if where.any() else None,
                     "accuracy": float(hit[where].mean()) if where.any() else None, "steps": int(where.sum())}
    return out


def train(variant: Variant, train_data: dict, held: dict, updates: int, eval_every: int, seed: int) -> dict:
    torch.manual_seed(seed)
    model = InverseClassifier(train_data["obs"].shape[1], train_data["obs"].shape[-1], train_data["actions"],
                              difference=variant.inputs == "diff")
    opt = torch.optim.Adam(model.parameters(), lr=variant.lr)
    rng = np.random.default_rng(seed)
    curve, started, losses = [], time.monotonic(), []
    for update in range(1, updates + 1):
        index = rng.integers(len(train_data["motor"]), size=32)
        loss = F.cross_entropy(model(*model_input(train_data, index)), torch.from_numpy(train_data["motor"][index]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        if update % eval_every == 0 or update == updates:
            model.eval()
            row = {"update": update, "train_loss": float(np.mean(losses[-eval_every:])), **score(model, held)}
            model.train()
            curve.append(row)
            print(f"  {update:6d} updates  loss {row['train_loss']:.3f}  held-out p(a) in view "
                  f"{row['in_view']['p_action']:.3f} (acc {row['in_view']['accuracy']:.3f}, {row['in_view']['steps']} steps)"
                  f"  not in view {row['not_in_view']['p_action'] or float('nan'):.3f}  chance {row['chance']:.3f}"
                  f"  [{time.monotonic() - started:.0f} s]", flush=True)
    return {"variant": dataclasses.asdict(variant), "curve": curve, "train_s": time.monotonic() - started,
            "train_in_view_share": float(train_data["shown"].mean())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--game", default="boxing")
    p.add_argument("--fovea", type=int, default=30)
    p.add_argument("--variants", nargs="+", default=["oracle", "random"])
    p.add_argument("--steps", type=int, default=30_000, help="training transitions (a look run's budget)")
    p.add_argument("--heldout", type=int, default=4_000, help="held-out transitions (another seed's games)")
    p.add_argument("--updates", type=int, default=None, help="batches of 32 (default: steps / 4, a look run's)")
    p.add_argument("--eval-every", type=int, default=1_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default=str(ROOT / "runs" / "bench_atari_inverse"))
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    variants = [Variant.parse(v) for v in args.variants]
    updates = args.updates or args.steps // 4
    out = Path(args.out) / args.game
    out.mkdir(parents=True, exist_ok=True)
    print(f"[atari_inverse] {args.game}, fovea {args.fovea}, paper profile's observations; {args.steps:,} training "
          f"transitions (seed {args.seed}), {args.heldout:,} held out (seed {args.seed + 100}); {updates:,} updates of 32; "
          f"CPU: {cpu_name()}, {args.threads} threads")
    data: dict = {}
    results = []
    for variant in variants:
        if variant.data_key not in data:
            started = time.monotonic()
            data[variant.data_key] = (collect(args.game, args.fovea, args.steps, args.seed, variant),
                                      collect(args.game, args.fovea, args.heldout, args.seed + 100, variant))
            print(f"collected {variant.data_key} in {time.monotonic() - started:.0f} s: the player in view on "
                  f"{data[variant.data_key][0]['shown'].mean():.2f} of training steps", flush=True)
        print(f"variant {variant}")
        results.append(train(variant, *data[variant.data_key], updates, args.eval_every, args.seed))
    print("\n| variant | in view (train) | held-out p(a), player in view | not in view | accuracy in view | chance |")
    print("|---|---|---|---|---|---|")
    for result, name in zip(results, args.variants):
        last = result["curve"][-1]
        print(f"| {name} | {result['train_in_view_share']:.2f} | {last['in_view']['p_action']:.3f} | "
              f"{last['not_in_view']['p_action'] or float('nan'):.3f} | {last['in_view']['accuracy']:.3f} | {last['chance']:.3f} |")
    (out / "results.json").write_text(json.dumps({"args": vars(args), "cpu": cpu_name(), "results": results}, indent=1))
    print(f"wrote {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

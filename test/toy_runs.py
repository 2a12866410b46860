"""One seed of each toy learning test (toy_tasks.py), as a function of the seed and the precision mode.

The tests pool a few seeds run side by side (`in_processes`, one torch thread each) and hold the pooled
value to a margin set from the spread `bench/toys.py` measures over many seeds with these same functions:
one seed's training path changes with the CPU's float kernels, so a margin one seed clears says little.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from toy_tasks import CORRIDOR, REACH, TOY, TRACK, Corridor, FovealMotion, Reach, SpriteInCell, Track, run_episodes, train

TRACK_STEPS = 3000   # at 2,100 one seed in six kept the object in view less than a random camera (AVX2)
# SUGARL-DQN on FovealMotion: a short schedule, learning from step 300, epsilon 1 -> 0.3 over 666 steps
DQN_TOY = dict(lr=5e-4, learning_starts=300, update_every=1, target_update=100, eps_steps=666, eps_end=0.3,
               replay_size=5000, frame_stack=1, beta=1.0, gamma=0.5)


def _precision(precision: dict) -> None:
    """One torch thread (the seeds run side by side); bf16 computed wherever the CPU can run it, as the
    tests' `precision` fixture does (the agent itself turns it on only where it is native)."""
    torch.set_num_threads(1)
    if precision.get("bf16"):
        import sugarl_ros.core.agents.dqn as dqn
        import sugarl_ros.core.agents.drq as drq

        drq.native_bf16 = dqn.native_bf16 = lambda device: True


def reach_run(seed: int, precision: dict) -> tuple[float, float]:
    """Reach trained 1,800 steps: the mean return of the learned motor policy and of random motor actions
    over 30 episodes of Reach(100 + seed)."""
    from sugarl_ros.core.config import AgentConfig

    _precision(precision)
    agent, _ = train(AgentConfig(**REACH, **precision), Reach(seed), Reach.size, 1800, seed)
    learned = run_episodes(agent, Reach(100 + seed), 30, explore=False)["return"]
    random = run_episodes(agent, Reach(100 + seed), 30, explore=False, motor_policy="random")["return"]
    return learned, random


def corridor_run(seed: int, precision: dict, steps: int = 2000) -> tuple[float, float]:
    """Corridor trained off-policy for `steps` steps on random motor actions (so that the data keeps showing
    the far end whatever the actor prefers): how often the learned and a random motor policy reach the
    far end (30 episodes of Corridor(100 + seed))."""
    from sugarl_ros.core.config import AgentConfig

    _precision(precision)
    agent, _ = train(AgentConfig(**CORRIDOR, **precision), Corridor(seed), Corridor.size, steps, seed, motor_policy="random")
    learned = run_episodes(agent, Corridor(100 + seed), 30, explore=False)["success"]
    random = run_episodes(agent, Corridor(100 + seed), 30, explore=False, motor_policy="random")["success"]
    return learned, random


def track_run(seed: int, precision: dict) -> tuple[float, float]:
    """Track trained on r_sugarl alone with random motor actions: the fraction of evaluation steps (40
    episodes of Track(100 + seed)) with the object in view, for the learned camera and a random one."""
    from sugarl_ros.core.config import AgentConfig

    _precision(precision)
    agent, _ = train(AgentConfig(**TRACK, **precision), Track(seed), Track.window, TRACK_STEPS, seed, motor_policy="random")
    learned = run_episodes(agent, Track(100 + seed), 40, explore=False, motor_policy="random")["in_view"]
    random = run_episodes(agent, Track(100 + seed), 40, explore=False, motor_policy="random", sensory_policy="random")["in_view"]
    return learned, random


def dqn_look_run(seed: int, precision: dict, quit_action: bool = False, reward: str = "negative") -> dict:
    """SUGARL-DQN on FovealMotion for 1,000 steps: the share of greedy steps looking at the one cell that
    shows the motor action, the held-out inverse error over the blind guess's (last 200 updates), and the
    greedy games' mean length (a quit action ends them early)."""
    from sugarl_ros.core.agents.dqn import SugarlDqnAgent
    from sugarl_ros.core.agents.loop import run
    from sugarl_ros.core.config import DqnConfig
    from sugarl_ros.core.fovea import option_histogram

    _precision(precision)
    env = FovealMotion(seed=seed, quit_action=quit_action)
    agent = SugarlDqnAgent(3, env.grid, 1, DqnConfig(**DQN_TOY, bf16=precision.get("bf16", False), sugarl_reward=reward),
                           "toy", seed=seed)
    metrics = []
    run(env, agent, 1000, agent.replay(seed), on_update=metrics.append)
    games = run(env, agent, 250, explore=False)
    freq, _ = option_histogram(np.concatenate([g["options"] for g in games]), 4)
    late = metrics[-200:]
    return {"look": float(freq[FovealMotion.informative]), "length": float(np.mean([g["steps"] for g in games])),
            "heldout_over_blind": float(np.mean([m["inverse_heldout_error"] for m in late]) /
                                        np.mean([m["inverse_blind_error"] for m in late]))}


SAC_TOY = dict(q_lr=5e-4, policy_lr=5e-4, learning_starts=300, update_every=1, target_update=100, batch_size=32,
               replay_size=5000, frame_stack=1, beta=1.0, gamma=0.5, greedy_eval=True, bf16=False)


def sac_look_run(seed: int, precision: dict, steps: int = 600) -> dict:
    """SUGARL-SAC on FovealMotion for 600 steps (learning from step 300): the share of greedy evaluation steps
    (the actor's most probable option) at the one cell that shows the motor action, and the held-out inverse error over the
    blind guess's (last 200 updates)."""
    from sugarl_ros.core.agents.loop import run
    from sugarl_ros.core.agents.sac import SugarlSacAgent
    from sugarl_ros.core.config import SacConfig
    from sugarl_ros.core.fovea import option_histogram

    _precision(precision)
    env = FovealMotion(seed=seed)
    agent = SugarlSacAgent(3, env.grid, 1, SacConfig(**{**SAC_TOY, "bf16": precision.get("bf16", False)}), "toy", seed=seed)
    metrics = []
    run(env, agent, steps, agent.replay(seed), on_update=metrics.append)
    games = run(env, agent, 250, explore=False)
    freq, _ = option_histogram(np.concatenate([g["options"] for g in games]), 4)
    late = [m for m in metrics[-200:] if "inverse_heldout_error" in m]   # none without r_sugarl
    return {"look": float(freq[FovealMotion.informative]),
            "heldout_over_blind": float(np.mean([m["inverse_heldout_error"] for m in late]) /
                                        np.mean([m["inverse_blind_error"] for m in late])) if late else float("nan")}


def pvm_motion_run(seed: int, precision: dict, profile: str = "paper") -> dict[str, float]:
    """SUGARL-DQN's inverse model trained on SpriteInCell (random motor actions) through a profile's PVM (paper:
    4 frames a crop, the max over 3 steps; ours: a frame a crop, 4 canvases side by side): its error 1 - p(a |
    o_t, o_t+1) on fresh steps over the blind guess's (2/3), where o_t+1 holds the sprite's cell and elsewhere."""
    from sugarl_ros.core.agents.dqn import InverseClassifier
    from sugarl_ros.core.backends.atari import profile as atari_profile
    from sugarl_ros.core.config import DqnConfig
    from sugarl_ros.core.pvm import PVMBuffer

    _precision(precision)
    atari, dqn = atari_profile(profile)
    cfg = DqnConfig(**dqn)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)

    def steps(env: SpriteInCell, n: int):
        obs, _ = env.reset()
        pvm = PVMBuffer(cfg.frame_stack, cfg.pvm_mode)
        pvm.push(env.canvas(obs), None, np.eye(4))
        fused, actions, sprite = [pvm.observation()], rng.integers(0, 3, n), []
        for a in actions:
            obs, cell = env.step(a)
            pvm.push(env.canvas(obs), None, np.eye(4))
            fused.append(pvm.observation())
            sprite.append(cell == env.grid.options - 1)
        x = torch.from_numpy(np.stack(fused)).float() / 255.0
        return x[:-1], x[1:], torch.from_numpy(actions), torch.tensor(sprite)

    history = atari.get("frame_history", 1)
    train, fresh = steps(SpriteInCell(seed, history), 6000), steps(SpriteInCell(1000 + seed, history), 2000)
    model = InverseClassifier(train[0].shape[1], SpriteInCell.frame, 3)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(1000):
        i = torch.from_numpy(rng.integers(0, len(train[2]), 64))
        loss = torch.nn.functional.cross_entropy(model(train[0][i], train[1][i]), train[2][i])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        error = 1.0 - torch.softmax(model(fresh[0], fresh[1]), dim=1).gather(1, fresh[2][:, None])[:, 0]
    blind = 2.0 / 3.0
    return {"sprite": float(error[fresh[3]].mean()) / blind, "elsewhere": float(error[~fresh[3]].mean()) / blind}


def pvm_motion_ours(seed: int, precision: dict) -> dict[str, float]:
    return pvm_motion_run(seed, precision, "ours")


def inverse_run(seed: int, precision: dict, frames: str = "pair") -> tuple[float, float]:
    """An inverse model (own_encoder) trained 400 batches on frame pairs where a square moves by the action:
    its error on fresh pairs over the mean action's, and r_sugarl of views of the moving square minus that
    of views without it."""
    from sugarl_ros.core.agents.networks import InverseModel
    from sugarl_ros.core.agents.sugarl import sugarl_reward
    from sugarl_ros.core.config import AgentConfig

    _precision(precision)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    bf16, hidden = precision.get("bf16", False), precision.get("bf16_scope") == "all_but_outputs"
    model = InverseModel(2, SQUARE_WORLD, 0, AgentConfig(hidden_dim=128, feature_dim=32, inverse_input="own_encoder",
                                                         inverse_frames=frames), bf16=bf16, bf16_hidden=hidden)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(400):
        f, g, a = square_pairs(64, rng)
        loss = torch.nn.functional.mse_loss(model(f, g), a)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        f, g, a = square_pairs(512, rng)
        error = ((model(f, g) - a) ** 2).mean().item()
        mean_error = ((a - a.mean(0)) ** 2).mean().item()   # predicting the mean action: ~1/3
        seen = sugarl_reward(model(f, g), a).mean().item()
        f0, g0, a0 = square_pairs(512, rng, visible=False)
        unseen = sugarl_reward(model(f0, g0), a0).mean().item()
    return error / mean_error, seen - unseen


SQUARE_WORLD, SQUARE, MAX_SHIFT = 36, 6, 4


def square_pairs(n: int, rng: np.random.Generator, visible: bool = True):
    """Frame pairs where a white square moves by round(4 * action) pixels; invisible: the object is out of view."""
    actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    before = np.zeros((n, 3, SQUARE_WORLD, SQUARE_WORLD), np.uint8)
    after = np.zeros_like(before)
    if visible:
        for i, (ax, ay) in enumerate(actions):
            x, y = rng.integers(MAX_SHIFT, SQUARE_WORLD - SQUARE - MAX_SHIFT, 2)
            dx, dy = int(round(MAX_SHIFT * ax)), int(round(MAX_SHIFT * ay))
            before[i, :, y:y + SQUARE, x:x + SQUARE] = 255
            after[i, :, y + dy:y + dy + SQUARE, x + dx:x + dx + SQUARE] = 255
    return torch.from_numpy(before).float(), torch.from_numpy(after).float(), torch.from_numpy(actions)


def heldout_run(seed: int, precision: dict) -> dict[bool, dict[str, float]]:
    """r_sugarl of `textured` episodes (fresh noise unrelated to the action: memorisable, uninformative) and
    `blank` ones, scored held out (cross-fitted) and by the model's own training samples, after 300 updates."""
    from sugarl_ros.core.agents.drq import SugarlAgent
    from sugarl_ros.core.config import AgentConfig
    from sugarl_ros.core.replay import ReplayBuffer

    _precision(precision)
    size, steps = 20, 10
    rng = np.random.default_rng(seed)
    keys = [f"{view}/{i}" for view in ("textured", "blank") for i in range(8)]
    rewards = {}
    for heldout in (True, False):
        cfg = AgentConfig(**{**TOY, "batch_size": 64}, sugarl_heldout=heldout, frame_stack=1, **precision)
        agent = SugarlAgent(2, size, cfg, seed=seed)
        replay = ReplayBuffer.for_agent(cfg, (size, size), 2, seed=seed)
        frame = lambda key: rng.integers(0, 256, (size, size, 3), np.uint8) if key.startswith("textured") \
            else np.zeros((size, size, 3), np.uint8)  # noqa: E731
        views = {"textured": [], "blank": []}
        for key in keys:
            replay.add_first(frame(key), key=key)
            for k in range(steps):
                views[key.split("/")[0]].append(replay.total - 1)
                replay.add_step(rng.uniform(-1, 1, 2), np.zeros(5), 0.0, frame(key), False, k == steps - 1)
        for _ in range(300):
            agent.update_inverse(replay.sample(), None, None)
        with torch.no_grad():
            rewards[heldout] = {view: float(agent.intrinsic_rewards(replay.gather(np.array(t)), None, None)[0][:, 0].mean())
                                for view, t in views.items()}
    return rewards


def in_processes(function, argument_lists: list[tuple]) -> list:
    """function(*args) for each tuple, side by side in spawned processes (as many as the CPU cores, or this
    pytest-xdist worker's share of them): the seeds of a learning test pooled in the time of fewer."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from hardware import cores_of_this_worker

    workers = min(len(argument_lists), cores_of_this_worker())
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(function, *zip(*argument_lists)))


def quit_run(seed: int, precision: dict) -> dict:
    """dqn_look_run on FovealMotion with a quit action and the information reward."""
    return dqn_look_run(seed, precision, quit_action=True, reward="information")


@dataclass(frozen=True)
class Toy:
    """A toy learning test as its test pools it and bench/toys.py measures it."""

    run: object             # the run of one seed: run(seed, precision)
    value: object           # the number of one run that is pooled
    what: str
    margin: float           # the pooled mean must exceed this
    seeds: tuple[int, ...]  # the seeds the test pools


TOYS = {
    "reach": Toy(reach_run, lambda r: r[0] - r[1], "learned - random return", 1.0, (0, 1)),
    # an actor whose tanh saturates at the near end early stays there (seed 4 of 13): 2 of 4 seeds must learn it
    "corridor": Toy(corridor_run, lambda r: r[0], "far end reached (learned)", 0.4, (0, 1, 2, 3)),
    # a camera that learns nothing scores below a random one (-0.13, -0.08): 0.05 keeps 3 standard errors of the
    # pooled pair from the bf16 convs mean (0.197, sd 0.068 over 8 seeds; fp32: 0.247, sd 0.033)
    "track": Toy(track_run, lambda r: r[0] - r[1], "object in view, learned - random", 0.05, (0, 1)),
    "dqn_look": Toy(dqn_look_run, lambda r: r["look"], "greedy looks at the informative cell", 0.7, (0, 1)),
    "sac_look": Toy(sac_look_run, lambda r: r["look"], "SUGARL-SAC: greedy looks at the informative cell", 0.7, (0, 1)),
    "quit": Toy(quit_run, lambda r: r["length"] / FovealMotion.horizon, "information reward: share of the game played",
                0.9, (0, 1)),
    "inverse": Toy(inverse_run, lambda r: r[1], "r_sugarl seen - unseen", 0.1, (0, 1)),
    "pvm_paper": Toy(pvm_motion_run, lambda r: 1.0 - r["sprite"], "paper PVM: share of the blind error explained where "
                     "the crop holds the sprite", 0.5, (0,)),
    "pvm_ours": Toy(pvm_motion_ours, lambda r: r["sprite"], "our PVM: error over blind where the crop holds the sprite",
                    0.9, (0,)),
    "heldout": Toy(heldout_run, lambda r: r[True]["blank"] - r[True]["textured"], "held out: blank - textured r_sugarl",
                   -0.02, (0, 1)),
}


def pooled(name: str, precision: dict, **kw) -> tuple[float, list]:
    """The pooled value of toy `name` over its seeds (run side by side), and each seed's run."""
    toy = TOYS[name]
    runs = in_processes(toy.run, [(seed, precision) for seed in toy.seeds])
    return float(np.mean([toy.value(r) for r in runs])), runs


def run_toy(name: str, seed: int, precision: dict):
    """One seed's run of toy `name` (several toys side by side: `in_processes(run_toy, ...)`)."""
    return TOYS[name].run(seed, precision)


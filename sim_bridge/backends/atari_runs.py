"""`sugarl-atari train | eval | summary` (and `sweep`, `sugarl-sweep --suite atari`): SUGARL-DQN, SUGARL-SAC and
their baselines on active-vision Atari, without ROS (the atari backend's protocol: `sugarl_ros.core.backends.suite("atari")`).

`train` runs one (game, method, seed) in the gymnasium env directly (the same env, agent, PVM and replay
the nodes use) and writes to `<out>/<game>/<setting>/<method>/seed_<S>/`, the setting
`fovea<F>[_p<P>][_relative][_paper][_sac]` (`run_dir`):

- `config.json` (the env and agent configs as run), `episodes.csv` (training episodes, a lost life ending
  one: step, the game's score over it, length), `updates.csv` (the mean of each update metric over every 1,000 steps),
  `agent.pt` (a checkpoint at the end);
- `eval.json`: `--eval-episodes` greedy games at the end (a game is one episode: no life-loss terminal,
  no reward clipping, up to 30 no-op starts), their returns, the sensory options taken as a histogram
  and its KL divergence from uniform, and `seen.npy`, how often each pixel of the frame was inside the
  crop (the heat map of observed pixels; `summary` draws it), and for Boxing, Pong and Breakout the share
  of steps whose crop showed the player, the ball and the opponent (`atari_objects`: OCAtari's RAM maps;
  an object's box, mapped onto the 84x84 frame, half inside the crop), per game (`*_per_game`) and through
  the oracle's best grid cell per frame (`object_in_view_best*`); a `look` run also the same random game
  actions (so the same games) through a random view (`random_view`); the training's wall seconds in this
  process (`train_wall_s`; `resumed`: since a resume).

A rerun of the same (game, method, seed) is a fresh run (the previous one is kept as `seed_<S>.1`, ...);
`--resume` continues from its last checkpoint (`--checkpoint-every`, 25k steps by default) with an empty
replay (the frames are not saved) that refills with `learning_starts` steps (at most the checkpoint's
step) before learning goes on, the updates that fall due meanwhile skipped (the schedule, target copies
included, stays on its steps), the logs cut back to the checkpoint's step.

Methods: `sugarl` (the learned sensory head on r_env + beta r_sugarl), `sugarl_info` (the same with the
information reward max(0, p(a|o,o') - f(a)) instead of the paper's -(1 - p(a|o,o')), which never pays for
losing a life sooner), `random` view, `raster` scan,
`static_center` / `static_upper_left` / `static_bottom_right` views, `single` (one head over every
(motor, sensory) pair; in the paper profile the 4 moves to a neighbouring cell), `no_sugarl` (the
learned head on the env reward alone), `periphery` (no crop: the 20x20 whole frame alone, or the run's
`--periphery`), `dqn_full` (the whole frame: the normaliser) and `look` (the learning-to-look diagnostic:
random game actions, r_env off, the crop's head trained by r_sugarl alone; evaluated with random
actions). `--sensory-mode relative` runs the relative mode (the paper's "rel" rows) in a setting of its own, `fovea<F>_relative`.

The paper trains 1M agent steps; SUGARL-DQN's learning starts at 80k and epsilon falls over 100k, SUGARL-SAC's
(`--agent-family sac`) learning starts at 20k. A shorter `--steps` keeps those proportions (SUGARL-DQN: learning
starts at 8%, epsilon reaches 0.01 at 10%; SUGARL-SAC: learning starts at 2%) unless `--learning-starts` /
`--eps-steps` say otherwise. A SUGARL-SAC run sits in a setting of its own (`fovea<F>..._sac`), where its
`dqn_full` run (SUGARL-SAC's agent on the whole frame) normalises its scores; `single` is SUGARL-DQN's only.

`sugarl-sweep --suite atari --games ... --methods ... --fovea ... --seeds ...` (alias `sugarl-atari sweep`,
`sugarl_ros.tools.sweep`) runs every (game, method, fovea, seed) of a grid as `train` in a process of its own
(`sweep_trials`) on Ray: a run whose eval.json is there and whose config.json equals the trial's is kept, one
with a checkpoint resumed, the others started; a run whose config differs is reported, never reused.

`eval CHECKPOINT ...` (also what `sugarl-eval` runs for a SUGARL-DQN checkpoint, e.g. the trainer's
`runs/atari_boxing/checkpoints/agent.pt`) plays greedy whole games with each checkpoint's motor policy
and each view: its own sensory head (`learned`) and the scripted random, raster and static views, and
writes `metrics.json` (per view: returns, the human-normalised IQM over the checkpoints, a run each,
with a 95% CI over them from two on, the option histogram and its KL from uniform) and `gaze.png`.

`summary OUT` reads every `eval.json` under OUT and writes `summary.json` and `summary.md`: per game and
method the per-seed mean returns, the paper's DQN-normalised scores ((score - random) / (dqn_full -
random), dqn_full the IQM of the setting's whole-frame runs; a game where dqn_full is no better than
random is left out and named), human-normalised scores ((score - random) / (human - random), the
standard Atari reference scores) and their interquartile mean over runs x games with a stratified-
bootstrap 95% CI (rliable), the sensory histograms' KL from uniform; and per game `<game>/<setting>/gaze.png`:
each method's heat map of observed pixels over its sensory-option histogram; and `look.json` with its
table in summary.md, the 2D learning-to-look diagnostic of the `look` runs (`look_goals`: the player's
in-view share through the learned crop against a random view and the oracle's best cell, and the goal).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import re
import signal
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from sim_bridge.atari_env import ActiveAtariEnv, AtariConfig
from sim_bridge.atari_objects import OBJECTS as OBJECT_NAMES
from sugarl_ros.core.agents import FAMILIES, family, family_of, family_of_checkpoint
from sugarl_ros.core.agents.dqn import FovealAgent
from sugarl_ros.core.agents.loop import run
from sugarl_ros.core.backends.atari import PROFILES, AtariSpec
from sugarl_ros.core.backends.atari import profile as atari_profile
from sugarl_ros.core.fovea import SENSORY_MODES, option_histogram
from sugarl_ros.core.metrics import MetricsLog
from sugarl_ros.core.runs import set_aside
from sugarl_ros.core.plots import gaze_figure
from sugarl_ros.core.stats import cell, iqm, iqm_ci
from sugarl_ros.core.sweep import Trial

DIAGNOSTICS = ("look",)   # methods that play no game (random game actions): in look.json's table, not the scores'
METHODS = ("sugarl", "sugarl_info", "random", "raster", "static_center", "static_upper_left", "static_bottom_right",
           "single", "no_sugarl", "periphery", "dqn_full", "look")
PERIPHERY = 20   # the periphery-only baseline's low-resolution frame (the paper's), where a run has none
# (random, human) reference scores of the Atari literature (Mnih et al. 2015; Badia et al. 2020)
REFERENCE_SCORES = {"alien": (227.8, 7127.7), "amidar": (5.8, 1719.5), "assault": (222.4, 742.0),
                    "asterix": (210.0, 8503.3), "bank_heist": (14.2, 753.1), "battle_zone": (2360.0, 37187.5),
                    "boxing": (0.1, 12.1), "breakout": (1.7, 30.5), "chopper_command": (811.0, 7387.8),
                    "crazy_climber": (10780.5, 35829.4), "demon_attack": (152.1, 1971.0), "freeway": (0.0, 29.6),
                    "frostbite": (65.2, 4334.7), "gopher": (257.6, 2412.5), "hero": (1027.0, 30826.4),
                    "jamesbond": (29.0, 302.8), "kangaroo": (52.0, 3035.0), "krull": (1598.0, 2665.5),
                    "kung_fu_master": (258.5, 22736.3), "ms_pacman": (307.3, 6951.6), "pong": (-20.7, 14.6),
                    "private_eye": (24.9, 69571.3), "qbert": (163.9, 13455.0), "road_runner": (11.5, 7845.0),
                    "seaquest": (68.4, 42054.7), "up_n_down": (533.4, 11693.2)}


PAPER_STEPS = 1_000_000   # the paper's budget, which a family's default schedule (learning_starts, eps_steps) is sized for
DEFAULT_FAMILY = "dqn"    # the agent family of a run that names none (the paper's main Atari agent)


def atari_families() -> list[str]:
    """The registered agent families that learn on the atari backend (`--agent-family`)."""
    return [name for name in FAMILIES if family(name).default_backend == AtariSpec.name]


def configs(method: str, game: str, fovea: int, periphery: int, steps: int, learning_starts: int | None,
            eps_steps: int | None, profile: str = "ours", sensory_mode: str = "absolute",
            agent_family: str = DEFAULT_FAMILY) -> tuple[AtariConfig, object]:
    """The env and agent configs of a method in a profile (`atari.PAPER`: what the paper profile changes; the
    agent's switches where its family has the field) and sensory mode (a raster scan visits the absolute cells
    whatever the mode), for an agent family (`atari_families`), its schedule scaled from the paper's 1M steps
    to `steps`. ValueError names a method or option the family has not."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: one of {', '.join(METHODS)}")
    if agent_family not in atari_families():
        raise ValueError(f"unknown agent family {agent_family!r} for Atari: one of {', '.join(atari_families())}")
    chosen = family(agent_family)
    config_type = chosen.config_type
    has = {f.name for f in dataclasses.fields(config_type)}
    if method == "single" and "single_policy" not in has:
        raise ValueError(f"method single (one head over every (motor, sensory) pair) is a baseline of SUGARL-DQN only; "
                         f"{chosen.title} has none")
    if eps_steps is not None and "eps_steps" not in has:
        raise ValueError(f"--eps-steps: {chosen.title} explores by sampling its policy, it has no epsilon schedule")
    env_fields, agent_fields = atari_profile(profile, method)
    agent_fields = {k: v for k, v in agent_fields.items() if k in has}   # the profile's switches this family has
    env_fields = {"sensory_mode": "absolute" if method == "raster" else sensory_mode, **env_fields}
    env = AtariConfig(game=game, fovea=fovea, periphery=periphery, **env_fields)
    if method.startswith("static_"):
        env = dataclasses.replace(env, sensory_mode="relative", start_view=method.removeprefix("static_"))
    if method == "dqn_full":
        env = dataclasses.replace(env, fovea=env.frame_size, periphery=0)
    if method == "periphery":   # no crop: the low-resolution whole frame alone
        env = dataclasses.replace(env, fovea=0, periphery=periphery or PERIPHERY)
    policy = {"random": "random", "raster": "raster", "dqn_full": "random", "periphery": "random"}.get(
        method, "static" if method.startswith("static_") else "learned")
    look = {"motor_policy": "random", "env_reward_weight": 0.0} if method == "look" else {}   # r_sugarl alone
    paper = config_type()   # its schedule, sized for PAPER_STEPS
    agent_fields["learning_starts"] = round(paper.learning_starts * steps / PAPER_STEPS) if learning_starts is None \
        else learning_starts
    if "eps_steps" in has:
        agent_fields["eps_steps"] = max(1, round(paper.eps_steps * steps / PAPER_STEPS)) if eps_steps is None else eps_steps
    if method == "single":
        agent_fields["single_policy"] = True
    agent = config_type(**agent_fields, **look, sensory_policy=policy,
                        sugarl=method.startswith("sugarl") or method == "look",
                        sugarl_reward="information" if method == "sugarl_info" else "negative")
    return env, agent


def family_title(config: dict) -> str:
    """The agent family of a run's config.json (runs written before it was recorded: SUGARL-DQN's)."""
    return family(config.get("agent_family", DEFAULT_FAMILY)).title


def schedule_text(config: dict) -> str:
    """How a run's agent (its config.json) learned and explored, as results.py states it."""
    agent = config["agent"]
    text = f"learning from step {agent['learning_starts']:,}"
    if "eps_steps" in agent:
        return text + f", epsilon 1 -> 0.01 over {agent['eps_steps']:,} steps"
    return text + f" ({family_title(config)} explores by sampling its actor)"


def run_dir(out: Path, game: str, fovea: int, periphery: int, method: str, seed: int, profile: str = "ours",
            sensory_mode: str = "absolute", agent_family: str = DEFAULT_FAMILY) -> Path:
    """<out>/<game>/<setting>/<method>/seed_<S>: the setting fovea<F>[_p<P>][_relative][_paper][_<family>] (the
    relative mode's, the paper profile's and another agent family's runs apart: a setting's dqn_full run
    normalises its own family's scores)."""
    setting = f"fovea{fovea}" + (f"_p{periphery}" if periphery else "") + ("_relative" if sensory_mode == "relative" else "") \
        + ("" if profile == "ours" else f"_{profile}") + ("" if agent_family == DEFAULT_FAMILY else f"_{agent_family}")
    return out / game / setting / method / f"seed_{seed}"


def seed_dirs(method_dir: Path) -> list[Path]:
    """The runs of a method, `seed_<S>/` in seed order (previous runs set aside as `seed_<S>.N` are not runs)."""
    found = [d for d in method_dir.glob("seed_*") if re.fullmatch(r"seed_\d+", d.name)]
    return sorted(found, key=lambda d: int(d.name.removeprefix("seed_")))


def evaluated(out: Path) -> list[Path]:
    """Every evaluated run under `out` (`<game>/<setting>/<method>/seed_<S>/eval.json`)."""
    return [d / "eval.json" for m in sorted(out.glob("*/*/*")) for d in seed_dirs(m) if (d / "eval.json").exists()]


EPISODE_FIELDS = ("step", "return", "length")   # episodes.csv: the agent step at its end, the game's score over it, its length


class UpdateMeans:
    """updates.csv (`MetricsLog`): the mean of each metric over every `every` agent steps, a row per period (the
    columns: the agent family's update fields)."""

    def __init__(self, metrics: MetricsLog, agent: FovealAgent, every: int = 1000) -> None:
        self.metrics, self.agent, self.every = metrics, agent, every
        self.fields = ("step",) + tuple(f for f in family_of(agent).update_fields
                                        if f not in ("update", "agent_step", "wall_s", "updates_per_s"))
        self.sums: dict[str, list[float]] = defaultdict(list)

    def __call__(self, values: dict) -> None:
        for k, v in values.items():
            self.sums[k].append(v)
        if self.agent.step % self.every < self.agent.cfg.update_every:
            self.flush()

    def flush(self) -> None:
        if self.sums:
            self.metrics.row("updates", self.fields, {"step": self.agent.step, **{k: float(np.mean(v)) for k, v in self.sums.items()}},
                             self.agent.step)
            self.sums.clear()


def evaluate(agent: FovealAgent, env_config: AtariConfig, episodes: int, seed: int) -> dict:
    """Greedy whole games (no life-loss terminal, rewards unclipped; a SUGARL-SAC agent samples its actor, the
    reference's evaluation, unless sac_greedy_eval): returns, options, seen pixels. Random game actions
    (motor_policy random) are drawn afresh from one seed, so two evaluations of an agent through different
    views play the same games on the same frames (the emulator's, as the crop changes nothing in them)."""
    agent.motor_rng = np.random.default_rng(seed + 20_000)
    env = ActiveAtariEnv(dataclasses.replace(env_config, terminal_on_life_loss=False, clip_reward=False), seed=seed + 10_000)
    env.reset(seed=seed + 10_000)
    probe = InverseProbe(agent) if agent.cfg.motor_policy == "random" and agent.cfg.uses_sugarl else None
    games = run(env, agent, 10**9, explore=False, stop_after=episodes, on_step=probe)
    options = np.concatenate([g["options"] for g in games])
    freq, kl = option_histogram(options, agent.grid.options)
    return {"returns": [g["return"] for g in games], "mean_return": float(np.mean([g["return"] for g in games])),
            "lengths": [g["steps"] for g in games], "option_frequencies": freq.tolist(), "option_kl_from_uniform": kl,
            "object_in_view": in_view_fractions(games), "object_in_view_best": in_view_fractions(games, "in_view_best"),
            "object_in_view_per_game": [in_view_fractions([g]) for g in games],
            "object_in_view_best_per_game": [in_view_fractions([g], "in_view_best") for g in games],
            "seen": np.sum([g["seen"] for g in games], axis=0), **({"inverse_p_action": probe.result()} if probe else {})}


class InverseProbe:
    """What the inverse models read on steps they never trained on (an evaluation's, random game actions): the mean
    p(a_t | o_t, o_t+1) of the action taken, over the steps whose new crop shows the player and over the others,
    beside chance (1 / actions). r_sugarl can teach the crop where to look only where the two differ."""

    def __init__(self, agent: FovealAgent) -> None:
        self.agent, self.p = agent, {True: [], False: []}

    def __call__(self, before: np.ndarray, motor: int, after: np.ndarray, info: dict) -> None:
        if "player" not in info.get("in_view", {}):
            return
        agent = self.agent
        with torch.no_grad():
            x, y = agent.prep(torch.from_numpy(before[None])), agent.prep(torch.from_numpy(after[None]))
            p = np.mean([float(torch.softmax(model(x, y).float(), 1)[0, motor]) for model in agent.inverse])
        self.p[bool(info["in_view"]["player"])].append(p)

    def result(self) -> dict:
        return {"player_in_view": float(np.mean(self.p[True])) if self.p[True] else None,
                "player_not_in_view": float(np.mean(self.p[False])) if self.p[False] else None,
                "steps_in_view": len(self.p[True]), "steps_not_in_view": len(self.p[False]), "chance": 1.0 / self.agent.motor}


def in_view_fractions(games: list[dict], key: str = "in_view") -> dict[str, float]:
    """The share of the games' steps whose crop showed each object (`atari_objects`: player, ball, opponent;
    none for a game without a RAM map); key "in_view_best": whose best cell would have (the oracle's)."""
    steps = max(1, sum(g["steps"] for g in games))
    return {name: sum(g[key].get(name, 0) for g in games) / steps for name in sorted({k for g in games for k in g[key]})}


class GracefulStop:
    """While training: the first Ctrl-C (SIGINT) is noted and raised as KeyboardInterrupt at the next `check`,
    between steps, so a checkpoint being written is finished first; a second one stops at once."""

    def __init__(self) -> None:
        self.asked = False

    def _on_sigint(self, signum, frame) -> None:
        if self.asked:
            raise KeyboardInterrupt
        self.asked = True

    def check(self) -> None:
        if self.asked:
            raise KeyboardInterrupt

    def __enter__(self):
        try:
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)
        except ValueError:   # not the main thread: Ctrl-C stays as it is
            self._previous = None
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def run_config(args: argparse.Namespace, env_config: AtariConfig, cfg) -> dict:
    """What a run's config.json records (and what a sweep compares a finished run with): the env and agent
    configs as run, the family, method, profile, budget and seed, and beta."""
    return {"env": dataclasses.asdict(env_config), "agent": dataclasses.asdict(cfg), "agent_family": args.agent_family,
            "method": args.method, "profile": args.profile, "steps": args.steps, "seed": args.seed,
            "eval_episodes": args.eval_episodes, "beta": cfg.beta_for(args.game) if cfg.uses_sugarl else 0.0}


RECORD_IMPLIED = {"eval_episodes": 10}   # what a config.json written before a key existed meant (the default then)


def train(args: argparse.Namespace) -> Path:
    started = time.monotonic()
    env_config, cfg = configs(args.method, args.game, args.fovea, args.periphery, args.steps, args.learning_starts,
                              args.eps_steps, args.profile, args.sensory_mode, args.agent_family)
    out = run_dir(Path(args.out), args.game, args.fovea, args.periphery, args.method, args.seed, args.profile,
                  args.sensory_mode, args.agent_family)
    chosen = family(args.agent_family)
    resume = args.resume and (out / "agent.pt").exists()
    if not resume:   # a rerun is a fresh run; the previous one is kept whole, as <seed dir>.N (`runs.set_aside`)
        kept = set_aside(out, holds=lambda path: (path / "config.json").exists())
        if kept is not None:
            print(f"[atari] fresh run in {out}; the previous one there is kept as {kept} (--resume continues a run instead)")
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    env = ActiveAtariEnv(env_config, seed=args.seed)
    env.reset(seed=args.seed)
    metrics = MetricsLog(out, tensorboard=False)
    refill = 0
    if resume:   # the agent as checkpointed; the replay starts empty and refills before learning goes on
        agent = chosen.load(out / "agent.pt")   # its own config: the schedule of the run it continues
        config = json.loads((out / "config.json").read_text()) if (out / "config.json").exists() \
            else run_config(args, env_config, agent.cfg)   # a checkpoint without its record: the record as it ran
        if config.get("steps", args.steps) != args.steps:   # the run's budget is what it trains to now
            print(f"[atari] {out}: its budget changes from {config['steps']:,} to {args.steps:,} agent steps "
                  "(the schedule stays the run's own)")
        # what it trains to and how it is evaluated now
        config = {**RECORD_IMPLIED, **config, "steps": args.steps, "eval_episodes": args.eval_episodes}
        (out / "config.json").write_text(json.dumps(config, indent=1))
        for table in ("episodes", "updates"):   # rows written after the checkpoint are done again
            metrics.truncate(table, "step", agent.step)
        # what a fresh run learns from at the start, at most (and no more than the replay holds)
        refill = min(agent.cfg.learning_starts, agent.step, agent.cfg.replay_size)
        print(f"[atari] resuming {out} at agent step {agent.step:,} (update {agent.updates:,}); the replay refills "
              f"with {refill:,} steps first, the updates that fall due meanwhile skipped")
    else:
        spaces = AtariSpec().spaces(env_config)
        chosen.check(cfg, spaces)
        agent = chosen.build(cfg, spaces, None, args.seed)
        (out / "config.json").write_text(json.dumps(run_config(args, env_config, cfg), indent=1))
    log_update = UpdateMeans(metrics, agent)
    metrics.open("episodes", EPISODE_FIELDS)   # there from the start, also before a game has ended

    stop = GracefulStop()

    def updates(values: dict) -> None:
        log_update(values)
        if agent.step - bar.n >= 500:
            bar.update(agent.step - bar.n)
        if agent.step % args.checkpoint_every < agent.cfg.update_every:
            agent.save(out / "agent.pt")
        stop.check()
    bar = tqdm(total=args.steps, initial=agent.step, desc=f"{args.game} {args.method} seed {args.seed}", unit="step",
               mininterval=5, disable=args.quiet)

    def on_episode(record: dict) -> None:
        metrics.row("episodes", EPISODE_FIELDS,
                    {"step": agent.step, "return": record["return"], "length": record["steps"]}, agent.step)
        bar.update(agent.step - bar.n)
        bar.set_postfix(ret=f"{record['return']:.0f}", **{k: f"{v:.2f}" for k, v in agent.schedule_metrics(agent.step).items()})
        stop.check()

    try:
        with stop:
            run(env, agent, max(0, args.steps - agent.step), agent.replay(args.seed + agent.step), on_episode=on_episode,
                on_update=updates, refill=refill)
    except KeyboardInterrupt:   # Ctrl-C (a sweep stopping): the run is left where it was, to be resumed
        agent.save(out / "agent.pt")
        print(f"[atari] {out}: stopped at agent step {agent.step:,}; its checkpoint is saved (--resume continues it)")
        raise
    log_update.flush()
    metrics.close()
    bar.close()
    agent.save(out / "agent.pt")
    trained_s = time.monotonic() - started   # this process's training (a resumed run: since the resume)
    result = evaluate(agent, env_config, args.eval_episodes, args.seed)
    result.update(train_wall_s=trained_s, resumed=bool(resume))
    np.save(out / "seen.npy", result.pop("seen"))
    if args.method == "look":   # the diagnostic's baseline: the same random game actions through a random view
        baseline = evaluate(agent, view_setup(agent, "random", args.periphery), args.eval_episodes, args.seed)
        result["random_view"] = {k: v for k, v in baseline.items() if k != "seen"}
    (out / "eval.json").write_text(json.dumps(result, indent=1))
    print(f"[atari] {args.game} {args.method} seed {args.seed}: eval return {result['mean_return']:.1f} over "
          f"{args.eval_episodes} games; sensory KL from uniform {result['option_kl_from_uniform']:.3f}; {out}")
    return out


def normalised(game: str, score, high: float | None = None):
    """(score - random) / (high - random): by the human score (the default) or another's, e.g. DQN-full's."""
    low, human = REFERENCE_SCORES[game]
    return (score - low) / ((human if high is None else high) - low)


def method_cells(row: dict, games: list[str]) -> tuple[list[str], str, float]:
    """A summary row as a table shows it: per game the mean return and the per-seed means ('not run'
    where none), the human-normalised IQM [95% CI] ('-' without one), the mean KL from uniform."""
    cells = []
    for g in games:
        seeds = row["games"][g]["seeds"]
        cells.append(f"{np.mean(list(seeds.values())):.1f} ({', '.join(f'{v:.1f}' for v in seeds.values())})"
                     if seeds else "not run")
    iqm = cell(row["human_normalised_iqm"], row["ci95"], 3) if "ci95" in row else "-"
    kls = [row["games"][g]["kl_from_uniform"] for g in games if row["games"][g]["kl_from_uniform"] is not None]
    return cells, iqm, float(np.mean(kls)) if kls else float("nan")


def dqn_normalisers(runs: dict, setting: str, games: list[str]) -> tuple[dict[str, float], dict[str, str]]:
    """The paper's normaliser per game of a setting: the IQM over the `dqn_full` runs' mean returns; and why
    a game has none (no dqn_full run, runs of several budgets, or dqn_full no better than the random
    policy: dividing by ~0)."""
    normaliser, missing = {}, {}
    for game in games:
        full = runs.get((setting, "dqn_full", game))
        if not full:
            missing[game] = "no dqn_full run"
            continue
        budgets = {e.get("steps") for (s, m, g), seeds in runs.items()
                   if (s, g) == (setting, game) and m not in DIAGNOSTICS for e in seeds.values()}
        if len(budgets) > 1:   # the same budget, or the normaliser means nothing
            missing[game] = f"runs of several budgets ({', '.join(f'{b:,}' if b else '?' for b in sorted(budgets, key=str))} steps)"
            continue
        value, low = iqm([e["mean_return"] for e in full.values()]), REFERENCE_SCORES[game][0]
        if value <= low:
            missing[game] = f"dqn_full {value:.1f} <= random {low:.1f}"
        else:
            normaliser[game] = value
    return normaliser, missing


def object_shares(evals) -> dict[str, float]:
    """Each object's in-view share, the mean over the runs that report it (runs before it was measured do not)."""
    shares: dict[str, list[float]] = defaultdict(list)
    for e in evals:
        for name, value in e.get("object_in_view", {}).items():
            shares[name].append(value)
    return {name: float(np.mean(values)) for name, values in sorted(shares.items())}


def in_view_cell(row: dict, games: list[str]) -> str:
    """Per game the shares of greedy steps whose crop showed the player, the ball and the opponent ('-': the
    game has not that object, or no RAM map)."""
    def share(game: str, name: str) -> str:
        value = row["games"][game]["object_in_view"].get(name)
        return "-" if value is None else f"{value:.2f}"
    return " ; ".join("/".join(share(g, name) for name in OBJECT_NAMES) for g in games)


LOOK_VIEWS = {"learned": ("object_in_view_per_game", None), "random view": ("object_in_view_per_game", "random_view"),
              "oracle": ("object_in_view_best_per_game", None)}   # a look row's views: eval.json key, and where


def look_goals(runs: dict) -> dict:
    """The 2D learning-to-look diagnostic (`look` runs: random game actions, the crop trained by r_sugarl
    alone), per setting and game: the share of evaluation steps whose crop shows the player through the
    learned crop, a random view (the same random game actions, so the same games and frames) and the
    oracle's best cell per frame, as the IQM over the seeds' evaluation games with a 95% CI stratified by
    seed (the bootstrap resamples each seed's games apart; pooled where the seeds played different numbers
    of games), the per-seed means, the ball's and opponent's shares, the runs' budgets and training times
    (of the runs trained in one go),
    and the goal: learned >= 2 x random and >= random + (oracle - random) / 2. Runs whose eval.json predates
    the random view are listed under "skipped"."""
    goals: dict = {}
    for (setting, method, game), seeds in sorted(runs.items()):
        if method not in DIAGNOSTICS:
            continue
        evals = {s: e for s, e in sorted(seeds.items()) if "random_view" in e and e.get("object_in_view_per_game")}
        skipped = sorted(set(seeds) - set(evals))
        if not evals or "player" not in next(iter(evals.values()))["object_in_view"]:
            if skipped:
                goals.setdefault(setting, {})[game] = {"skipped": skipped}
            continue
        row: dict = {"seeds": list(evals), "skipped": skipped, "steps": sorted({e.get("steps") or 0 for e in evals.values()}),
                     "train_minutes": [round(e["train_wall_s"] / 60, 1) for e in evals.values()
                                       if "train_wall_s" in e and not e.get("resumed")]}   # a resumed run's is a part
        row["stratified"] = len({len(e["object_in_view_per_game"]) for e in evals.values()}) == 1   # as many games a seed
        for view, (key, inside) in LOOK_VIEWS.items():
            per_game = {s: (e[inside] if inside else e)[key] for s, e in evals.items()}
            player = [[g["player"] for g in games] for games in per_game.values()]
            point, ci = iqm_ci(np.array(player).T if row["stratified"] else [v for p in player for v in p])
            row[view] = {"iqm": point, "ci95": ci, "per_seed": [float(np.mean(p)) for p in player],
                         "others": {name: float(np.mean([g[name] for games in per_game.values() for g in games]))
                                    for name in OBJECT_NAMES if name != "player" and name in per_game[row["seeds"][0]][0]}}
        probes = [e["inverse_p_action"] for e in evals.values() if e.get("inverse_p_action", {}).get("player_in_view") is not None]
        if probes:   # what the inverse models read on the evaluation's steps, by the player in view or not
            row["inverse_p_action"] = {k: float(np.mean([q[k] for q in probes]))
                                       for k in ("player_in_view", "player_not_in_view", "chance")}
        random, oracle = row["random view"]["iqm"], row["oracle"]["iqm"]
        row["needed"] = max(2 * random, random + (oracle - random) / 2)
        row["met"] = row["learned"]["iqm"] >= row["needed"]
        goals.setdefault(setting, {})[game] = row
    return goals


def look_lines(goals: dict) -> list[str]:
    """The look diagnostic's table per setting (`look_goals`)."""
    lines = []
    for setting, games in goals.items():
        lines += [f"### Learning to look, {setting}: the player in view (random game actions, r_sugarl alone)", "",
                  "| game | seeds | steps | learned IQM [95% CI] (per seed) | random view | oracle (best cell) | needed | met | "
                  "ball / opponent: learned vs random | inverse p(a): player in view / not (chance) | training (min a seed) |",
                  "|---" * 11 + "|"]
        notes = []
        for game, row in games.items():
            if row["skipped"]:
                notes.append(f"{game}: seeds {', '.join(map(str, row['skipped']))} left out (their eval.json has no random "
                             "view: delete it and sweep again, which evaluates them from their checkpoints)")
            if "seeds" not in row:
                continue
            if not row["stratified"]:
                notes.append(f"{game}: the seeds played different numbers of evaluation games; its CIs pool them")
            def view(name: str) -> str:
                v = row[name]
                return f"{cell(v['iqm'], v['ci95'], 2)} ({', '.join(f'{x:.2f}' for x in v['per_seed'])})"
            others = " ; ".join(f"{name} {row['learned']['others'][name]:.2f} vs {row['random view']['others'][name]:.2f}"
                                for name in row["learned"]["others"]) or "-"
            budget = " / ".join(f"{b:,}" if b else "?" for b in row["steps"]) + (" (mixed)" if len(row["steps"]) > 1 else "")
            minutes = ", ".join(f"{m:g}" for m in row["train_minutes"]) or "-"
            probe = row.get("inverse_p_action")
            read = f"{probe['player_in_view']:.3f} / {probe['player_not_in_view']:.3f} ({probe['chance']:.3f})" if probe else "-"
            lines.append(f"| {game} | {len(row['seeds'])} | {budget} | {view('learned')} | {view('random view')} | "
                         f"{view('oracle')} | {row['needed']:.2f} | {'yes' if row['met'] else 'no'} | {others} | {read} | {minutes} |")
        lines += ["", "Needed: the larger of 2 x the random view's IQM and random + (oracle - random) / 2 (the "
                  "issue's goal); each evaluation game is a sample, the CI's bootstrap resamples each seed's games apart; "
                  "the random view plays the same random game actions, so the same games. Inverse p(a): the inverse models' "
                  "mean probability of the game action taken, on the learned crop's evaluation steps (never trained on), "
                  "where the new crop shows the player and where not: r_sugarl can teach the crop only where they differ.",
                  *notes, ""]
    return lines


def summary(out: Path, echo: bool = True) -> dict:
    runs: dict[tuple[str, str, str], dict[int, dict]] = defaultdict(dict)
    for path in evaluated(out):
        seed_dir = path.parent
        method, setting, game = seed_dir.parent.name, seed_dir.parent.parent.name, seed_dir.parent.parent.parent.name
        config = seed_dir / "config.json"
        steps = json.loads(config.read_text()).get("steps") if config.exists() else None   # the run's budget
        runs[(setting, method, game)][int(seed_dir.name.removeprefix("seed_"))] = {**json.loads(path.read_text()), "steps": steps}
    if not runs:
        raise SystemExit(f"sugarl-atari summary: no eval.json under {out} (run `sugarl-atari train` first)")
    table: dict = {}
    unnormalised: dict[str, dict[str, str]] = {}
    for setting in sorted({s for s, _, _ in runs}):
        games = sorted({g for s, m, g in runs if s == setting and m not in DIAGNOSTICS})   # the scored methods' games
        known = all(g in REFERENCE_SCORES for g in games)
        full, unnormalised[setting] = dqn_normalisers(runs, setting, games) if known else ({}, {})
        for method in sorted({m for s, m, _ in runs if s == setting and m not in DIAGNOSTICS}, key=METHODS.index):
            cells = {g: runs.get((setting, method, g), {}) for g in games}
            seeds = sorted(set.intersection(*(set(c) for c in cells.values())))
            row = {"games": {g: {"seeds": {s: cells[g][s]["mean_return"] for s in sorted(cells[g])},
                                 "kl_from_uniform": float(np.mean([e["option_kl_from_uniform"] for e in cells[g].values()]))
                                 if cells[g] else None,
                                 "object_in_view": object_shares(cells[g].values())} for g in games}}
            if seeds and known:
                matrix = np.array([[normalised(g, cells[g][s]["mean_return"]) for g in games] for s in seeds])
                row["human_normalised_iqm"], row["ci95"] = iqm_ci(matrix)
                row["runs"] = len(seeds)
                row["dqn_missing"] = unnormalised[setting]   # the games without a normaliser, and why
                if full:   # the paper's: (score - random) / (dqn_full - random), games with a normaliser only
                    matrix = np.array([[normalised(g, cells[g][s]["mean_return"], full[g]) for g in full] for s in seeds])
                    row["dqn_normalised_iqm"], row["dqn_ci95"] = iqm_ci(matrix)
                    row["dqn_games"] = sorted(full)
            table.setdefault(setting, {})[method] = row
    goals = look_goals(runs)
    (out / "summary.json").write_text(json.dumps(table, indent=1))
    (out / "look.json").write_text(json.dumps(goals, indent=1))
    figures(out, runs)
    lines = ["# Active-vision Atari: the SUGARL agents and the baselines", "",
             "Greedy whole games after training; per-seed mean returns; the IQM over runs x games [stratified-bootstrap "
             "95% CI] (rliable) normalised as the paper does, (score - random) / (dqn_full - random) with dqn_full the "
             "IQM of the whole-frame runs of the same budget and agent family (a setting ending _sac: SUGARL-SAC's), and by "
             "the human reference scores; KL of the "
             "sensory-option histogram from uniform (nats).", ""]
    for setting, methods in table.items():
        games = sorted(next(iter(methods.values()))["games"])
        lines += [f"## {setting}", "", "| method | " + " | ".join(games) + " | IQM (DQN-full-norm.) | IQM (human-norm.) | KL | "
                  "in view: " + " ; ".join(f"{g} ({', '.join(OBJECT_NAMES)})" for g in games) + " |",
                  "|---" * (len(games) + 5) + "|"]
        for method, row in methods.items():
            cells, human, kl = method_cells(row, games)
            dqn = cell(row["dqn_normalised_iqm"], row["dqn_ci95"], 3) if "dqn_ci95" in row else "-"
            lines.append(f"| {method} | " + " | ".join(cells) + f" | {dqn} | {human} | {kl:.3f} | {in_view_cell(row, games)} |")
        lines += [f"No DQN-full normaliser for {game}: {why}." for game, why in unnormalised[setting].items()] + [""]
    lines += look_lines(goals)
    (out / "summary.md").write_text("\n".join(lines))
    if echo:
        print("\n".join(lines))
    return table


def figures(out: Path, runs: dict) -> None:
    """gaze.png per setting and game: each method's heat map of observed pixels over its option histogram."""
    for setting, game in sorted({(s, g) for s, _, g in runs}):
        panels = []
        for method in (m for m in METHODS if (setting, m, game) in runs):
            seed_dirs = [out / game / setting / method / f"seed_{s}" for s in sorted(runs[(setting, method, game)])]
            seen = [np.load(d / "seen.npy") / max(1, sum(json.loads((d / "eval.json").read_text())["lengths"]))
                    for d in seed_dirs if (d / "seen.npy").exists()]
            evals = runs[(setting, method, game)].values()
            panels.append((method, np.mean(seen, axis=0) if seen else None,
                           np.mean([e["option_frequencies"] for e in evals], axis=0),
                           float(np.mean([e["option_kl_from_uniform"] for e in evals]))))
        gaze_figure(panels, f"{game}, {setting}: where each method looked (greedy evaluation games)",
                    out / game / setting / "gaze.png")


# --- evaluating checkpoints (sugarl-atari eval, and sugarl-eval given a SUGARL-DQN checkpoint) -----------
EVAL_VIEWS = AtariSpec.eval_views   # the atari backend's evaluation views, by id


def view_setup(agent: FovealAgent, view: str, periphery: int = 0) -> AtariConfig:
    """Make `agent` look the way `view` says with its own motor policy (learned: its own sensory policy, the
    Q^s head or the scripted view it was trained with; the
    scripted views in the mode they need: raster visits the absolute grid's cells, a static view is the
    relative mode's stay from its start view) and return the env config it plays in: the checkpoint's
    game and view (`periphery` is not in a checkpoint: give the one it was trained with)."""
    grid = agent.grid
    env = AtariConfig(game=agent.game, grayscale=agent.channels // grid.history == 1, frame_size=grid.frame,
                      fovea=grid.fovea, periphery=periphery, sensory_mode=grid.mode, cells=grid.cells,
                      move_pixels=grid.move_pixels, relative_moves=grid.moves, frame_history=grid.history,
                      start_view=grid.start_view)
    if view == "learned":
        return env
    if view not in EVAL_VIEWS:
        raise ValueError(f"unknown view {view!r}: one of {', '.join(EVAL_VIEWS)}")
    if single_policy(agent):
        raise ValueError("a single-policy checkpoint picks its view with its motor action in one head: only its own "
                         "view can be evaluated (learned)")
    policy, mode = ("static", "relative") if view.startswith("static_") else (view, "absolute" if view == "raster" else grid.mode)
    env = dataclasses.replace(env, sensory_mode=mode, **({"start_view": view.removeprefix("static_")} if policy == "static" else {}))
    agent.grid = env.grid     # the canvases the Q network reads do not depend on the mode; its sensory head is not used
    agent.cfg = dataclasses.replace(agent.cfg, sensory_policy=policy)
    return env


def single_policy(agent) -> bool:
    """The checkpoint picks its view with its motor action in one head (SUGARL-DQN's single-policy baseline)."""
    return getattr(agent.cfg, "single_policy", False)


def load_checkpoint(path: str | Path):
    """The agent of an Atari checkpoint of any family (SUGARL-DQN, SUGARL-SAC: the family its format names)."""
    return family_of_checkpoint(path).load(path, "cpu")


def evaluate_checkpoints(checkpoints: list[str | Path], out: Path, episodes: int = 10, seed: int = 1000,
                         views: tuple[str, ...] = EVAL_VIEWS, periphery: int = 0) -> dict:
    """Every checkpoint x view for `episodes` greedy whole games; writes metrics.json and gaze.png in `out`.
    A view's row: the mean return, per-checkpoint means, the human-normalised IQM over the checkpoints (a
    run each: its games' mean) with a stratified-bootstrap 95% CI over them (rliable) from two on (a
    bootstrap over one run's games would treat its episodes as runs), the option histogram and its KL
    from uniform."""
    out.mkdir(parents=True, exist_ok=True)
    first = load_checkpoint(checkpoints[0])
    if single_policy(first) and views != ("learned",):   # its one head picks the view with the action
        print(f"[atari] {checkpoints[0]} is a single-policy checkpoint: only its own view is evaluated")
        views = ("learned",)
    for path in checkpoints[1:]:   # pooled into one IQM: one game, one view
        other = load_checkpoint(path)
        if type(other) is not type(first):
            raise ValueError(f"checkpoint {path} is of agent family {other.family_name}, {checkpoints[0]} of "
                             f"{first.family_name}: evaluate them apart")
        if (other.game, other.grid, other.channels) != (first.game, first.grid, first.channels):
            raise ValueError(f"checkpoint {path} is of {other.game} through {other.grid}, {checkpoints[0]} of "
                             f"{first.game} through {first.grid}: evaluate them apart")
    results, panels = {}, []
    for view in views:
        evals = []
        for path in checkpoints:
            agent = load_checkpoint(path)
            env = view_setup(agent, view, periphery)
            evals.append(evaluate(agent, env, episodes, seed))
        returns = np.array([e["returns"] for e in evals])        # (checkpoints, episodes)
        options = np.sum([np.array(e["option_frequencies"]) * sum(e["lengths"]) for e in evals], axis=0)
        freq, kl = options / options.sum(), float(np.mean([e["option_kl_from_uniform"] for e in evals]))
        steps = [sum(e["lengths"]) for e in evals]
        row = {"mean_return": float(returns.mean()), "checkpoint_means": returns.mean(axis=1).tolist(),
               "returns": returns.tolist(), "option_frequencies": freq.tolist(), "option_kl_from_uniform": kl,
               "object_in_view": {name: float(np.average([e["object_in_view"][name] for e in evals], weights=steps))
                                  for name in evals[0]["object_in_view"]}}
        if first.game in REFERENCE_SCORES:
            runs = normalised(first.game, returns.mean(axis=1))[:, None]    # (runs, 1 game)
            iqm, ci = iqm_ci(runs)
            row.update(human_normalised_iqm=iqm, runs=len(runs), **({"ci95": ci} if len(runs) > 1 else {}))
        results[view] = row
        seen = np.sum([e["seen"] for e in evals], axis=0) / max(1, sum(sum(e["lengths"]) for e in evals))
        panels.append((view, seen, freq, kl))
    report = {"checkpoints": [str(Path(c).resolve()) for c in checkpoints], "game": first.game, "agent_step": first.step,
              "views": list(views),
              "updates": first.updates, "episodes": episodes, "seed": seed, "view": dataclasses.asdict(first.grid),
              "periphery": periphery, "results": results,
              "statistics": "human_normalised_iqm: IQM over the checkpoints (runs) of (mean score - random) / "
                            "(human - random); ci95: its stratified-bootstrap 95% CI over the runs (rliable, 2000 "
                            "resamples), given from 2 runs on"}
    (out / "metrics.json").write_text(json.dumps(report, indent=1))
    gaze_figure(panels, f"{first.game}: where each view looked, the checkpoint's motor policy (greedy games)",
                out / "gaze.png")
    return report


def print_report(report: dict) -> None:
    for view, row in report["results"].items():
        iqm = "" if "human_normalised_iqm" not in row else \
            f"  human-norm. IQM {cell(row['human_normalised_iqm'], row['ci95'], 3)} over {row['runs']} runs" if "ci95" in row \
            else f"  human-norm. {row['human_normalised_iqm']:.3f} (1 run: no CI; one checkpoint per seed gives one)"
        print(f"{view:20s} return {row['mean_return']:8.2f}{iqm}  KL from uniform {row['option_kl_from_uniform']:.2f}")


def add_eval_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", nargs="+", help="SUGARL-DQN or SUGARL-SAC checkpoints (agent.pt), one per training "
                        "seed, all of one family")
    parser.add_argument("--out", help="folder for metrics.json and gaze.png (default: eval/ beside the first "
                        "checkpoint's folder)")
    parser.add_argument("--episodes", type=int, default=10, help="greedy whole games per checkpoint and view")
    parser.add_argument("--seed", type=int, default=1000, help="seed of the games")
    parser.add_argument("--views", nargs="+", default=list(EVAL_VIEWS), choices=EVAL_VIEWS,
                        help="learned: the checkpoint's sensory head; the others scripted, with its motor policy")
    parser.add_argument("--periphery", type=int, default=0, help="the periphery the checkpoint was trained with (0: none)")


def periphery_of(config: Path | None, overrides: list[str] = ()) -> int:
    """The sim_bridge's atari_periphery in a launch config (a checkpoint does not hold it; 0 without one)."""
    if config is None:
        return 0
    from sugarl_ros.core.launch_config import load, parameters_of

    value = (parameters_of(load(str(config), list(overrides))[1], "sim_bridge") or {}).get("atari_periphery", 0)
    if not isinstance(value, int) or value < 0:
        raise ValueError(f"{config}: sim_bridge parameter atari_periphery must be an integer >= 0, got {value!r}")
    return value


def evaluation(checkpoints: list[str], args) -> int:
    """sugarl-eval of atari checkpoints (its arguments in `args`: --config gives the periphery)."""
    try:
        periphery = periphery_of(args.config, args.set)
    except ValueError as exc:
        print(f"sugarl-eval: {exc}", file=sys.stderr)
        return 2
    return eval_main(argparse.Namespace(checkpoint=checkpoints, out=args.out, episodes=args.episodes, seed=args.seed,
                                        views=list(args.views or EVAL_VIEWS), periphery=periphery), "sugarl-eval")


def eval_main(args: argparse.Namespace, prog: str = "sugarl-atari eval") -> int:
    """sugarl-atari eval (and sugarl-eval of an atari checkpoint); exit 2 on a bad checkpoint or option."""
    if args.episodes < 1:
        print(f"{prog}: --episodes must be >= 1", file=sys.stderr)
        return 2
    out = Path(args.out or Path(args.checkpoint[0]).resolve().parent.parent / "eval")
    try:
        report = evaluate_checkpoints(args.checkpoint, out, args.episodes, args.seed, tuple(args.views), args.periphery)
    except ValueError as exc:   # CheckpointError is one: it names the file and the reason
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    print_report(report)
    print(f"wrote {out / 'metrics.json'} and {out / 'gaze.png'}")
    return 0


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of a run that `train` and `sweep` share (all but the game, method and seed)."""
    parser.add_argument("--fovea", type=int, default=50, help="side of the foveal crop (the paper: 20, 30, 50)")
    parser.add_argument("--periphery", type=int, default=0, help="side of the low-resolution periphery (0: none; paper: 20)")
    parser.add_argument("--steps", type=int, default=1_000_000, help="agent steps of training (the paper: 1M)")
    parser.add_argument("--sensory-mode", default="absolute", choices=SENSORY_MODES,
                        help="absolute: a cell of the grid each step | relative: a move (the paper's 'rel' rows)")
    parser.add_argument("--agent-family", default=DEFAULT_FAMILY, choices=atari_families(),
                        help="dqn: SUGARL-DQN | sac: SUGARL-SAC (the launch configs' agent_family; its runs in a setting "
                             "of their own, fovea<F>..._sac)")
    parser.add_argument("--profile", default="ours", choices=PROFILES,
                        help="paper: the paper's observation, start, moves, scoring and numerics (README: the switches); "
                             "ours: the project's")
    parser.add_argument("--learning-starts", type=int, default=None, help="default: the family's share of --steps "
                        "(SUGARL-DQN 8%%, the paper's 80k of 1M; SUGARL-SAC 2%%, the reference's 20k)")
    parser.add_argument("--eps-steps", type=int, default=None, help="default: 10%% of --steps (the paper's 100k of 1M)")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: run one job per core)")
    parser.add_argument("--checkpoint-every", type=int, default=25_000, help="agent steps between checkpoints (agent.pt)")
    parser.add_argument("--out", default="runs/atari")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


TRAIN_OPTIONS = ("periphery", "steps", "sensory_mode", "agent_family", "profile", "learning_starts", "eps_steps",
                 "eval_episodes", "checkpoint_every")   # what each trial's train command takes from the sweep as it is


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """The grid of `sugarl-sweep --suite atari` (and `sugarl-atari sweep`): games x methods x fovea sizes x
    seeds, with `train`'s options for every trial."""
    parser.add_argument("--games", nargs="+", default=["boxing"])
    parser.add_argument("--methods", nargs="+", default=["sugarl"], choices=METHODS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--fovea", nargs="+", type=int, default=[50], help="sides of the foveal crop (the paper: 20 30 50)")
    train_options = argparse.ArgumentParser(add_help=False)
    add_run_arguments(train_options)
    for action in train_options._actions:   # train's own options, as train declares them
        if action.dest in TRAIN_OPTIONS:
            parser._add_action(action)


def sweep_trials(args: argparse.Namespace, storage: Path, cpus: int) -> list:
    """Every (game, method, fovea, seed) of the grid as a `sugarl_ros.core.sweep.Trial`: `train` in a process
    of its own with `cpus` threads, writing under `storage`; its config is what that run's config.json
    records. Every point is checked before any runs (ValueError names a bad one)."""
    from ale_py import roms

    unknown = [g for g in args.games if g not in roms.get_all_rom_ids()]
    if unknown:
        raise ValueError(f"unknown games {unknown}: ale-py has {', '.join(roms.get_all_rom_ids())}")
    trials = []
    for game in args.games:
        for method in args.methods:
            for fovea in args.fovea:
                for seed in args.seeds:
                    env_config, cfg = configs(method, game, fovea, args.periphery, args.steps, args.learning_starts,
                                              args.eps_steps, args.profile, args.sensory_mode, args.agent_family)
                    point = argparse.Namespace(game=game, method=method, fovea=fovea, seed=seed,
                                               **{k: getattr(args, k) for k in TRAIN_OPTIONS})
                    out = run_dir(storage, game, fovea, args.periphery, method, seed, args.profile, args.sensory_mode,
                                  args.agent_family)
                    command = [sys.executable, "-m", "sim_bridge.backends.atari_runs", "train", "--game", game,
                               "--method", method, "--seed", str(seed), "--fovea", str(fovea), "--threads", str(cpus),
                               "--out", str(storage), "--quiet"]
                    for name in TRAIN_OPTIONS:
                        if getattr(args, name) is not None:
                            command += [f"--{name.replace('_', '-')}", str(getattr(args, name))]
                    trials.append(Trial(key=str(out.relative_to(storage)), run_dir=out, command=tuple(command),
                                        config=run_config(point, env_config, cfg), steps=args.steps,
                                        kind=f"{out.parent.parent.name}/{method}",
                                        implied={**RECORD_IMPLIED, **{f"agent.{k}": v for k, v in type(cfg).IMPLIED.items()}}))
    return trials


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sugarl-atari", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train and evaluate one (game, method, seed)")
    t.add_argument("--game", default="boxing")
    t.add_argument("--method", default="sugarl", choices=METHODS)
    t.add_argument("--seed", type=int, default=0)
    add_run_arguments(t)
    t.add_argument("--resume", action="store_true",
                   help="continue the run's checkpoint (the replay refills); without it a rerun is a fresh run")
    s = sub.add_parser("summary", help="IQM tables of every evaluated run under OUT")
    s.add_argument("out", nargs="?", default="runs/atari")
    e = sub.add_parser("eval", help="a checkpoint's greedy games with its own view and the scripted ones")
    add_eval_arguments(e)
    args = parser.parse_args(argv)
    try:
        if args.command == "train":
            train(args)
        elif args.command == "eval":
            return eval_main(args)
        else:
            summary(Path(args.out))
    except ValueError as exc:
        print(f"sugarl-atari: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

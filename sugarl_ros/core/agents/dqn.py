"""SUGARL-DQN: the paper's Atari agent, Nature DQN with a motor and a sensory Q head.

- Q network: Nature DQN's conv stem (32 8x8/4, 64 4x4/2, 64 3x3/1, Linear 512) on the PVM of the
  canvases, shared by Q^o (one output per game action) and Q^s (one per sensory option); the joint
  value is Q^o(o, a^o) + Q^s(o, a^s), fitted to r_env + beta r_sugarl + gamma (max Q^o' + max Q^s') of
  a target network copied every `target_update` agent steps of the update schedule (`schedule_step`).
- Sensorimotor reward: inverse models (the same stem on o_t and o_t+1 side by side, softmax over the
  game's actions) trained by cross-entropy; r_sugarl = -(1 - p(a^o_t | o_t, o_t+1)) per sample (the
  paper's; `sugarl_reward: information`: max(0, p - f(a)), f the action's running frequency), from the
  model of the other fold (held out, as SUGARL-DrQ's), so a view earns what it shows, not what a model
  remembers (the reference code scores the batch it has just trained on).
- Exploration: epsilon-greedy, each head with its own coin (1.0 -> 0.01 over 100k steps); `coins: one`
  (the reference code's) draws one coin for both.
- Baselines: a scripted sensory policy (random, raster, static: `scripted.scripted_options`) with Q^o alone
  on the env reward; `single_policy`: one head over every (motor, sensory) pair, env reward only.

Numerics as SUGARL-DrQ's `convs` scope: with `bf16` (where the device computes it natively) the
convolutions run in bfloat16; the Linear layers, Q values, targets, r_sugarl and losses are float32.
"""
from __future__ import annotations

import os
from dataclasses import asdict

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from sugarl_ros.core import checkpoints
from sugarl_ros.core.agents.base import AgentFamily
from sugarl_ros.core.agents.networks import native_bf16
from sugarl_ros.core.agents.sugarl import fold_order, sugarl_reward_discrete
from sugarl_ros.core.checkpoints import CheckpointError
from sugarl_ros.core.config import DqnConfig
from sugarl_ros.core.fovea import STAY, FoveaGrid
from sugarl_ros.core.scripted import scripted_options
from sugarl_ros.core.spaces import Discrete, Spaces
from sugarl_ros.core.pvm import fuse
from sugarl_ros.core.replay import Batch, ReplayBuffer

DQN_FORMAT = "sugarl_ros.core.agents.dqn/1"
DQN_ACTING_FORMAT = "sugarl_ros.core.agents.dqn/acting-1"   # the Q network only (SugarlDqnAgent.save_acting)
HELDOUT_EMA = 0.01
# the config fields that change what an observation means to the Q network (not just its shape)
OBSERVATION_FIELDS = ("pvm_mode", "frame_stack", "single_policy")


def epsilon(step: int, cfg: DqnConfig) -> float:
    """Linear schedule eps_start -> eps_end over eps_steps agent steps, then flat."""
    return cfg.eps_end + (cfg.eps_start - cfg.eps_end) * max(0.0, 1.0 - step / cfg.eps_steps)


def pvm_channels(channels: int, cfg: DqnConfig) -> int:
    """Channels of a PVM observation (the networks' input): one frame's for `max`, B frames' for `stack`."""
    return channels * (1 if cfg.pvm_mode == "max" else cfg.frame_stack)


class NatureStem(nn.Module):
    """Nature DQN's conv stack (32 8x8/4, 64 4x4/2, 64 3x3/1) and Linear 512, ReLU after each, for a square
    input. With `bf16` the convolutions and the Linear run in bfloat16 (autocast: float32 weights, float32
    accumulation; 1.5x faster at batch 32 on an AVX512-BF16 CPU, bench/dqn_update.py); the features and everything after them
    are float32."""

    width = 512

    def __init__(self, channels: int, size: int, bf16: bool = False) -> None:
        super().__init__()
        self.bf16 = bf16
        self.convs = nn.Sequential(nn.Conv2d(channels, 32, 8, stride=4), nn.ReLU(), nn.Conv2d(32, 64, 4, stride=2),
                                   nn.ReLU(), nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            flat = self.convs(torch.zeros(1, channels, size, size)).shape[1]   # 3136 at 84x84
        self.fc = nn.Sequential(nn.Linear(flat, self.width), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            features = self.fc(self.convs(x))
        return features.float()


class QNetwork(nn.Module):
    """The stem and its heads: (Q^o (N, motor), Q^s (N, sensory)), or one joint head (N, motor x sensory)."""

    def __init__(self, channels: int, size: int, motor: int, sensory: int, joint: bool = False, bf16: bool = False) -> None:
        super().__init__()
        self.stem = NatureStem(channels, size, bf16)
        self.motor_head = nn.Linear(NatureStem.width, motor * sensory if joint else motor)
        self.sensory_head = None if joint else nn.Linear(NatureStem.width, sensory)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        h = self.stem(x)
        return self.motor_head(h), None if self.sensory_head is None else self.sensory_head(h)


class InverseClassifier(nn.Module):
    """u(o_t, o_t+1) -> logits over the game's actions: the stem on (o_t+1 - o_t, o_t+1) with `difference`
    (the motion as channels of its own), else on the pair (o_t, o_t+1) (the paper's)."""

    def __init__(self, channels: int, size: int, motor: int, bf16: bool = False, difference: bool = False) -> None:
        super().__init__()
        self.difference = difference
        self.stem = NatureStem(2 * channels, size, bf16)
        self.head = nn.Linear(NatureStem.width, motor)

    def inputs(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """The stem's input (N, 2C, H, W) of a transition batch."""
        return torch.cat([next_obs - obs if self.difference else obs, next_obs], dim=1)

    def classify(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.head(self.stem(inputs))

    def forward(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        return self.classify(self.inputs(obs, next_obs))


class FovealAgent:
    """What SUGARL's discrete-action Atari agents share (SUGARL-DQN, SUGARL-SAC): the scalars, counters, RNG
    and blind guess this constructor sets, the replay of single canvases, the PVM input, the update schedule
    (`updates_due`, `schedule_step`, `skip_due`), the inverse models' update and scoring of r_sugarl
    (`update_inverse`), the update's stages (`update`) and the checkpoints. A subclass's constructor calls
    this one, then builds its networks (with `inverse` and `inverse_opt`); it defines `act`, `learn`,
    `copy_targets` and `schedule_metrics`, and its checkpoint attributes."""

    def __init__(self, motor: int, grid: FoveaGrid, channels: int, cfg, game: str, device: str | None, seed: int,
                 backend: str) -> None:
        self.cfg, self.grid, self.game, self.backend = cfg, grid, game, backend
        self.intrinsics = None   # a screen: no camera model
        self.motor, self.channels, self.seed = int(motor), int(channels), int(seed)
        self.sensory = grid.options
        self.beta = cfg.beta_for(game)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.bf16 = cfg.bf16 and native_bf16(self.device)
        self.rng = np.random.default_rng(seed + 2)
        self.motor_rng = np.random.default_rng(seed + 3)   # motor_policy random's own draws: an evaluation re-seeds it
        self.step = 0            # agent steps taken (explore=True acts)
        self.updates = 0         # updates of the inverse models (and of the learner once learning started)
        self.q_updates = 0
        self.skipped = 0         # updates the schedule passed over while a resumed run's empty replay refilled
        self._last_copy = 0      # schedule_step // target_update at the last target copy
        self.action_freq = torch.full((motor,), 1.0 / motor, device=self.device)   # running marginal: the blind guess
        self.heldout_error = float("nan")   # running 1 - p(a | o, o') of the scoring models on held-out samples

    def inverse_models(self, inputs: int) -> nn.ModuleList:
        """The inverse models over `inputs` PVM channels: two cross-fitted ones with held-out scoring, else one."""
        return nn.ModuleList([InverseClassifier(inputs, self.grid.frame, self.motor, self.bf16,
                                                self.cfg.inverse_frames == "difference")
                              for _ in range(2 if self.cfg.sugarl_heldout else 1)]).to(self.device)

    def scripted(self, motor: int, sensory: int, episode_step: int) -> tuple[int, int]:
        """The action a step takes after its learned heads chose (motor, sensory): a scripted sensory policy's
        option in place of the sensory head's, and with motor_policy random (the learning-to-look diagnostic:
        the crop's head alone is learned) a uniform game action."""
        if self.cfg.sensory_policy != "learned":
            sensory = int(scripted_options(self.cfg.sensory_policy, self.grid, episode_step, self.rng))
        if self.cfg.motor_policy == "random":
            motor = int(self.motor_rng.integers(self.motor))
        return motor, sensory

    def replay(self, seed: int | None = None) -> ReplayBuffer:
        """The replay this agent learns from (single canvases; motor and sensory options stored as numbers)."""
        cfg = self.cfg
        return ReplayBuffer(cfg.replay_size, (self.grid.frame, self.grid.frame), 1, sensory_dim=1,
                            frame_stack=cfg.frame_stack, n_step=1, seed=seed, batch_size=cfg.batch_size,
                            channels=self.channels)

    def prep(self, fused: torch.Tensor) -> torch.Tensor:
        """uint8 PVM observations (N, C', H, W) -> the networks' float input in [0, 1]."""
        return fused.to(self.device).float() / 255.0

    def prep_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 frames (N, B, C, H, W), oldest first (a replay batch's windows) -> fused, prepped input."""
        return self.prep(fuse(frames, self.cfg.pvm_mode))

    def updates_due(self) -> int:
        """Updates owed at the current step: one every `update_every` agent steps once the replay holds a
        batch (the inverse models from then on; Q from `learning_starts`). Counted, so that a trainer that
        ingests many steps at once (a bag) owes all of them. Skipped updates (`skip_due`) are not owed."""
        return max(0, (self.step - self.cfg.batch_size) // self.cfg.update_every - self.updates - self.skipped)

    def skip_due(self) -> None:
        """Pass over the updates owed now (a resumed run whose replay refills: learning from a few fresh
        transitions would overfit them). The schedule goes on as if they were run: Q's start and the
        target copies stay on their agent steps."""
        self.skipped += self.updates_due()

    def inputs(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(o_t, o_t+1 prepped, motor (N,) long, sensory (N,) long) of a one-step batch."""
        if batch.rewards.shape[1] != 1:
            raise ValueError(f"{self.TITLE} learns one-step targets; the batch holds {batch.rewards.shape[1]}-step windows")
        obs = self.prep_frames(torch.from_numpy(batch.gather_frames(batch.obs_slots)))
        next_obs = self.prep_frames(torch.from_numpy(batch.gather_frames(batch.next_slots)))
        motor = torch.as_tensor(batch.motor[:, 0], device=self.device).long()
        sensory = torch.as_tensor(batch.sensory[:, 0], device=self.device).long()
        return obs, next_obs, motor, sensory

    def update_inverse(self, batch: Batch, obs: torch.Tensor, next_obs: torch.Tensor,
                       motor: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Train the inverse models (model k on fold k) and score every sample with the model that did not
        train on it (one model without held-out scoring: the logits of its training forward, before its
        step, as the reference's): returns r_sugarl (N,) and the training loss, the held-out error 1 - p(a)
        and the blind guess's (the running action frequencies, which see no image) on the same samples.

        r_sugarl is -(1 - p(a | o, o')) (the paper's; never positive: with a lost life ending the episode, a
        short episode collects less of it), or with `sugarl_reward: information` max(0, p(a | o, o') -
        f(a)), f the blind guess's frequency of a (before this batch updates it, as the blind error): what
        the views show of the action beyond its base rate. Never negative, so ending an episode early saves
        nothing; the clamp keeps the upside of the models' noise, so even a view that shows nothing earns a
        little on average, which pays a little for playing on."""
        n = len(motor)
        crossfit = len(self.inverse) == 2 and batch.fold is not None
        fold = torch.as_tensor(batch.fold if crossfit else np.zeros(n, np.int64), device=self.device).long()
        order, shares = fold_order(fold, crossfit)
        inputs = self.inverse[0].inputs(obs, next_obs)   # every model reads the same input: built once
        actions = motor
        if order is not None:   # in fold order, each model's share is a view
            inputs, actions = inputs[order], motor[order]
        loss = torch.zeros((), device=self.device)
        r = torch.zeros(n, device=self.device)   # in fold order
        for k, mine, scored in shares:
            model = self.inverse[k]
            logits = model.classify(inputs[mine]) if mine.stop > mine.start else None
            if logits is not None:
                loss = loss + F.cross_entropy(logits, actions[mine], reduction="sum") / n
            if not crossfit:   # one model trains on and scores every sample: its training forward's logits score them
                r = sugarl_reward_discrete(logits.detach(), actions)
            elif scored.stop > scored.start:
                with torch.no_grad():
                    r[scored] = sugarl_reward_discrete(model.classify(inputs[scored]), actions[scored])
        if order is not None:   # back to the batch's order
            r = torch.empty_like(r).index_copy_(0, order, r)
        self.inverse_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.inverse_opt.step()
        heldout = float(-r.mean())
        blind = float(1.0 - self.action_freq[motor].mean())
        if self.cfg.sugarl_reward == "information":   # what the view tells of a^o beyond its frequency: >= 0
            r = (r + 1.0 - self.action_freq[motor]).clamp(min=0.0)
        self.heldout_error = heldout if self.heldout_error != self.heldout_error else \
            self.heldout_error + HELDOUT_EMA * (heldout - self.heldout_error)
        self.action_freq.lerp_(torch.bincount(motor, minlength=self.motor).float() / n, HELDOUT_EMA)
        metrics = {"inverse_loss": float(loss.detach()), "r_sugarl": float(r.mean()), "inverse_blind_error": blind}
        metrics["inverse_heldout_error" if len(self.inverse) == 2 else "inverse_own_error"] = heldout
        return r, metrics

    def update(self, batch: Batch) -> dict[str, float]:
        """One update: the inverse models always (r_sugarl); the learner (`learn`) once the update's schedule
        step reaches `learning_starts`; then the target copy (`copy_targets`) when a `target_update`
        boundary was passed. Returns the metrics of each stage and `schedule_metrics`."""
        obs, next_obs, motor, sensory = self.inputs(batch)
        metrics: dict[str, float] = {}
        due_at = self.schedule_step
        r_sugarl = torch.zeros(len(motor), device=self.device)
        if self.cfg.uses_sugarl:
            r_sugarl, metrics = self.update_inverse(batch, obs, next_obs, motor)
        if due_at >= self.cfg.learning_starts:
            metrics.update(self.learn(batch, obs, next_obs, motor, sensory, r_sugarl))
        self.updates += 1
        if due_at // self.cfg.target_update > self._last_copy:
            self.copy_targets()
            self._last_copy = due_at // self.cfg.target_update
        metrics.update(self.schedule_metrics(due_at))
        return metrics

    def reward(self, batch: Batch, r_sugarl: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The reward of a target (N,): r_env (clipped to its sign with `clip_reward`, weighted by
        `env_reward_weight`) + beta r_sugarl where r_sugarl trains the sensory head; and the bootstrap mask
        (N,): 0 at a true terminal (a time limit bootstraps)."""
        reward = torch.as_tensor(batch.rewards[:, 0], device=self.device).float()
        if self.cfg.clip_reward:
            reward = torch.sign(reward)
        reward = self.cfg.env_reward_weight * reward
        if self.cfg.uses_sugarl:
            reward = reward + self.beta * r_sugarl
        return reward, torch.as_tensor(batch.bootstrap, device=self.device).float()

    @property
    def schedule_step(self) -> int:
        """The agent step at which the next update falls due on the schedule (`updates_due`). Q's start and
        the target copies follow it, not `step`: a trainer that ingests a bag runs all of its updates at
        one `step`, and they must still copy the target every `target_update` steps of the schedule."""
        return self.cfg.batch_size + (self.updates + self.skipped + 1) * self.cfg.update_every

    # --- checkpoints: every family's format from the class attributes below ---------------------------
    TITLE = ""                  # the family's name in errors (SUGARL-DQN)
    FORMAT = ""                 # the full checkpoint's format id
    ACTING_FORMAT = ""          # the acting weights' format id
    ACTING_MODULES: tuple[str, ...] = ()   # what a policy needs (the acting weights hold these)
    ACTING_WHAT = ""            # what they are, in errors (the Q network)
    OBSERVATION_FIELDS: tuple[str, ...] = ()   # config fields that change what an observation means to them
    config_type: type = object

    def header(self) -> dict:
        """What both kinds of checkpoint hold besides weights: the config, the view and the counters."""
        return {"config": asdict(self.cfg), "grid": asdict(self.grid), "motor": self.motor, "channels": self.channels,
                "game": self.game, "backend": self.backend, "step": self.step, "updates": self.updates}

    def extra_state(self) -> dict:
        """A family's own state beyond modules, optimisers and counters (restored by `restore_extra`)."""
        return {}

    def restore_extra(self, state: dict) -> None:
        pass

    def state_dict(self) -> dict:
        state = {name: getattr(self, name).state_dict() for name in self.MODULES + self.OPTIMISERS}
        state.update(self.header(), seed=self.seed, q_updates=self.q_updates, skipped=self.skipped,
                     last_copy=self._last_copy, action_freq=self.action_freq.cpu(), heldout_error=self.heldout_error,
                     rng=self.rng.bit_generator.state, motor_rng=self.motor_rng.bit_generator.state, format=self.FORMAT,
                     **self.extra_state())
        return state

    def save(self, path: str | os.PathLike, replay: ReplayBuffer | None = None) -> None:
        """Write a checkpoint atomically (what a resumed run needs: modules, optimisers, counters, RNG; with
        `replay`, its sampling RNG, the frames being rebuilt from the bags)."""
        state = self.state_dict()
        if replay is not None:
            state["replay_rng"] = replay.rng.bit_generator.state
        checkpoints.write(state, path)

    def save_acting(self, path: str | os.PathLike) -> None:
        """Write the acting weights (`ACTING_MODULES`, what a policy needs) atomically: what the trainer
        publishes between checkpoints (`load_acting` reads them, `load` refuses them)."""
        checkpoints.write({**{m: getattr(self, m).state_dict() for m in self.ACTING_MODULES}, **self.header(),
                           "format": self.ACTING_FORMAT}, path)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | None = None, replay: ReplayBuffer | None = None):
        """Rebuild an agent from its checkpoint (with `replay`, its sampling RNG too); CheckpointError names
        the file and the reason."""
        path = os.fspath(path)
        state = checkpoints.read(path, cls.FORMAT, cls.ACTING_FORMAT, what=cls.ACTING_WHAT)
        try:
            config = {**cls.config_type.IMPLIED, **state["config"]}   # what a checkpoint of before a field meant
            agent = cls(state["motor"], FoveaGrid(**state["grid"]), state["channels"], cls.config_type(**config),
                        state["game"], device, state["seed"], state.get("backend", "atari"))
            for name in cls.MODULES + cls.OPTIMISERS:
                getattr(agent, name).load_state_dict(state[name])
            agent.rng.bit_generator.state = state["rng"]
            if "motor_rng" in state:   # not in checkpoints written before it existed
                agent.motor_rng.bit_generator.state = state["motor_rng"]
            agent.action_freq = state["action_freq"].to(agent.device)
            agent.step, agent.updates, agent.q_updates = int(state["step"]), int(state["updates"]), int(state["q_updates"])
            agent.skipped = int(state.get("skipped", 0))   # not in checkpoints written before it existed
            agent._last_copy, agent.heldout_error = int(state["last_copy"]), float(state["heldout_error"])
            agent.restore_extra(state)
            if replay is not None and "replay_rng" in state:
                replay.rng.bit_generator.state = state["replay_rng"]
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"checkpoint {path} does not match a {cls.TITLE} agent: {exc!r}") from exc
        return agent

    def load_acting(self, path: str | os.PathLike) -> int:
        """Load the acting modules of a checkpoint or of acting weights into this agent, leaving its counters,
        RNG and learning modules alone (a policy's hot reload); returns the checkpoint's agent step.
        CheckpointError names the file and the reason (another game, view or observation); the agent is
        then unchanged."""
        path = os.fspath(path)
        state = checkpoints.read(path, self.FORMAT, self.ACTING_FORMAT, accept_acting=True)
        try:
            differ = checkpoints.differences(state["config"], self.cfg, self.OBSERVATION_FIELDS)
            differ += [f"{k} {state[k]!r} (this agent: {getattr(self, k)!r})" for k in ("game", "motor", "channels")
                       if state[k] != getattr(self, k)]
            if not self.grid.matches(FoveaGrid(**state["grid"])):   # a view saved before a field existed has its default
                differ.append(f"view {FoveaGrid(**state['grid'])} (this agent: {self.grid})")
            if differ:
                raise CheckpointError(f"checkpoint {path} was trained for other observations or actions: {', '.join(differ)}")
            checkpoints.load_all_or_none({m: getattr(self, m) for m in self.ACTING_MODULES}, state)
        except (KeyError, TypeError, RuntimeError) as exc:
            raise CheckpointError(f"checkpoint {path} does not match the agent: {exc}") from exc
        return int(state.get("step", 0))


class SugarlDqnAgent(FovealAgent):
    """Acts and learns; every hyperparameter in DqnConfig.

    `act` (explore=True) is one agent step: it advances `step`, which drives epsilon, the update schedule
    (`updates_due`) and the target copies. `update(batch)` is one SUGARL-DQN update: `update_inverse`
    (r_sugarl), `update_q`, then the target copy when one is due.
    """

    family_name = "dqn"   # its entry in sugarl_ros.core.agents.FAMILIES

    MODULES = ("q", "q_target", "inverse")
    OPTIMISERS = ("q_opt", "inverse_opt")
    TITLE, FORMAT, ACTING_FORMAT, ACTING_MODULES, ACTING_WHAT = "SUGARL-DQN", DQN_FORMAT, DQN_ACTING_FORMAT, ("q",), "the Q network"
    OBSERVATION_FIELDS, config_type = OBSERVATION_FIELDS, DqnConfig

    def __init__(self, motor: int, grid: FoveaGrid, channels: int = 1, cfg: DqnConfig = DqnConfig(),
                 game: str = "boxing", device: str | None = None, seed: int = 0, backend: str = "atari") -> None:
        super().__init__(motor, grid, channels, cfg, game, device, seed, backend)
        inputs = pvm_channels(channels, cfg)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.q = QNetwork(inputs, grid.frame, motor, self.sensory, cfg.single_policy, self.bf16).to(self.device)
            self.q_target = QNetwork(inputs, grid.frame, motor, self.sensory, cfg.single_policy, self.bf16).to(self.device)
            self.inverse = self.inverse_models(inputs)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr, fused=True)   # one kernel, not a loop
        self.inverse_opt = torch.optim.Adam(self.inverse.parameters(), lr=cfg.lr, fused=True)

    # --- acting -------------------------------------------------------------------------------
    @property
    def epsilon(self) -> float:
        return epsilon(self.step, self.cfg)

    @torch.no_grad()
    def greedy(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Greedy (motor, sensory) options for prepped inputs (N, ...)."""
        q_motor, q_sensory = self.q(x)
        if self.cfg.single_policy:
            joint = q_motor.argmax(dim=1)
            return joint // self.sensory, joint % self.sensory
        return q_motor.argmax(dim=1), q_sensory.argmax(dim=1)

    def act(self, obs: np.ndarray, explore: bool = True, episode_step: int = 0) -> tuple[int, int]:
        """(motor action, sensory option) for one PVM observation (C', H, W) uint8 (`PVMBuffer.observation`)."""
        motor, sensory = (int(v[0]) for v in self.greedy(self.prep(torch.as_tensor(obs)[None])))
        if explore:
            eps = self.epsilon
            if self.cfg.single_policy or self.cfg.coins == "one":   # one coin: the joint action at random
                if self.rng.random() < eps:
                    motor, sensory = int(self.rng.integers(self.motor)), int(self.rng.integers(self.sensory))
            else:
                if self.rng.random() < eps:
                    motor = int(self.rng.integers(self.motor))
                if self.rng.random() < eps:
                    sensory = int(self.rng.integers(self.sensory))
            self.step += 1
        return self.scripted(motor, sensory, episode_step)

    # --- learning -------------------------------------------------------------------------------
    def target(self, batch: Batch, r_sugarl: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """r_env + beta r_sugarl + gamma (max Q^o' + max Q^s') of the target network (N,), zero bootstrap at a
        true terminal (a time limit bootstraps). A scripted view: r_env + gamma max Q^o'; single policy:
        r_env + gamma max Q'(joint)."""
        with torch.no_grad():
            q_motor, q_sensory = self.q_target(next_obs)
            future = q_motor.max(dim=1).values
            if self.cfg.sensory_policy == "learned" and not self.cfg.single_policy:
                future = future + q_sensory.max(dim=1).values
            reward, boot = self.reward(batch, r_sugarl)
            return reward + self.cfg.gamma * boot * future

    def q_values(self, obs: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor) -> torch.Tensor:
        """Q(o, a^o, a^s) (N,) of the online network: Q^o + Q^s (Q^o alone for a scripted view, and where a
        step took no sensory option, STAY: a recording where nobody moved the crop off the grid)."""
        q_motor, q_sensory = self.q(obs)
        took = sensory != STAY
        if self.cfg.single_policy:
            return q_motor.gather(1, (motor * self.sensory + sensory.clamp(min=0))[:, None])[:, 0]
        value = q_motor.gather(1, motor[:, None])[:, 0]
        if self.cfg.sensory_policy == "learned":
            value = value + torch.where(took, q_sensory.gather(1, sensory.clamp(min=0)[:, None])[:, 0], 0.0)
        return value

    def update_q(self, obs: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
        q = self.q_values(obs, motor, sensory)
        if self.cfg.single_policy:   # a step without a sensory option has no joint action to fit
            took = sensory != STAY
            q, target = q[took], target[took]
        loss = F.mse_loss(q, target) if len(q) else q.sum()
        self.q_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.q_opt.step()
        self.q_updates += 1
        return {"td_loss": float(loss.detach()), "q": float(q.detach().mean()), "target": float(target.mean())}

    def learn(self, batch: Batch, obs: torch.Tensor, next_obs: torch.Tensor, motor: torch.Tensor,
              sensory: torch.Tensor, r_sugarl: torch.Tensor) -> dict[str, float]:
        """SUGARL-DQN's learner step (`FovealAgent.update`): Q fitted to its target."""
        return self.update_q(obs, motor, sensory, self.target(batch, r_sugarl, next_obs))

    def copy_targets(self) -> None:
        self.q_target.load_state_dict(self.q.state_dict())

    def schedule_metrics(self, due_at: int) -> dict[str, float]:
        return {"epsilon": epsilon(due_at, self.cfg)}


def load_dqn(path: str | os.PathLike, device: str | None = None, replay: ReplayBuffer | None = None) -> SugarlDqnAgent:
    """Rebuild a SUGARL-DQN agent from its checkpoint (`FovealAgent.load`)."""
    return SugarlDqnAgent.load(path, device, replay)


def load_acting_weights(agent: SugarlDqnAgent, path: str | os.PathLike) -> int:
    """Load the Q network of a checkpoint or of acting weights into `agent` (`FovealAgent.load_acting`)."""
    return agent.load_acting(path)


class DqnFamily(AgentFamily):
    """SUGARL-DQN as a registered family: discrete motor actions and sensory options on a foveal view."""

    name, title, config_type, default_backend, agent_type = "dqn", "SUGARL-DQN", DqnConfig, "atari", SugarlDqnAgent
    formats = (DQN_FORMAT, DQN_ACTING_FORMAT)
    update_fields = ("update", "agent_step", "wall_s", "td_loss", "q", "target", "inverse_loss", "inverse_heldout_error",
                     "inverse_own_error", "inverse_blind_error", "r_sugarl", "epsilon", "updates_per_s")
    plot_panels = (({"td_loss": "TD"}, "TD loss"), ({"q": "Q(o, a)", "target": "target"}, "Q values (batch mean)"),
                   ({"inverse_heldout_error": "held-out", "inverse_own_error": "own samples",
                     "inverse_blind_error": "blind guess"}, "inverse model: 1 - p(a)"),
                   ({"r_sugarl": "r_sugarl"}, "r_sugarl (batch mean)"))

    def check(self, cfg: DqnConfig, spaces: Spaces) -> None:
        if not (isinstance(spaces.motor, Discrete) and isinstance(spaces.sensory, Discrete) and spaces.view is not None):
            raise ValueError(f"agent_family {self.name} ({self.title}) needs discrete motor actions and the sensory options "
                             f"of a foveal view; backend {spaces.backend}'s are {spaces.motor.describe()} and "
                             f"{spaces.sensory.describe()}")
        needs = {"raster": "absolute", "static": "relative"}.get(cfg.sensory_policy)
        if needs and spaces.view.mode != needs:
            raise ValueError(f"parameter {self.name}_sensory_policy {cfg.sensory_policy} needs the {needs} sensory mode, "
                             f"backend {spaces.backend}'s view is {spaces.view.mode}")

    def build(self, cfg: DqnConfig, spaces: Spaces, device: str | None, seed: int, intrinsics=None) -> FovealAgent:
        return self.agent_type(spaces.motor.n, spaces.view, spaces.channels, cfg, spaces.task, device, seed, spaces.backend)

    def replay(self, agent: "SugarlDqnAgent", seed: int | None) -> ReplayBuffer:
        return agent.replay(seed=seed)

    def load(self, path, device: str | None = None, replay=None) -> FovealAgent:
        return self.agent_type.load(path, device, replay)

    def load_acting(self, agent: FovealAgent, path) -> int:
        return agent.load_acting(path)

    def spaces_of(self, agent: "SugarlDqnAgent") -> Spaces:
        return Spaces(agent.backend, Discrete(agent.motor), Discrete(agent.grid.options), agent.channels, agent.grid.frame,
                      agent.game, view=agent.grid)

    def check_observation(self, cfg: DqnConfig, spaces: Spaces, shape: tuple[int, ...]) -> None:
        want = (pvm_channels(spaces.channels, cfg), spaces.size, spaces.size)
        if tuple(shape) != want:
            raise ValueError(f"the observation is {shape[0]}x{shape[-1]}x{shape[-2]} (channels x width x height), the view's "
                             f"{want[0]}x{want[2]}x{want[1]} (the backend's frame size and channels, {self.name}_pvm_mode, "
                             f"{self.name}_frame_stack)")

    def first_update(self, cfg: DqnConfig) -> int:
        """Once a batch is stored: its inverse models learn before Q does (`learning_starts`)."""
        return cfg.batch_size + cfg.update_every

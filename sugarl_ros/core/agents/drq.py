"""SUGARL-DrQ: DrQ-v2 with a motor and a sensory policy, a factored critic and the sensorimotor reward.

- Encoder: DrQ-v2's conv stack shared by the actor and the critic (trained by the critic's loss).
- Actor: one trunk, a motor head and a sensory head (each its own MLP, tanh means).
- Critic: the paper's factored Q(o, a^o, a^s) = Q^o(o, a^o) + Q^s(o, a^s), twin copies of each head,
  one target network (tau). Joint learning fits Q^o + Q^s to one target r_env + beta r_sugarl + ...;
  without it Q^o fits r_env and Q^s fits beta r_sugarl, and each policy climbs only its own head.
- Sensorimotor reward: an inverse-dynamics model u(o_t, o_{t+1}) -> a^o_t trained by L2; per sample
  r_sugarl = -mean squared prediction error.
- Exploration exactly as DrQ-v2: uniform actions before `learning_starts`, then mean + N(0, std^2)
  unclipped when acting; the std_clip applies to the target-policy noise in the TD target and the
  actor loss; the clamp to [-1, 1] passes gradients straight through.

The networks and their numerics are `networks.py`; targets, r_sugarl, losses and the optimisers'
state are float32 whatever precision the networks run in. The sensory action is continuous of any
size (the 5-DoF camera's 5); a scripted camera (`scripted.camera_actions`) may replace it.
"""
from __future__ import annotations

import os
from dataclasses import asdict

import numpy as np
import torch
import torch.nn.functional as F

from sugarl_ros.core import checkpoints
from sugarl_ros.core.agents.base import AgentFamily
from sugarl_ros.core.agents.networks import (Actor, Critic, Encoder, InverseModels, LSTMEncoder, frozen, native_bf16,
                                             weight_init)
from sugarl_ros.core.agents.sugarl import fold_pairs, prediction_error, sugarl_reward
from sugarl_ros.core.camera import SENSORY_DIM
from sugarl_ros.core.checkpoints import CheckpointError
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.pvm import fuse, rotate_into
from sugarl_ros.core.replay import Batch
from sugarl_ros.core.scripted import camera_actions
from sugarl_ros.core.spaces import Box, Spaces

CHECKPOINT_FORMAT = "sugarl_ros.core.agents.drq/3"
ACTING_FORMAT = "sugarl_ros.core.agents.drq/acting-1"   # encoder + actor only (SugarlAgent.save_acting)
# the ids written before the agent moved to core/agents/drq.py: read as the new ones
OLD_FORMATS = {"sugarl_ros.core.agent/3": CHECKPOINT_FORMAT, "sugarl_ros.core.agent/acting-1": ACTING_FORMAT}


# --- pure functions ------------------------------------------------------------------------------
def std_schedule(step: int, cfg: AgentConfig) -> float:
    """Exploration std: linear from std_start at step 0 to std_end at std_steps (DrQ-v2's schedule, which
    also counts the uniform warm-up steps)."""
    mix = min(max(step / cfg.std_steps, 0.0), 1.0)
    return cfg.std_start + mix * (cfg.std_end - cfg.std_start)


def random_shift(x: torch.Tensor, pad: int, generator: torch.Generator | None = None, shared: bool = True) -> torch.Tensor:
    """DrQ random shift: replicate-pad by `pad`, crop back at a random integer offset per sample.

    x (N,C,H,W), or (K,N,C,H,W): K observations of each of N samples, which share the sample's shift
    when `shared` (e.g. the observations of an n-step window, kept aligned) or are shifted
    independently (DrQ-v2's o_t and o_{t+n}). Any dtype. DrQ-v2 does this with bilinear grid_sample at
    integer offsets, which is exactly this crop. It is one gather (no padded copy) whose result is
    channels_last: in memory (K,N,H,W,C), so x[k] and x[1:].flatten(0, 1) are channels_last views.
    """
    single = x.dim() == 4
    if single:
        x = x[None]
    k, n, _, h, w = x.shape
    offsets = torch.randint(-pad, pad + 1, (1 if shared else k, n, 2), generator=generator).to(x.device).expand(k, n, 2)
    rows = (torch.arange(h, device=x.device) + offsets[..., :1]).clamp_(0, h - 1)   # (K,N,H)
    cols = (torch.arange(w, device=x.device) + offsets[..., 1:]).clamp_(0, w - 1)   # (K,N,W)
    knhwc = x.permute(0, 1, 3, 4, 2)
    out = knhwc[torch.arange(k, device=x.device)[:, None, None, None], torch.arange(n, device=x.device)[None, :, None, None],
                rows[:, :, :, None], cols[:, :, None, :]].permute(0, 1, 4, 2, 3)
    return out[0] if single else out


def clamp_straight_through(x: torch.Tensor, low: float = -1.0, high: float = 1.0) -> torch.Tensor:
    """Clamp values; the gradient passes straight through (DrQ-v2's TruncatedNormal._clamp)."""
    return x - x.detach() + x.detach().clamp(low, high)


def noisy_action(mean: torch.Tensor, std: float, clip: float | None, generator: torch.Generator | None = None,
                 ) -> torch.Tensor:
    """mean + N(0, std^2) noise (clipped to +-clip when given), clamped into [-1, 1] straight-through."""
    noise = torch.randn(mean.shape, generator=generator).to(mean.device) * std
    if clip is not None:
        noise = noise.clamp(-clip, clip)
    return clamp_straight_through(mean + noise, -1.0 + 1e-6, 1.0 - 1e-6)


def nstep_return(rewards: torch.Tensor, mask: torch.Tensor, gamma: float) -> torch.Tensor:
    """sum_k gamma^k r_{t+k} over the steps inside the episode; rewards and mask (N, n)."""
    powers = gamma ** torch.arange(rewards.shape[1], device=rewards.device, dtype=torch.float32)
    return (rewards.float() * mask.float() * powers).sum(dim=1)


# --- the agent -----------------------------------------------------------------------------------
class SugarlAgent:
    """Acts and learns; every hyperparameter in AgentConfig.

    `act` (explore=True) is one agent step: it advances `step`, which drives the warm-up, the std
    schedule and the update schedule (`updates_due`). `update(batch)` is one SUGARL-DrQ update:
    `update_inverse`, `update_critic`, `update_actor`, then the soft target update.
    """

    family_name = "drq"   # its entry in sugarl_ros.core.agents.FAMILIES

    MODULES = ("encoder", "actor", "critic", "critic_target", "inverse")
    OPTIMISERS = ("encoder_opt", "actor_opt", "critic_opt", "inverse_opt")

    def __init__(self, motor_dim: int, image_size: int, cfg: AgentConfig = AgentConfig(), task: str = "Lift",
                 device: str | None = None, intrinsics: np.ndarray | None = None, action_repeat: int = 2,
                 seed: int = 0, sensory_dim: int = SENSORY_DIM, backend: str = "robosuite", channels: int = 3) -> None:
        self.cfg, self.task, self.motor_dim, self.image_size = cfg, task, motor_dim, image_size
        self.sensory_dim, self.backend = int(sensory_dim), backend
        self.channels = int(channels)   # of one frame (3: an RGB camera; a 2D backend's frame history: more)
        self.action_repeat, self.seed = action_repeat, seed
        self.intrinsics = None if intrinsics is None else np.asarray(intrinsics, np.float64)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.bf16 = cfg.bf16 and native_bf16(self.device)   # bf16 convolutions where they are fast
        self.bf16_hidden = self.bf16 and cfg.bf16_scope == "all_but_outputs"   # and the trunks and hidden MLP layers
        self.beta = cfg.beta_for(task, action_repeat)
        if cfg.motor_policy == "random" and len(cfg.random_motor_scale) != motor_dim:
            raise ValueError(f"random_motor_scale has {len(cfg.random_motor_scale)} amplitudes, the motor action {motor_dim} "
                             "dimensions")
        self._motor_scale = np.asarray(cfg.random_motor_scale, np.float32) if cfg.motor_policy == "random" else None
        self._held_motor: np.ndarray | None = None   # the random motor policy's current action (random_motor_hold)
        self._sweep: tuple[np.ndarray, int] | None = None   # warmup_camera sweep: this episode's action and turn length
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self._build()
        self.generator = torch.Generator().manual_seed(seed + 1)   # exploration noise, shifts
        self.rng = np.random.default_rng(seed + 2)                  # uniform warm-up, random camera
        self.step = 0          # agent steps taken (explore=True acts)
        self.updates = 0

    def _build(self) -> None:
        cfg = self.cfg
        if cfg.pvm_mode.endswith("lstm"):
            encoder = LSTMEncoder(cfg.frame_stack, self.image_size, cfg.lstm_neck, cfg.lstm_hidden, self.bf16, self.channels)
        else:
            c = self.channels
            encoder = Encoder(c if cfg.pvm_mode == "max" else c * cfg.frame_stack, self.image_size, self.bf16)
        self.encoder = encoder
        hidden = self.bf16_hidden
        self.actor = Actor(encoder.repr_dim, self.motor_dim, self.sensory_dim, cfg, hidden)
        self.critic = Critic(encoder.repr_dim, self.motor_dim, self.sensory_dim, cfg, hidden)
        self.critic_target = Critic(encoder.repr_dim, self.motor_dim, self.sensory_dim, cfg, hidden)
        self.inverse = InverseModels(self.motor_dim, self.image_size, encoder.repr_dim, cfg, self.bf16, hidden, self.channels)
        for name in ("encoder", "actor", "critic", "inverse"):
            getattr(self, name).apply(weight_init)
        self.critic_target.load_state_dict(self.critic.state_dict())
        for name in self.MODULES:
            module = getattr(self, name).to(self.device)
            if cfg.channels_last:
                module.to(memory_format=torch.channels_last)
        for name in self.OPTIMISERS:   # fused Adam: one kernel per step instead of a loop of elementwise ops
            params = getattr(self, name.removesuffix("_opt")).parameters()
            setattr(self, name, torch.optim.Adam(params, lr=cfg.inverse_lr if name == "inverse_opt" else cfg.lr, fused=True))

    # --- acting -------------------------------------------------------------------------------
    @property
    def std(self) -> float:
        return std_schedule(self.step, self.cfg)

    def to_device(self, x) -> torch.Tensor:
        """A host array or tensor on the agent's device. On CUDA it is copied from pinned (page-locked)
        host memory without blocking the host, so the copy overlaps the kernels queued before it; on
        the CPU it is the same memory, not a copy."""
        t = torch.as_tensor(x)
        if self.device.type != "cuda" or t.device.type == "cuda":
            return t.to(self.device)
        return t.pin_memory().to(self.device, non_blocking=True)

    def _prep(self, obs: torch.Tensor) -> torch.Tensor:
        """Pixels on the device in the configured memory format (dtype kept: the encoder scales them)."""
        obs = obs.to(self.device, non_blocking=True)
        if self.cfg.channels_last and obs.dim() == 4:
            obs = obs.contiguous(memory_format=torch.channels_last)
        return obs

    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool = True, episode_step: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Motor (m,) and sensory (s,) actions in [-1, 1] for one fused PVM observation.

        explore=True is one agent step of training (and advances `step`): uniform random motor actions before
        `learning_starts` and the `warmup_camera`'s sensory ones (`warmup_sensory`), then the means plus
        unclipped N(0, std^2) noise, clamped to [-1, 1].
        explore=False: the means. A scripted sensory policy replaces the sensory action either way (and
        the diagnostic random motor policy the motor action);
        `episode_step` (the agent step inside the episode) drives the raster sweep.
        """
        if explore and self.step < self.cfg.learning_starts:
            motor = self.rng.uniform(-1, 1, self.motor_dim).astype(np.float32)
            sensory = self.warmup_sensory(episode_step)
        else:
            x = torch.as_tensor(obs)
            x = self._prep(x.reshape(1, -1, *x.shape[-2:]))   # LSTM sequences (B,3,H,W) flattened too
            motor_t, sensory_t = self.actor(self.encoder(x))
            if explore:
                motor_t = noisy_action(motor_t, self.std, None, self.generator)
                sensory_t = noisy_action(sensory_t, self.std, None, self.generator)
            motor, sensory = motor_t[0].cpu().numpy(), sensory_t[0].cpu().numpy()
        if explore:
            self.step += 1
        scripted = self.scripted_sensory(np.array([episode_step]))
        if self.cfg.motor_policy == "random":   # a new random action every random_motor_hold steps of the episode
            if episode_step % self.cfg.random_motor_hold == 0 or self._held_motor is None:
                self._held_motor = self.scripted_motor(1)[0]
            motor = self._held_motor
        return motor, sensory if scripted is None else scripted[0]

    def warmup_sensory(self, episode_step: int) -> np.ndarray:
        """The camera's action before learning_starts (`warmup_camera`): uniform (DrQ-v2) every step; still
        (zeros); sweep: at each episode's first step one uniform action and a turn length uniform in
        0..warmup_sweep_steps are drawn, and the camera turns at that velocity for that many steps, then
        holds still. A sweep's views stay near the start view (most frames keep whatever they showed), yet
        the critic sees the camera turn toward and away from what it can see, from every start view, so its
        sensory actions are not an extrapolation once learning starts (with a still warm-up camera the
        actor's first steps drove the turn to its limit, in whichever direction the untrained slope said)."""
        kind = self.cfg.warmup_camera
        if kind == "uniform":
            return self.rng.uniform(-1, 1, self.sensory_dim).astype(np.float32)
        if kind == "sweep":
            if episode_step == 0 or self._sweep is None:
                self._sweep = (self.rng.uniform(-1, 1, self.sensory_dim).astype(np.float32),
                               int(self.rng.integers(0, self.cfg.warmup_sweep_steps + 1)))
            action, steps = self._sweep
            if episode_step < steps:
                return action.copy()
        return np.zeros(self.sensory_dim, np.float32)

    def scripted_motor(self, n: int) -> np.ndarray | None:
        """The diagnostic random motor policy's fresh actions (n, m) of amplitude random_motor_scale per
        dimension, uniform or its sign (`random_motor_values`); None for the learned one. (The TD target
        draws fresh ones for o_{t+n'} whatever `random_motor_hold` says: that policy is not learned.)"""
        if self.cfg.motor_policy != "random":
            return None
        if self.cfg.random_motor_values == "sign":
            return (self.rng.choice(np.array([-1.0, 1.0], np.float32), (n, self.motor_dim)) * self._motor_scale).astype(np.float32)
        return (self.rng.uniform(-1, 1, (n, self.motor_dim)) * self._motor_scale).astype(np.float32)

    def scripted_sensory(self, episode_steps: np.ndarray) -> np.ndarray | None:
        """The scripted camera policy's actions (N, s) at these episode steps (`scripted.camera_actions`);
        None for the learned one."""
        if self.cfg.sensory_policy == "learned":
            return None
        return camera_actions(self.cfg.sensory_policy, episode_steps, self.rng, self.sensory_dim)

    def updates_due(self) -> int:
        """Updates owed at the current step: one at learning_starts, then one every update_every steps."""
        if self.step < self.cfg.learning_starts:
            return 0
        return max(0, (self.step - self.cfg.learning_starts) // self.cfg.update_every + 1 - self.updates)

    # --- learning ---------------------------------------------------------------------------
    def _check(self, batch: Batch) -> None:
        cfg = self.cfg
        if batch.rewards.shape[1] != cfg.n_step or batch.obs_slots.shape[1] != cfg.frame_stack:
            raise ValueError(f"batch has n={batch.rewards.shape[1]}, B={batch.obs_slots.shape[1]} but the agent's config "
                             f"has n_step={cfg.n_step}, frame_stack={cfg.frame_stack}: build the replay with "
                             "ReplayBuffer.for_agent(cfg, ...)")

    def training_windows(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Random-shifted encoder inputs of the observations a batch needs, (K, N, C, H, W) on the device
        (window 0 is o_t), and the index (N,) of o_{t+n'} among the K.

        Each is the PVM observation (fused with `pvm.fuse`) of a window of B frames rebuilt from the
        batch's history frames and the single frames o_t..o_{t+n}: K = n+1 windows (every step of the
        n-step window) for shared_features, else K = 2 (o_t and o_{t+n'}). shared_features: one random
        shift per sample for all its windows, so consecutive observations stay aligned for the inverse
        model; own_encoder: independent shifts of o_t and o_{t+n'}, as DrQ-v2.
        """
        b, n, size = self.cfg.frame_stack, self.cfg.n_step, len(batch)
        steps = np.asarray(batch.steps, np.int64)
        ends = np.broadcast_to(np.arange(n + 1), (size, n + 1)) if self.cfg.inverse_input == "shared_features" \
            else np.stack([np.zeros(size, np.int64), steps], axis=1)
        frame_index = ends[:, :, None] + np.arange(b)[None, None]                # (N, K, B) into history + window
        history_and_window = np.concatenate([batch.obs_slots[:, : b - 1], batch.seq_slots], axis=1)
        slots = history_and_window[np.arange(size)[:, None, None], frame_index].transpose(1, 0, 2)  # (K, N, B)
        frames = torch.as_tensor(batch.gather_frames(slots)).flatten(0, 1)      # (K N, B, C, H, W): the one gather
        depths = poses = k = None
        if self.cfg.pvm_mode.startswith("reproject"):
            if self.intrinsics is None:
                raise ValueError("learning with pvm_mode reproject needs the camera intrinsics: SugarlAgent(..., intrinsics=K)")
            depths, poses = (torch.as_tensor(a).flatten(0, 1) for a in batch.gather_geometry(slots))
            k = torch.as_tensor(self.intrinsics)
        fused = fuse(frames, self.cfg.pvm_mode, depths, poses, k)
        fused = self.to_device(fused.reshape(len(slots), size, -1, *fused.shape[-2:]))
        index = steps if len(slots) == n + 1 else np.ones(size, np.int64)
        shifted = random_shift(fused, self.cfg.shift_pad, self.generator, shared=self.cfg.inverse_input == "shared_features")
        return shifted, torch.as_tensor(index, device=self.device)

    def _inverse_inputs(self, batch: Batch, h: torch.Tensor, later: torch.Tensor, steps: int):
        """What the inverse models read at each step k < `steps` of the n-step window, as a function
        (k, sample index) -> prediction with a given model, and the training input of step t.

        own_encoder: the frame pairs (o_t+k, o_t+k+1), gathered joined from the store in one copy,
        step-major (steps, N, 6, H, W), o_t+k first turned into o_t+k+1's camera orientation with
        `inverse_stabilise`; the training pairs get one random shift per pair (both frames alike, so the
        motion between them is kept). shared_features: the detached shared-encoder
        features of consecutive training windows (already shifted, aligned per sample)."""
        if self.inverse.own_encoder:
            pair_slots = np.stack([batch.seq_slots[:, :steps], batch.seq_slots[:, 1:steps + 1]], axis=-1).transpose(1, 0, 2)
            pairs = self.to_device(batch.gather_frames(pair_slots))   # (steps, N, 2, C, H, W)
            if self.cfg.inverse_stabilise:   # o_t turned into o_t+1's orientation: the pair shows what the scene did
                if self.intrinsics is None:
                    raise ValueError("inverse_stabilise needs the camera intrinsics: SugarlAgent(..., intrinsics=K)")
                poses = self.to_device(batch.gather_poses(pair_slots)).flatten(0, 1)
                turned = rotate_into(pairs[:, :, 0].flatten(0, 1), poses[:, 0], poses[:, 1], self.to_device(self.intrinsics))
                pairs = torch.stack([turned.reshape(pairs[:, :, 0].shape), pairs[:, :, 1].float()], dim=2)
            pairs = pairs.flatten(2, 3)
            train = random_shift(pairs[0], self.cfg.shift_pad, self.generator)
            return (lambda model, k, idx: model.pairs(pairs[k][idx])), (lambda model, idx: model.pairs(train[idx]))
        feats = [h.detach(), *later.detach()]       # o_t, o_t+1, ...: no gradient into the shared encoder
        return (lambda model, k, idx: model(feats[k][idx], feats[k + 1][idx])), \
            (lambda model, idx: model(feats[0][idx], feats[1][idx]))

    def intrinsic_rewards(self, batch: Batch, h: torch.Tensor, later: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(r_sugarl (N, n), the inverse models' L2 training loss, the scoring models' errors (N,) at step t).

        h (N, repr) are the shared features of o_t and later (K-1, N, repr) those of the other
        training windows (see `training_windows`). Each sample trains the model of its fold (all of
        them the one model without `sugarl_heldout`) on step t, and every step of its window is scored
        without a gradient by the model of the other fold: one that never trained on this transition.
        With `sugarl_nstep: once` only step t is scored (the rest of the window is not used).
        """
        motor = self.to_device(batch.seq_motor).float()
        n, window = motor.shape[:2]
        steps = window if self.cfg.sugarl_nstep == "sum" else 1
        score, train = self._inverse_inputs(batch, h, later, steps)
        models = self.inverse.models
        fold = torch.as_tensor(batch.fold if batch.fold is not None and self.inverse.crossfit else np.zeros(n, np.int64),
                               device=self.device).long()
        loss = torch.zeros((), device=self.device)
        predicted = torch.zeros(n, steps, motor.shape[-1], device=self.device)
        for k, mine, scored in fold_pairs(fold, self.inverse.crossfit):
            model = models[k]
            if len(mine):
                loss = loss + (train(model, mine) - motor[mine, 0]).pow(2).sum() / motor[:, 0].numel()
            if len(scored):
                with torch.no_grad():
                    predicted[scored] = torch.stack([score(model, j, scored) for j in range(steps)], dim=1).float()
        error = prediction_error(predicted[:, 0], motor[:, 0])
        blind = float(self.inverse.blind_error) if self.inverse.informative else None
        r = sugarl_reward(predicted, motor[:, :steps], self.cfg.sugarl_reward, blind)
        if steps < window:   # once: the other steps carry no r_sugarl
            r = torch.cat([r, torch.zeros(n, window - steps, device=self.device)], dim=1)
        return r, loss, error

    @torch.no_grad()
    def view_rewards(self, batch: Batch) -> np.ndarray:
        """r_sugarl at step t of each sample as an update computes it (held out: scored by the inverse
        model of the other fold), training nothing: what each view told the inverse model (N,)."""
        h, later, _ = self.encode(batch)
        return self.intrinsic_rewards(batch, h, later)[0][:, 0].float().cpu().numpy()

    def update_inverse(self, batch: Batch, h: torch.Tensor, later: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Train the inverse models on the batch; returns r_sugarl (N, n) (zeros without SUGARL) and metrics:
        the training loss, the held-out error of the scoring models, the blind guess's error on the same
        samples, and r_sugarl at step t."""
        if not self.cfg.uses_sugarl:
            return torch.zeros(batch.rewards.shape, device=self.device), {}
        r_sugarl, loss, heldout = self.intrinsic_rewards(batch, h, later)
        if loss.requires_grad:
            self.inverse_opt.zero_grad(set_to_none=True)
            loss.backward()
            self.inverse_opt.step()
        metrics = self.inverse.track(heldout, torch.as_tensor(batch.motor, device=self.device), self.updates)
        if not self.inverse.crossfit:   # one model scores its own training samples: nothing is held out
            metrics.pop("inverse_heldout_error")
        metrics.update(inverse_loss=float(loss.detach()), r_sugarl=float(r_sugarl[:, 0].mean()),
                       informative_since=int(self.inverse.informative_since))
        return r_sugarl, metrics

    def _policy_actions(self, h: torch.Tensor, episode_steps: np.ndarray | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Target-policy actions (clipped noise) for the TD target and the actor loss; a scripted camera
        policy's own action at these episode steps (none given: step 0) where one is configured (the
        camera never takes the learned head's)."""
        motor, sensory = self.actor(h)
        motor = noisy_action(motor, self.std, self.cfg.std_clip, self.generator)
        scripted_motor = self.scripted_motor(len(h))
        if scripted_motor is not None:
            motor = torch.as_tensor(scripted_motor, device=self.device)
        steps = np.zeros(len(h), np.int64) if episode_steps is None else np.asarray(episode_steps)
        scripted = self.scripted_sensory(steps)
        if scripted is None:
            return motor, noisy_action(sensory, self.std, self.cfg.std_clip, self.generator)
        return motor, torch.as_tensor(scripted, device=self.device)

    def _group_rewards(self, r_env: torch.Tensor, r_int: torch.Tensor) -> list[torch.Tensor]:
        """The n-step reward of each critic group (Critic.groups): the sum over its heads, Q^o and the
        single-policy Q on r_env, Q^s on beta r_sugarl."""
        per_head = {"joint": r_env, "motor": r_env, "sensory": r_int}
        return [sum(per_head[name] for name in group) for group in self.critic.groups()]

    def targets(self, batch: Batch, r_sugarl: torch.Tensor, next_h: torch.Tensor) -> tuple[list[torch.Tensor], dict[str, float]]:
        """TD target of each critic group: R + gamma^n' V'(o_{t+n'}, a') with V' the target critic's group
        value (see Critic) and R the n-step env return, plus beta x the n-step r_sugarl return in the
        joint target (or as Q^s's own target without joint learning); and metrics: the n-step env and
        beta r_sugarl returns side by side, and the twins' head-split gap."""
        cfg = self.cfg
        mask = self.to_device(batch.step_mask)
        steps = self.to_device(batch.steps)
        discount = torch.where(self.to_device(batch.bootstrap), cfg.gamma ** steps.double(), 0.0).float()
        r_env = cfg.env_reward_weight * nstep_return(self.to_device(batch.rewards), mask, cfg.gamma)
        r_int = nstep_return(self.beta * r_sugarl, mask, cfg.gamma) if cfg.uses_sugarl else torch.zeros_like(r_env)
        with torch.no_grad():
            motor, sensory = self._policy_actions(next_h, batch.next_step_index)
            q = self.critic_target.heads(next_h, motor, sensory)
            values = [torch.min(*twins) for twins in self.critic_target.twins(q)]
            targets = [r + discount * v for r, v in zip(self._group_rewards(r_env, r_int), values)]
        metrics = {"nstep_r_env": float(r_env.mean()), "nstep_r_sugarl": float(r_int.mean()),
                   "q_split_gap": self.critic_target.split_gap(q)}
        return targets, metrics

    def update_critic(self, h: torch.Tensor, batch: Batch, targets: list[torch.Tensor]) -> dict[str, float]:
        """Fit every critic group's twins to its target; the encoder learns from this loss only."""
        motor = self.to_device(batch.motor).float()
        sensory = self.to_device(batch.sensory).float()
        groups = self.critic(h, motor, sensory)
        loss = sum(F.mse_loss(q1, y) + F.mse_loss(q2, y) for (q1, q2), y in zip(groups, targets))
        self.encoder_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        self.encoder_opt.step()
        return {"critic_loss": float(loss.detach()), "q": float(groups[0][0].detach().mean())}

    def actor_loss(self, h: torch.Tensor, episode_steps: np.ndarray | None = None) -> torch.Tensor:
        """-(sum of the critic's group values) at freshly sampled (clipped-noise) actions: with the factored
        critic the motor head climbs only Q^o and the sensory head only Q^s."""
        motor, sensory = self._policy_actions(h, episode_steps)
        with frozen(self.critic):   # the gradient goes to the actions only, not into the critic's weights
            return -sum(v.mean() for v in self.critic.values(h, motor, sensory))

    def update_actor(self, h: torch.Tensor, batch: Batch) -> dict[str, float]:
        loss = self.actor_loss(h, batch.step_index)
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return {"actor_loss": float(loss.detach()), "std": self.std}

    def encode(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Shared-encoder features of a batch's training windows: o_t (with gradient, for the critic),
        the other windows (K-1, N, repr) and o_{t+n'} (N, repr), both without gradient."""
        windows, next_index = self.training_windows(batch)
        h = self.encoder(windows[0])
        with torch.no_grad():
            later = self.encoder(windows[1:].flatten(0, 1)).reshape(len(windows) - 1, len(h), -1)
        if len(later) == 1:      # o_t and o_{t+n'} only: the later window is o_{t+n'}
            return h, later, later[0]
        next_h = later.flatten(0, 1).index_select(0, (next_index - 1) * len(h) + torch.arange(len(h), device=self.device))
        return h, later, next_h

    def update(self, batch: Batch) -> dict[str, float]:
        """One SUGARL-DrQ update on a replay batch; returns its metrics."""
        self._check(batch)
        h, later, next_h = self.encode(batch)
        r_sugarl, metrics = self.update_inverse(batch, h, later)
        targets, target_metrics = self.targets(batch, r_sugarl, next_h)
        metrics.update(target_metrics)
        metrics.update(self.update_critic(h, batch, targets))
        metrics.update(self.update_actor(h.detach(), batch))
        self._soft_update()
        self.updates += 1
        metrics["reward_env"] = float(batch.rewards[:, 0].mean())
        return metrics

    @torch.no_grad()
    def _soft_update(self) -> None:
        for p, tp in zip(self.critic.parameters(), self.critic_target.parameters()):
            tp.lerp_(p, self.cfg.tau)

    # --- checkpoints ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything a resumed run needs: modules, optimisers, counters, config and RNG states."""
        state = {name: getattr(self, name).state_dict() for name in self.MODULES + self.OPTIMISERS}
        state.update(config=asdict(self.cfg), task=self.task, motor_dim=self.motor_dim, image_size=self.image_size,
                     sensory_dim=self.sensory_dim, backend=self.backend, channels=self.channels,
                     intrinsics=None if self.intrinsics is None else torch.as_tensor(self.intrinsics),
                     action_repeat=self.action_repeat, seed=self.seed, step=self.step, updates=self.updates,
                     rng={"torch": self.generator.get_state(), "numpy": self.rng.bit_generator.state},
                     format=CHECKPOINT_FORMAT)
        return state

    def save(self, path: str | os.PathLike, replay=None) -> None:
        """Write a checkpoint atomically (temp file, fsync, rename, fsync of the directory): readers
        never see a half-written file, and a crash leaves the old or the new one. With `replay`, its
        sampling RNG state is saved too (the frames are rebuilt from the bags)."""
        state = self.state_dict()
        if replay is not None:
            state["replay_rng"] = replay.rng.bit_generator.state
        checkpoints.write(state, path)

    def save_acting(self, path: str | os.PathLike) -> None:
        """Write the acting weights (encoder and actor, what a policy needs; ~1/5 of a checkpoint at the
        paper's sizes) atomically: what the trainer publishes every few tens of updates so that
        policies act on current weights (`load_policy_weights` reads it; `load_agent` refuses it)."""
        state = {"encoder": self.encoder.state_dict(), "actor": self.actor.state_dict(), "config": asdict(self.cfg),
                 "task": self.task, "motor_dim": self.motor_dim, "image_size": self.image_size,
                 "sensory_dim": self.sensory_dim, "backend": self.backend, "channels": self.channels, "step": self.step,
                 "updates": self.updates, "format": ACTING_FORMAT}
        checkpoints.write(state, path)


# the config fields that change what an observation means to the networks (not just their shapes)
OBSERVATION_FIELDS = ("pvm_mode", "frame_stack", "single_policy")


def load_policy_weights(agent: SugarlAgent, path: str | os.PathLike) -> int:
    """Load the acting networks (encoder and actor) of a checkpoint into `agent`, leaving its counters,
    RNGs and the learning modules alone (what a policy node does on a hot reload). Returns the
    checkpoint's agent step. Full checkpoints and acting weights (`save_acting`) both load.
    CheckpointError names the file and the reason; `agent` is then unchanged."""
    path = os.fspath(path)
    state = checkpoints.read(path, CHECKPOINT_FORMAT, ACTING_FORMAT, accept_acting=True, aliases=OLD_FORMATS)
    try:
        differ = checkpoints.differences(state["config"], agent.cfg, OBSERVATION_FIELDS)
        state.setdefault("sensory_dim", SENSORY_DIM)   # checkpoints written before it was saved: the 5-DoF camera's
        state.setdefault("channels", 3)                # and its RGB frames
        differ += [f"{k} {state[k]} (this agent: {getattr(agent, k)})" for k in ("motor_dim", "image_size", "sensory_dim", "channels")
                   if state[k] != getattr(agent, k)]
        if differ:
            raise CheckpointError(f"checkpoint {path} was trained for other observations: {', '.join(differ)}")
        checkpoints.load_all_or_none({name: getattr(agent, name) for name in ("encoder", "actor")}, state)
    except (KeyError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {path} does not match the agent: {exc}") from exc
    return int(state.get("step", 0))


def load_agent(path: str | os.PathLike, device: str | None = None, replay=None) -> SugarlAgent:
    """Rebuild an agent (weights, optimisers, counters, config, RNG states) from a checkpoint
    (weights_only load). With `replay`, its sampling RNG state is restored too."""
    path = os.fspath(path)
    state = checkpoints.read(path, CHECKPOINT_FORMAT, ACTING_FORMAT, aliases=OLD_FORMATS, what="encoder and actor")
    try:
        cfg = AgentConfig(**state["config"])
        k = state.get("intrinsics")
        agent = SugarlAgent(state["motor_dim"], state["image_size"], cfg, state["task"], device,
                            None if k is None else k.numpy(), state["action_repeat"], state["seed"],
                            state.get("sensory_dim", SENSORY_DIM), state.get("backend", "robosuite"), state.get("channels", 3))
        for name in SugarlAgent.MODULES + SugarlAgent.OPTIMISERS:
            getattr(agent, name).load_state_dict(state[name])
        agent.generator.set_state(state["rng"]["torch"])
        agent.rng.bit_generator.state = state["rng"]["numpy"]
        if replay is not None and "replay_rng" in state:
            replay.rng.bit_generator.state = state["replay_rng"]
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {path} does not match the agent: {exc}") from exc
    agent.step, agent.updates = int(state["step"]), int(state["updates"])
    return agent


class DrqFamily(AgentFamily):
    """SUGARL-DrQ as a registered family: continuous motor and sensory actions, sizes from the data."""

    name, title, config_type, default_backend = "drq", "SUGARL-DrQ", AgentConfig, "robosuite"
    formats = (CHECKPOINT_FORMAT, ACTING_FORMAT, *OLD_FORMATS)
    update_fields = ("update", "agent_step", "wall_s", "critic_loss", "actor_loss", "inverse_loss", "inverse_heldout_error",
                     "inverse_blind_error", "informative_since", "r_sugarl", "nstep_r_sugarl", "nstep_r_env", "q",
                     "q_split_gap", "reward_env", "std", "updates_per_s")
    plot_panels = (({"critic_loss": "critic"}, "critic loss"), ({"actor_loss": "actor"}, "actor loss"),
                   ({"inverse_loss": "training", "inverse_heldout_error": "held-out", "inverse_blind_error": "blind guess"},
                    "inverse-model error"),
                   ({"nstep_r_env": "r_env", "nstep_r_sugarl": "beta r_sugarl"}, "n-step returns (batch mean)"))

    def check(self, cfg: AgentConfig, spaces: Spaces) -> None:
        if not (isinstance(spaces.motor, Box) and isinstance(spaces.sensory, Box)):
            raise ValueError(f"agent_family drq (SUGARL-DrQ) needs continuous motor and sensory actions; backend "
                             f"{spaces.backend}'s are {spaces.motor.describe()} and {spaces.sensory.describe()}")
        if cfg.inverse_stabilise and spaces.channels != 3:
            raise ValueError(f"inverse_stabilise turns RGB camera frames (3 channels); backend {spaces.backend}'s have "
                             f"{spaces.channels}")
        if cfg.sensory_policy == "raster" and spaces.sensory.size != SENSORY_DIM:
            raise ValueError(f"sensory_policy raster sweeps a 5-DoF camera; backend {spaces.backend}'s sensory action is "
                             f"{spaces.sensory.describe()}")

    def build(self, cfg: AgentConfig, spaces: Spaces, device: str | None, seed: int,
              intrinsics: np.ndarray | None = None) -> SugarlAgent:
        return SugarlAgent(spaces.motor.size, spaces.size, cfg, spaces.task, device, intrinsics, spaces.action_repeat, seed,
                           spaces.sensory.size, spaces.backend, spaces.channels)

    def replay(self, agent: SugarlAgent, seed: int | None):
        from sugarl_ros.core.replay import ReplayBuffer

        return ReplayBuffer.for_agent(agent.cfg, (agent.image_size, agent.image_size), agent.motor_dim, seed=seed,
                                      sensory_dim=agent.sensory_dim, channels=agent.channels)

    def fit(self, cfg: AgentConfig, spaces: Spaces):
        import dataclasses

        return dataclasses.replace(super().fit(cfg, spaces), geometry=cfg.pvm_mode.startswith("reproject"),
                                   poses=bool(cfg.inverse_stabilise))

    def load(self, path, device: str | None = None, replay=None) -> SugarlAgent:
        return load_agent(path, device, replay)

    def load_acting(self, agent: SugarlAgent, path) -> int:
        return load_policy_weights(agent, path)

    def spaces_of(self, agent: SugarlAgent) -> Spaces:
        return Spaces(agent.backend, Box(agent.motor_dim), Box(agent.sensory_dim), agent.channels, agent.image_size, agent.task,
                      agent.action_repeat)

    def first_update(self, cfg: AgentConfig) -> int:
        return cfg.learning_starts

    def score_views(self, agent: SugarlAgent, episodes, batch_size: int = 256) -> list[tuple[int, float]]:
        """(stamp of o_t+1, r_sugarl of step t) of every scorable step of a bag's episodes, as an update scores
        it (`SugarlAgent.view_rewards`: held out, nothing trained)."""
        import dataclasses

        from sugarl_ros.core.ingest import fill_replay
        from sugarl_ros.core.replay import ReplayBuffer

        if agent.intrinsics is None and episodes.intrinsics is not None:
            agent.intrinsics = episodes.intrinsics
        stamps = [o.stamp for e in episodes.episodes for o in e]     # replay slot i holds observation i
        cfg = dataclasses.replace(agent.cfg, replay_size=max(len(stamps) + 1, agent.cfg.frame_stack + agent.cfg.n_step + 1))
        replay = ReplayBuffer.for_agent(cfg, (agent.image_size, agent.image_size), agent.motor_dim, seed=0,
                                        sensory_dim=agent.sensory_dim, channels=agent.channels)
        fill_replay(replay, episodes)
        valid = replay.valid_indices()
        chunks = np.array_split(valid, max(1, -(-len(valid) // batch_size)))
        values = np.concatenate([agent.view_rewards(replay.gather(chunk)) for chunk in chunks]) if len(valid) else []
        return [(stamps[t + 1], float(v)) for t, v in zip(valid, values)]

    def reseed(self, agent: SugarlAgent, seed: int, step: int) -> None:
        agent.generator.manual_seed(hash((seed, step)) & 0x7FFF_FFFF_FFFF)
        agent.rng = np.random.default_rng([seed, step])

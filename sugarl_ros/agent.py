"""SUGARL-DrQ: DrQ-v2 with a motor and a sensory policy and the sensorimotor reward.

Shared conv encoder; actor with a motor head and a sensory head (tanh means, truncated-normal
exploration, linear std schedule); critic with twin Q^s and twin Q^o heads trained jointly on
Q = Q^s + Q^o against one target; an inverse-dynamics model u(o_t, o_{t+1}) -> a^motor_t whose
per-sample error gives r_sugarl = -mean squared error. Ablations are switches of AgentConfig.
"""
from __future__ import annotations

import contextlib
import os
from dataclasses import asdict

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from sim_bridge.camera import SENSORY_DIM
from sugarl_ros.config import AgentConfig
from sugarl_ros.pvm import fuse
from sugarl_ros.replay import Batch

# oneDNN's fused convolution + ReLU (inference only); absent in builds without mkldnn.
_FUSED_CONV_RELU = getattr(getattr(torch.ops, "mkldnn", None), "_convolution_pointwise", None) \
    if torch.backends.mkldnn.is_available() else None


def std_schedule(step: int, cfg: AgentConfig) -> float:
    """Linear exploration std from std_start to std_end over std_steps agent steps."""
    mix = min(max(step / cfg.std_steps, 0.0), 1.0)
    return cfg.std_start + mix * (cfg.std_end - cfg.std_start)


def random_shift(x: torch.Tensor, pad: int) -> torch.Tensor:
    """DrQ random-shift augmentation: replicate-pad by `pad`, crop back at a random integer offset per sample.

    DrQ-v2 does this with bilinear grid_sample at integer offsets, which is exactly this crop; slicing
    a padded copy is cheaper and works on uint8 too. Returns a contiguous (N,C,H,W) tensor.
    """
    if pad == 0:
        return x
    n, _, h, w = x.shape
    padded = torch.cat([x[:, :, :1].expand(-1, -1, pad, -1), x, x[:, :, -1:].expand(-1, -1, pad, -1)], dim=2)
    padded = torch.cat([padded[..., :1].expand(-1, -1, -1, pad), padded, padded[..., -1:].expand(-1, -1, -1, pad)], dim=3)
    offsets = torch.randint(0, 2 * pad + 1, (n, 2)).tolist()
    return torch.stack([padded[i, :, dy:dy + h, dx:dx + w] for i, (dy, dx) in enumerate(offsets)])


def truncated_normal_sample(mean: torch.Tensor, std: float, clip: float) -> torch.Tensor:
    """mean + clipped Gaussian noise, kept inside [-1, 1] (DrQ-v2's TruncatedNormal sample)."""
    noise = (torch.randn_like(mean) * std).clamp(-clip, clip)
    return (mean + noise).clamp(-1.0 + 1e-6, 1.0 - 1e-6)


class Encoder(nn.Module):
    """DrQ-v2 conv encoder: 4 conv layers of 32 filters (first stride 2) on pixels scaled to [-0.5, 0.5]."""

    def __init__(self, channels: int, image_size: int) -> None:
        super().__init__()
        self.first = nn.Conv2d(channels, 32, 3, stride=2)
        self.rest = nn.Sequential(nn.ReLU(), nn.Conv2d(32, 32, 3, stride=1), nn.ReLU(),
                                  nn.Conv2d(32, 32, 3, stride=1), nn.ReLU(),
                                  nn.Conv2d(32, 32, 3, stride=1), nn.ReLU())
        side = (image_size - 3) // 2 + 1 - 6
        self.repr_dim = 32 * side * side

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """uint8 (or float 0..255) pixels -> features.

        The scaling x / 255 - 0.5 is folded into the first (unpadded) convolution's weights and bias:
        the same function, without two full-size elementwise passes over the input. Without autograd
        on the CPU, oneDNN's fused conv+ReLU runs each layer in one pass (same result).
        """
        dtype = torch.get_autocast_dtype(obs.device.type) if torch.is_autocast_enabled(obs.device.type) else torch.float32
        w, b = self.first.weight * (1.0 / 255.0), self.first.bias - 0.5 * self.first.weight.sum(dim=(1, 2, 3))
        x = obs.to(dtype)
        if not torch.is_grad_enabled() and x.device.type == "cpu" and _FUSED_CONV_RELU is not None:
            convs = [(w, b, 2)] + [(m.weight, m.bias, 1) for m in self.rest if isinstance(m, nn.Conv2d)]
            x = x.contiguous(memory_format=torch.channels_last)
            for weight, bias, stride in convs:
                x = _FUSED_CONV_RELU(x, weight.to(dtype), bias.to(dtype), [0, 0], [stride, stride], [1, 1], 1, "relu", [], "")
        else:
            x = self.rest(F.conv2d(x, w, b, stride=2))
        # Flatten in (H, W, C) order: a view for channels_last maps (no copy), and just as good a feature order.
        return x.permute(0, 2, 3, 1).flatten(1)


class LSTMEncoder(nn.Module):
    """PVM `lstm`: the conv encoder on each frame, then an LSTM over the B frames (oldest first)."""

    def __init__(self, frames: int, image_size: int, hidden: int) -> None:
        super().__init__()
        self.frames = frames
        self.conv = Encoder(3, image_size)
        self.lstm = nn.LSTM(self.conv.repr_dim, hidden, batch_first=True)
        self.repr_dim = hidden

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        n = obs.shape[0]
        per_frame = self.conv(obs.reshape(n * self.frames, 3, *obs.shape[-2:])).reshape(n, self.frames, -1)
        out, _ = self.lstm(per_frame.float())
        return out[:, -1]


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                         nn.ReLU(), nn.Linear(hidden, out))


def trunk(repr_dim: int, feature_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(repr_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())


class Actor(nn.Module):
    """Motor and sensory heads on one trunk (or one joint head for the single-policy ablation)."""

    def __init__(self, repr_dim: int, motor_dim: int, cfg: AgentConfig) -> None:
        super().__init__()
        self.motor_dim = motor_dim
        self.trunk = trunk(repr_dim, cfg.feature_dim)
        self.body = nn.Sequential(nn.Linear(cfg.feature_dim, cfg.hidden_dim), nn.ReLU(),
                                  nn.Linear(cfg.hidden_dim, cfg.hidden_dim), nn.ReLU())
        if cfg.single_policy:
            self.heads = nn.ModuleList([nn.Linear(cfg.hidden_dim, motor_dim + SENSORY_DIM)])
        else:
            self.heads = nn.ModuleList([nn.Linear(cfg.hidden_dim, motor_dim), nn.Linear(cfg.hidden_dim, SENSORY_DIM)])

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """tanh means (motor (N,m), sensory (N,5))."""
        z = self.body(self.trunk(h))
        mean = torch.tanh(torch.cat([head(z) for head in self.heads], dim=-1))
        return mean[:, : self.motor_dim], mean[:, self.motor_dim:]


class Critic(nn.Module):
    """Twin Q^o (motor) and twin Q^s (sensory) heads on concat(features, motor, sensory)."""

    def __init__(self, repr_dim: int, motor_dim: int, cfg: AgentConfig) -> None:
        super().__init__()
        self.trunk = trunk(repr_dim, cfg.feature_dim)
        inp = cfg.feature_dim + motor_dim + SENSORY_DIM
        n_heads = 2 if cfg.single_policy else 4
        self.q = nn.ModuleList([mlp(inp, cfg.hidden_dim, 1) for _ in range(n_heads)])
        self.split = not cfg.single_policy

    def forward(self, h: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(Q1^o, Q2^o, Q1^s, Q2^s) each (N,), or (Q1, Q2) in the single-policy ablation."""
        x = torch.cat([self.trunk(h), motor.to(h.dtype), sensory.to(h.dtype)], dim=-1)
        return tuple(q(x).squeeze(-1) for q in self.q)


class InverseModel(nn.Module):
    """u(o_t, o_{t+1}) -> motor action a_t (tanh), on two consecutive single frames."""

    def __init__(self, motor_dim: int, image_size: int, cfg: AgentConfig) -> None:
        super().__init__()
        self.encoder = Encoder(6, image_size)
        self.head = nn.Sequential(trunk(self.encoder.repr_dim, cfg.feature_dim), mlp(cfg.feature_dim, cfg.hidden_dim, motor_dim))

    def forward(self, frame: torch.Tensor, next_frame: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.head(self.encoder(torch.cat([frame, next_frame], dim=1))))


def sugarl_reward(predicted: torch.Tensor, motor: torch.Tensor, kind: str = "negative") -> torch.Tensor:
    """Per-sample sensorimotor reward from the inverse model's prediction (..., m) of the motor action.

    negative: -mean squared error over the motor dimensions (the paper's); positive (naive ablation):
    exp(-error), always positive. Shape (...,): one value per sample, never averaged over the batch.
    """
    error = (predicted.float() - motor.float()).pow(2).mean(dim=-1)
    return -error if kind == "negative" else torch.exp(-error)


def sugarl_reward_discrete(logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Discrete-action variant: -(1 - p(a | o, o')) per sample."""
    return -(1.0 - torch.softmax(logits.float(), dim=-1).gather(-1, actions.long().unsqueeze(-1)).squeeze(-1))


def nstep_target(rewards: torch.Tensor, mask: torch.Tensor, gamma: float) -> torch.Tensor:
    """sum_k gamma^k r_{t+k} over the steps inside the episode; rewards and mask (N, n)."""
    powers = gamma ** torch.arange(rewards.shape[1], device=rewards.device, dtype=torch.float32)
    return (rewards.float() * mask.float() * powers).sum(dim=1)


class SugarlAgent:
    """Acts and learns; all hyperparameters in AgentConfig."""

    def __init__(self, motor_dim: int, image_size: int, cfg: AgentConfig = AgentConfig(), task: str = "Lift",
                 device: str | None = None, intrinsics: np.ndarray | None = None) -> None:
        self.cfg, self.task, self.motor_dim, self.image_size = cfg, task, motor_dim, image_size
        if cfg.pvm_mode.startswith("reproject") and intrinsics is None:
            raise ValueError("pvm_mode reproject needs the camera intrinsics K")
        self.intrinsics = None if intrinsics is None else np.asarray(intrinsics, np.float64)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.beta = cfg.beta_for(task)
        if cfg.pvm_mode.endswith("lstm"):
            encoder = LSTMEncoder(cfg.frame_stack, image_size, cfg.lstm_hidden)
        else:
            encoder = Encoder(3 if cfg.pvm_mode == "max" else 3 * cfg.frame_stack, image_size)
        self.encoder = encoder.to(self.device)
        repr_dim = self.encoder.repr_dim
        self.actor = Actor(repr_dim, motor_dim, cfg).to(self.device)
        self.critic = Critic(repr_dim, motor_dim, cfg).to(self.device)
        self.critic_target = Critic(repr_dim, motor_dim, cfg).to(self.device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.inverse = InverseModel(motor_dim, image_size, cfg).to(self.device)
        if cfg.channels_last:
            for m in (self.encoder, self.actor, self.critic, self.critic_target, self.inverse):
                m.to(memory_format=torch.channels_last)
        self.encoder_opt = torch.optim.Adam(self.encoder.parameters(), lr=cfg.lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        self.inverse_opt = torch.optim.Adam(self.inverse.parameters(), lr=cfg.lr)
        self.step = 0          # agent (env) steps seen, drives the std schedule
        self.updates = 0
        self._raster_phase = 0

    # --- acting -------------------------------------------------------------------------------
    def _autocast(self):
        if not self.cfg.bf16:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def _prep(self, obs: torch.Tensor) -> torch.Tensor:
        """Pixels on the device in the configured memory format (dtype kept: the encoder scales them)."""
        obs = obs.to(self.device, non_blocking=True)
        if self.cfg.channels_last and obs.dim() == 4:
            obs = obs.contiguous(memory_format=torch.channels_last)
        return obs

    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Motor (m,) and sensory (5,) actions in [-1, 1] for one fused PVM observation."""
        x = self._prep(torch.as_tensor(obs)[None])
        with self._autocast():
            motor, sensory = self.actor(self.encoder(x))
        motor, sensory = motor.float(), sensory.float()
        if explore:
            motor, sensory = self._explore(motor, sensory)
        return motor[0].cpu().numpy(), self._sensory_policy(sensory[0].cpu().numpy())

    def _explore(self, motor: torch.Tensor, sensory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both actions with truncated-normal noise at the scheduled std (float32)."""
        std = std_schedule(self.step, self.cfg)
        return (truncated_normal_sample(motor.float(), std, self.cfg.std_clip),
                truncated_normal_sample(sensory.float(), std, self.cfg.std_clip))

    def _sensory_policy(self, learned: np.ndarray) -> np.ndarray:
        kind = self.cfg.sensory_policy
        if kind == "learned":
            return learned
        if kind == "fixed":
            return np.zeros(SENSORY_DIM, np.float32)
        if kind == "random":
            return np.random.uniform(-1, 1, SENSORY_DIM).astype(np.float32)
        self._raster_phase += 1  # raster: pan one way for 20 steps, then back
        out = np.zeros(SENSORY_DIM, np.float32)
        out[3] = 1.0 if (self._raster_phase // 20) % 2 == 0 else -1.0
        return out

    # --- learning ---------------------------------------------------------------------------
    def observations(self, batch: Batch, augment: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Fused PVM observations (obs, next_obs) of a replay batch on the device, random-shifted if `augment`."""
        t = lambda a: None if a is None else torch.as_tensor(a)  # noqa: E731
        k = None if self.intrinsics is None else torch.as_tensor(self.intrinsics)
        obs = fuse(t(batch.obs), self.cfg.pvm_mode, t(batch.obs_depth), t(batch.obs_pose), k)
        nxt = fuse(t(batch.next_obs), self.cfg.pvm_mode, t(batch.next_depth), t(batch.next_pose), k)
        if self.cfg.pvm_mode.endswith("lstm"):
            return obs.float().to(self.device), nxt.float().to(self.device)
        if augment:  # on the contiguous uint8 maps, before the channels_last copy
            obs, nxt = random_shift(obs, self.cfg.shift_pad), random_shift(nxt, self.cfg.shift_pad)
        return self._prep(obs), self._prep(nxt)

    def intrinsic_rewards(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """(r_sugarl (N, n) for every step of the n-step window, inverse-model L2 loss on step t).

        Only step t's prediction needs a gradient; the later steps of the window are scored without one.
        """
        seq = torch.as_tensor(batch.seq_frames).to(self.device)
        motor = torch.as_tensor(batch.seq_motor).to(self.device).float()
        n, steps = motor.shape[:2]
        with self._autocast():
            first = self.inverse(self._prep(seq[:, 0]), self._prep(seq[:, 1])).float()
        loss = F.mse_loss(first, motor[:, 0])
        with torch.no_grad():
            rewards = [sugarl_reward(first.detach(), motor[:, 0], self.cfg.sugarl_reward)]
            if steps > 1:
                frames = seq[:, 1:-1].reshape(n * (steps - 1), *seq.shape[2:])
                nexts = seq[:, 2:].reshape(n * (steps - 1), *seq.shape[2:])
                with self._autocast():
                    later = self.inverse(self._prep(frames), self._prep(nexts)).float().reshape(n, steps - 1, -1)
                rewards.append(sugarl_reward(later, motor[:, 1:], self.cfg.sugarl_reward).reshape(n, steps - 1))
        return torch.cat([rewards[0][:, None], *rewards[1:]], dim=1), loss

    def targets(self, batch: Batch, r_sugarl: torch.Tensor, next_obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """TD targets: joint y = R_env + beta R_sugarl + disc * min Q'(o_{t+n'}); or (y^o, y^s) separately."""
        rewards = torch.as_tensor(batch.rewards).to(self.device)
        mask = torch.as_tensor(batch.step_mask).to(self.device)
        disc = torch.as_tensor(batch.discount).to(self.device)
        r_env = nstep_target(rewards, mask, self.cfg.gamma)
        r_int = nstep_target(self.beta * r_sugarl, mask, self.cfg.gamma) if self.cfg.uses_sugarl else torch.zeros_like(r_env)
        with torch.no_grad(), self._autocast():
            h = self.encoder(next_obs)
            motor, sensory = self._explore(*self.actor(h))
            q = [v.float() for v in self.critic_target(h, motor, sensory)]
        if self.cfg.single_policy:
            return (r_env + disc * torch.min(q[0], q[1]),)
        if self.cfg.joint_learning:
            return (r_env + r_int + disc * torch.min(q[0] + q[2], q[1] + q[3]),)
        return r_env + disc * torch.min(q[0], q[1]), r_int + disc * torch.min(q[2], q[3])

    def update(self, batch: Batch) -> dict[str, float]:
        """One SUGARL-DrQ update on a replay batch; returns the losses and mean rewards."""
        cfg = self.cfg
        obs, next_obs = self.observations(batch, augment=True)
        metrics: dict[str, float] = {}
        r_sugarl = torch.zeros(batch.rewards.shape, device=self.device)
        if cfg.uses_sugarl:
            r_sugarl, inv_loss = self.intrinsic_rewards(batch)
            self.inverse_opt.zero_grad(set_to_none=True)
            inv_loss.backward()
            self.inverse_opt.step()
            metrics["inverse_loss"] = float(inv_loss.detach())
            metrics["r_sugarl"] = float(r_sugarl[:, 0].mean())
        targets = self.targets(batch, r_sugarl, next_obs)
        motor = torch.as_tensor(batch.motor).to(self.device)
        sensory = torch.as_tensor(batch.sensory).to(self.device)
        with self._autocast():
            h = self.encoder(obs)
            q = [v.float() for v in self.critic(h, motor, sensory)]
        if cfg.single_policy:
            critic_loss = F.mse_loss(q[0], targets[0]) + F.mse_loss(q[1], targets[0])
        elif cfg.joint_learning:
            critic_loss = F.mse_loss(q[0] + q[2], targets[0]) + F.mse_loss(q[1] + q[3], targets[0])
        else:
            critic_loss = sum(F.mse_loss(q[i], targets[i // 2]) for i in range(4))
        self.encoder_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.encoder_opt.step()
        metrics["critic_loss"] = float(critic_loss)
        metrics["actor_loss"] = self._update_actor(h.detach())
        self._soft_update()
        self.updates += 1
        metrics["reward_env"] = float(batch.rewards[:, 0].mean())
        return metrics

    def actor_loss(self, h: torch.Tensor) -> torch.Tensor:
        """-Q of freshly sampled actions: joint Q^o + Q^s, or each head on its own critic without joint learning."""
        with self._autocast():
            motor, sensory = self._explore(*self.actor(h))
            if self.cfg.joint_learning or self.cfg.single_policy:
                q = [v.float() for v in self.critic(h, motor, sensory)]
            else:  # separate policies: the motor head climbs only Q^o, the sensory head only Q^s
                q_motor = [v.float() for v in self.critic(h, motor, sensory.detach())]
                q_sensory = [v.float() for v in self.critic(h, motor.detach(), sensory)]
        if self.cfg.single_policy:
            return -torch.min(q[0], q[1]).mean()
        if self.cfg.joint_learning:
            return -torch.min(q[0] + q[2], q[1] + q[3]).mean()
        return -(torch.min(q_motor[0], q_motor[1]) + torch.min(q_sensory[2], q_sensory[3])).mean()

    def _update_actor(self, h: torch.Tensor) -> float:
        loss = self.actor_loss(h)
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return float(loss)

    @torch.no_grad()
    def _soft_update(self) -> None:
        for p, tp in zip(self.critic.parameters(), self.critic_target.parameters()):
            tp.lerp_(p, self.cfg.tau)

    # --- checkpoints ----------------------------------------------------------------------------
    MODULES = ("encoder", "actor", "critic", "critic_target", "inverse")
    OPTIMISERS = ("encoder_opt", "actor_opt", "critic_opt", "inverse_opt")

    def state_dict(self) -> dict:
        state = {name: getattr(self, name).state_dict() for name in self.MODULES + self.OPTIMISERS}
        state.update(config=asdict(self.cfg), task=self.task, motor_dim=self.motor_dim, image_size=self.image_size,
                     intrinsics=None if self.intrinsics is None else torch.as_tensor(self.intrinsics),
                     step=self.step, updates=self.updates, format="sugarl_ros.agent/1")
        return state

    def save(self, path: str | os.PathLike) -> None:
        """Write a checkpoint atomically (temp file + rename): readers never see a half-written file."""
        path = os.fspath(path)
        tmp = f"{path}.tmp-{os.getpid()}"
        torch.save(self.state_dict(), tmp)
        os.replace(tmp, path)


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded; the message names the file and the reason."""


def load_agent(path: str | os.PathLike, device: str | None = None) -> SugarlAgent:
    """Rebuild an agent (weights, optimisers, counters, config) from a checkpoint (weights_only load)."""
    path = os.fspath(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise CheckpointError(f"checkpoint {path}: no such file") from exc
    except Exception as exc:
        raise CheckpointError(f"checkpoint {path} is damaged or not a torch checkpoint: {exc}") from exc
    if not isinstance(state, dict) or state.get("format") != "sugarl_ros.agent/1":
        raise CheckpointError(f"checkpoint {path} is not a sugarl_ros agent checkpoint")
    try:
        cfg = AgentConfig(**state["config"])
        k = state.get("intrinsics")
        agent = SugarlAgent(state["motor_dim"], state["image_size"], cfg, state["task"], device,
                            None if k is None else k.numpy())
        for name in SugarlAgent.MODULES + SugarlAgent.OPTIMISERS:
            getattr(agent, name).load_state_dict(state[name])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {path} does not match the agent: {exc}") from exc
    agent.step, agent.updates = int(state["step"]), int(state["updates"])
    return agent

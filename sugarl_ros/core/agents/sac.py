"""SUGARL-SAC: the paper's second Atari agent, discrete soft actor-critic with a motor and a sensory head.

- Twin soft-Q networks Q1, Q2 and a categorical actor, each a Nature-DQN stem (`dqn.QNetwork`) with a
  motor head (one output per game action) and a sensory head (one per sensory option); the actor's
  heads are logits. The joint soft value of a step is Q^o(o, a^o) + Q^s(o, a^s), fitted to
  r_env + beta r_sugarl + gamma (V^o(o') + V^s(o')), where V(o') = sum_a pi(a | o') (min(Q1', Q2')(o', a)
  - alpha log pi(a | o')) per head, from target networks copied every `target_update` agent steps of
  the update schedule (tau 1: replaced, the reference's).
- Actor: per head, minimises sum_a pi(a | o) (alpha log pi(a | o) - min(Q1, Q2)(o, a)) (the expectation
  in closed form: no reparameterisation). The reference averages this over the actions as well as the
  batch, which scales each head's loss by 1 / its action count; here it is summed over the actions
  (the objective of discrete SAC), so both heads weigh as the maths says.
- Temperature: alpha fixed at 0.2 for both heads (the paper's best); `alpha_mode: auto` tunes each head's
  alpha toward the entropy target_entropy_scale x log(its options), starting from `alpha`, by descending
  alpha (H - H_target) (the same sign as the reference's -log alpha (log pi + H_target), weighted by alpha
  instead of averaged over the actions). The reference's auto mode starts from alpha 1 and tunes the
  motor head alone (its sensory alpha fixed at 0.02); here both heads are tuned alike.
- Replay: 100k agent steps, as SUGARL-DQN's (the paper's table; the reference script's default is 1M).
- Sensorimotor reward: SUGARL-DQN's inverse models and scoring (`SugarlDqnAgent.update_inverse`: held out
  or in-sample, negative or information).
- Acting: uniform random actions for the first `learning_starts` agent steps (the reference's warm-up),
  then each head's action sampled from the actor; evaluation samples too unless `greedy_eval`.
- Baselines: a scripted sensory policy (random, raster, static) learns the motor head alone on r_env;
  `sugarl: false` learns both heads on r_env alone.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from sugarl_ros.core.agents.dqn import DqnFamily, FovealAgent, QNetwork, pvm_channels
from sugarl_ros.core.config import SacConfig
from sugarl_ros.core.fovea import STAY, FoveaGrid

SAC_FORMAT = "sugarl_ros.core.agents.sac/1"
SAC_ACTING_FORMAT = "sugarl_ros.core.agents.sac/acting-1"   # the actor only (`save_acting`)
# the config fields that change what an observation means to the networks (not just its shape)
OBSERVATION_FIELDS = ("pvm_mode", "frame_stack")


def soft_value(logits: torch.Tensor, q: torch.Tensor, alpha: torch.Tensor | float) -> torch.Tensor:
    """V(o) = sum_a pi(a | o) (Q(o, a) - alpha log pi(a | o)) per sample (N,), pi = softmax(logits)."""
    log_pi = F.log_softmax(logits.float(), dim=1)
    return (log_pi.exp() * (q - alpha * log_pi)).sum(dim=1)


def policy_loss(logits: torch.Tensor, q: torch.Tensor, alpha: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
    """The actor's loss of one head, mean over the batch of sum_a pi(a) (alpha log pi(a) - Q(o, a)) (Q held
    fixed), and the head's entropy per sample (N,)."""
    log_pi = F.log_softmax(logits.float(), dim=1)
    pi = log_pi.exp()
    return (pi * (alpha * log_pi - q)).sum(dim=1).mean(), -(pi * log_pi).sum(dim=1)


class SugarlSacAgent(FovealAgent):
    """Acts and learns; every hyperparameter in SacConfig. SUGARL-DQN's replay, PVM input, update schedule
    and inverse models (`dqn.FovealAgent`); its own networks, acting, update and checkpoints.

    `act` (explore=True) is one agent step. `update(batch)` is one SUGARL-SAC update: `update_inverse`
    (r_sugarl), `update_critic`, `update_actor`, `update_alpha` (auto), then the target copy when due.
    """

    family_name = "sac"   # its entry in sugarl_ros.core.agents.FAMILIES

    MODULES = ("q1", "q2", "q1_target", "q2_target", "actor", "inverse")
    OPTIMISERS = ("q_opt", "actor_opt", "inverse_opt", "alpha_opt")
    TITLE, FORMAT, ACTING_FORMAT, ACTING_MODULES, ACTING_WHAT = "SUGARL-SAC", SAC_FORMAT, SAC_ACTING_FORMAT, ("actor",), "the actor"
    OBSERVATION_FIELDS, config_type = OBSERVATION_FIELDS, SacConfig

    def __init__(self, motor: int, grid: FoveaGrid, channels: int = 1, cfg: SacConfig = SacConfig(),
                 game: str = "boxing", device: str | None = None, seed: int = 0, backend: str = "atari") -> None:
        super().__init__(motor, grid, channels, cfg, game, device, seed, backend)
        inputs = pvm_channels(channels, cfg)
        net = lambda: QNetwork(inputs, grid.frame, motor, self.sensory, False, self.bf16)  # noqa: E731
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.q1, self.q2, self.actor = net().to(self.device), net().to(self.device), net().to(self.device)
            self.q1_target, self.q2_target = net().to(self.device), net().to(self.device)
            self.inverse = self.inverse_models(inputs)
        for online, target in ((self.q1, self.q1_target), (self.q2, self.q2_target)):
            target.load_state_dict(online.state_dict())
            target.requires_grad_(False)
        self.q_opt = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=cfg.q_lr, eps=cfg.adam_eps,
                                      fused=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.policy_lr, eps=cfg.adam_eps, fused=True)
        self.inverse_opt = torch.optim.Adam(self.inverse.parameters(), lr=cfg.policy_lr, fused=True)
        # log alpha of the motor and the sensory head; learned only with alpha_mode auto
        self.log_alpha = torch.full((2,), math.log(cfg.alpha), device=self.device, requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.q_lr, eps=cfg.adam_eps)
        self.target_entropy = cfg.target_entropy_scale * torch.log(torch.tensor([float(motor), float(self.sensory)],
                                                                                device=self.device))

    @property
    def learned_sensory(self) -> bool:
        return self.cfg.sensory_policy == "learned"

    @property
    def alphas(self) -> torch.Tensor:
        """(alpha of the motor head, alpha of the sensory head), detached."""
        return self.log_alpha.detach().exp()

    # --- acting -------------------------------------------------------------------------------
    def _draw(self, logits: torch.Tensor, sample: bool) -> int:
        if not sample:
            return int(logits.argmax())
        p = torch.softmax(logits.double(), dim=0).cpu().numpy()
        return int(self.rng.choice(len(p), p=p / p.sum()))

    def act(self, obs: np.ndarray, explore: bool = True, episode_step: int = 0) -> tuple[int, int]:
        """(motor action, sensory option) for one PVM observation (C', H, W) uint8: uniform at random during
        the warm-up (explore, before `learning_starts`), else drawn from the actor's heads."""
        if explore and self.step < self.cfg.learning_starts:
            motor, sensory = int(self.rng.integers(self.motor)), int(self.rng.integers(self.sensory))
        else:
            with torch.no_grad():
                motor_logits, sensory_logits = self.actor(self.prep(torch.as_tensor(obs)[None]))
            sample = explore or not self.cfg.greedy_eval
            motor, sensory = self._draw(motor_logits[0], sample), self._draw(sensory_logits[0], sample)
        if explore:
            self.step += 1
        return self.scripted(motor, sensory, episode_step)

    # --- learning -------------------------------------------------------------------------------
    def target(self, batch, r_sugarl: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """r_env + beta r_sugarl + gamma (V^o(o') + V^s(o')) (N,) of the target soft-Q networks under the
        actor, zero bootstrap at a true terminal. A scripted view: the motor head's V alone."""
        with torch.no_grad():
            alpha = self.alphas
            motor_logits, sensory_logits = self.actor(next_obs)
            (m1, s1), (m2, s2) = self.q1_target(next_obs), self.q2_target(next_obs)
            future = soft_value(motor_logits, torch.min(m1, m2), alpha[0])
            if self.learned_sensory:
                future = future + soft_value(sensory_logits, torch.min(s1, s2), alpha[1])
            reward, boot = self.reward(batch, r_sugarl)
            return reward + self.cfg.gamma * boot * future

    def joint_q(self, network, obs: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor) -> torch.Tensor:
        """Q^o(o, a^o) + Q^s(o, a^s) (N,) of one soft-Q network (Q^o alone for a scripted view, and where a
        step took no sensory option, STAY)."""
        q_motor, q_sensory = network(obs)
        value = q_motor.gather(1, motor[:, None])[:, 0]
        if self.learned_sensory:
            value = value + torch.where(sensory != STAY, q_sensory.gather(1, sensory.clamp(min=0)[:, None])[:, 0], 0.0)
        return value

    def update_critic(self, obs: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor,
                      target: torch.Tensor) -> dict[str, float]:
        q1, q2 = self.joint_q(self.q1, obs, motor, sensory), self.joint_q(self.q2, obs, motor, sensory)
        loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.q_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.q_opt.step()
        self.q_updates += 1
        return {"q_loss": float(loss.detach()) / 2, "q": float(q1.detach().mean()), "target": float(target.mean())}

    def update_actor(self, obs: torch.Tensor) -> tuple[dict[str, float], torch.Tensor]:
        """The actor's step on both heads (the sensory one where it is learned); returns its metrics and the
        entropy of each head per sample (2, N), for the temperature."""
        alpha = self.alphas
        with torch.no_grad():
            (m1, s1), (m2, s2) = self.q1(obs), self.q2(obs)
        motor_logits, sensory_logits = self.actor(obs)
        loss, motor_entropy = policy_loss(motor_logits, torch.min(m1, m2), alpha[0])
        sensory_loss, sensory_entropy = policy_loss(sensory_logits, torch.min(s1, s2), alpha[1])
        if self.learned_sensory:
            loss = loss + sensory_loss
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        entropy = torch.stack([motor_entropy, sensory_entropy]).detach()
        return {"actor_loss": float(loss.detach()), "entropy_motor": float(entropy[0].mean()),
                "entropy_sensory": float(entropy[1].mean())}, entropy

    def update_alpha(self, entropy: torch.Tensor) -> dict[str, float]:
        """alpha_mode auto: each head's log alpha descends alpha (H - H_target), so alpha grows while the
        head's entropy is below its target and shrinks above it."""
        if self.cfg.alpha_mode != "auto":
            return {}
        gap = entropy.mean(dim=1) - self.target_entropy
        if not self.learned_sensory:
            gap = gap * torch.tensor([1.0, 0.0], device=self.device)
        loss = (self.log_alpha.exp() * gap).sum()
        self.alpha_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.alpha_opt.step()
        return {"alpha_loss": float(loss.detach())}

    def copy_targets(self) -> None:
        tau = self.cfg.tau
        with torch.no_grad():
            for online, target in ((self.q1, self.q1_target), (self.q2, self.q2_target)):
                for p, t in zip(online.parameters(), target.parameters()):
                    t.lerp_(p, tau)

    def learn(self, batch, obs: torch.Tensor, next_obs: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor,
              r_sugarl: torch.Tensor) -> dict[str, float]:
        """SUGARL-SAC's learner step (`FovealAgent.update`): the critic, the actor, then (auto) the temperature."""
        metrics = self.update_critic(obs, motor, sensory, self.target(batch, r_sugarl, next_obs))
        actor_metrics, entropy = self.update_actor(obs)
        return {**metrics, **actor_metrics, **self.update_alpha(entropy)}

    def schedule_metrics(self, due_at: int) -> dict[str, float]:
        alpha = self.alphas
        return {"alpha_motor": float(alpha[0]), "alpha_sensory": float(alpha[1])}

    # --- checkpoints ----------------------------------------------------------------------------
    def extra_state(self) -> dict:
        return {"log_alpha": self.log_alpha.detach().cpu()}

    def restore_extra(self, state: dict) -> None:
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])


class SacFamily(DqnFamily):
    """SUGARL-SAC as a registered family: SUGARL-DQN's spaces, view and replay, its own agent and checkpoints."""

    name, title, config_type, default_backend, agent_type = "sac", "SUGARL-SAC", SacConfig, "atari", SugarlSacAgent
    formats = (SAC_FORMAT, SAC_ACTING_FORMAT)
    update_fields = ("update", "agent_step", "wall_s", "q_loss", "q", "target", "actor_loss", "entropy_motor",
                     "entropy_sensory", "alpha_motor", "alpha_sensory", "alpha_loss", "inverse_loss",
                     "inverse_heldout_error", "inverse_own_error", "inverse_blind_error", "r_sugarl", "updates_per_s")
    plot_panels = (({"q_loss": "soft TD"}, "soft-Q loss"), ({"q": "Q(o, a)", "target": "target"}, "Q values (batch mean)"),
                   ({"entropy_motor": "motor", "entropy_sensory": "sensory"}, "policy entropy"),
                   ({"inverse_heldout_error": "held-out", "inverse_own_error": "own samples",
                     "inverse_blind_error": "blind guess"}, "inverse model: 1 - p(a)"),
                   ({"r_sugarl": "r_sugarl"}, "r_sugarl (batch mean)"))

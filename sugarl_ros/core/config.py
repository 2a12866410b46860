"""The agent families' configs, every hyperparameter in one dataclass each: SUGARL-DrQ's `AgentConfig`
(YAML files override its defaults: `load_config`), SUGARL-DQN's `DqnConfig` and SUGARL-SAC's `SacConfig`;
defaults are the paper's."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import yaml

from sugarl_ros.core import params

PVM_MODES = ("stack", "max", "reproject", "lstm", "reproject_lstm")
SENSORY_POLICIES = ("learned", "fixed", "random", "raster")
MOTOR_POLICIES = ("learned", "random")
RANDOM_MOTOR_VALUES = ("uniform", "sign")
WARMUP_CAMERAS = ("uniform", "still", "sweep")
SUGARL_REWARDS = ("negative", "information", "positive", "none")
SUGARL_NSTEPS = ("sum", "once")
INVERSE_INPUTS = ("shared_features", "own_encoder")
INVERSE_READOUTS = ("flatten", "pool")
INVERSE_FRAMES = ("pair", "difference")
BF16_SCOPES = ("convs", "all_but_outputs")
# the precision modes AgentConfig offers, by name: its fields for each (benches and tests run them side by side)
PRECISIONS = {"fp32": {"bf16": False}, **{f"bf16 {scope}": {"bf16": True, "bf16_scope": scope} for scope in BF16_SCOPES}}
# beta: the average env return per *simulator control step* of a reference agent (the paper's tables,
# action repeat 1): Lift 0.3, the other robosuite tasks 0.2. Scaled by action_repeat per agent step.
TASK_BETA = {"Lift": 0.3}
DEFAULT_BETA = 0.2


@dataclass(frozen=True)
class AgentConfig:
    """SUGARL-DrQ (after DrQ-v2) with its ablation switches; defaults follow the paper."""

    # optimisation
    lr: float = 1e-4                   # Adam learning rate of every module
    batch_size: int = 256              # transitions per update
    gamma: float = 0.99                # discount; the replay's n-step targets use this one value
    n_step: int = 3                    # n-step returns, bootstrapped from the observation n' <= n steps ahead
    tau: float = 0.01                  # soft update rate of the target critic
    replay_size: int = 100_000         # replay capacity in agent steps (single uint8 frames)
    learning_starts: int = 8_000       # agent steps of uniform random actions before learning (paper, Robosuite)
    update_every: int = 2              # agent steps per update once learning has started (paper)
    # networks
    feature_dim: int = 50              # trunk output (Linear + LayerNorm + tanh on the conv features)
    hidden_dim: int = 1024             # width of every MLP (actor heads, Q heads, inverse model)
    # exploration (DrQ-v2): uniform before learning_starts, then mean + N(0, std^2), unclipped when acting
    std_start: float = 1.0             # acting noise std at step 0 ...
    std_end: float = 0.1               # ... falling linearly to this ...
    std_steps: int = 50_000            # ... over this many agent steps
    std_clip: float = 0.3              # clip of the noise in the TD target and the actor loss only
    warmup_camera: str = "uniform"     # camera before learning_starts: uniform (DrQ-v2) | still | sweep (a random turn, then still)
    warmup_sweep_steps: int = 30       # sweep: a warm-up episode starts with a turn of 0..this many agent steps
    # augmentation
    shift_pad: int = 4                 # random-shift augmentation: pad and crop back by up to this many pixels
    # PVM (reproject_lstm: reprojected frames fed to the LSTM)
    pvm_mode: str = "stack"            # stack | max | reproject | lstm | reproject_lstm
    frame_stack: int = 3               # PVM memory length B (1: the no-PVM ablation)
    lstm_neck: int = 128               # LSTM modes: per-frame Linear+LayerNorm+tanh from conv features to this
    lstm_hidden: int = 256             # LSTM modes: hidden size of the LSTM over the B frames
    # SUGARL: sensorimotor reward r = -mean squared inverse-model error, weighted by beta
    sugarl_reward: str = "negative"    # negative (paper) | information: max(0, blind - error), once it beats blind | positive | none
    sugarl_heldout: bool = True        # r_sugarl from cross-fitted inverse models not trained on it (false: own samples, paper's code)
    informative_margin: float = 0.05   # information: r_sugarl starts once held-out error < (1 - this) x blind (not a noisy crossing)
    sugarl_nstep: str = "sum"          # sum: beta r_sugarl of every step of the n-step window (paper) | once: step t only (ref. code)
    beta: float = -1.0                 # per agent step; negative: the task's per-control-step value x action_repeat
    inverse_input: str = "own_encoder" # own_encoder: its own conv on frame pairs | shared_features: MLP on detached shared features
    inverse_readout: str = "flatten"   # own_encoder: flatten (DrQ-v2's trunk on every conv feature) | pool (channel mean and max)
    inverse_frames: str = "pair"       # own_encoder reads (o_t, o_t+1) | difference: (o_t+1, o_t+1 - o_t), the motion as its own channels
    inverse_lr: float = 1e-4           # Adam learning rate of the inverse models
    inverse_stabilise: bool = False    # own_encoder: turn o_t into o_t+1's camera orientation (poses, K): the scene's motion, not the turn
    joint_learning: bool = True        # Q^o + Q^s on one target; False: each head its own target
    single_policy: bool = False        # one head over concat(motor, sensory), env reward only
    sensory_policy: str = "learned"    # learned | fixed (camera holds still) | random | raster (yaw x pitch sweep)
    # diagnostics, not paper settings (configs/look.yaml: can the camera learn to look from r_sugarl alone?)
    motor_policy: str = "learned"      # learned | random: random motor actions (random_motor_scale, _values, _hold)
    random_motor_scale: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)  # random motor amplitude per dimension (0: held)
    random_motor_values: str = "uniform"  # uniform: in [-amplitude, amplitude] | sign: -amplitude or +amplitude (largest motion)
    random_motor_hold: int = 1         # the random motor policy draws a new action every this many agent steps
    env_reward_weight: float = 1.0     # weight of r_env in the training reward (0: r_sugarl alone)
    # speed
    bf16: bool = True                  # bfloat16 where the device computes it natively (CUDA, CPU with AMX or AVX512-BF16)
    bf16_scope: str = "convs"          # convs | all_but_outputs: also trunks, hidden MLP layers (1.17x faster; failed a toy test)
    channels_last: bool = True         # channels_last memory format for the convolutions

    def __post_init__(self) -> None:
        positive = ("lr", "inverse_lr", "random_motor_hold", "batch_size", "n_step", "replay_size", "update_every", "feature_dim",
                    "hidden_dim", "std_steps", "frame_stack", "lstm_neck", "lstm_hidden")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if not 0 <= self.informative_margin < 1:
            raise ValueError(f"informative_margin must be in [0, 1), got {self.informative_margin!r}")
        for name, low, high in (("gamma", 0.0, 1.0), ("tau", 0.0, 1.0), ("std_clip", 0.0, 10.0)):
            if not low < getattr(self, name) <= high:
                raise ValueError(f"{name} must be in ({low}, {high}], got {getattr(self, name)!r}")
        if not 0 < self.std_end <= self.std_start:
            raise ValueError(f"std schedule needs 0 < std_end <= std_start, got {self.std_start} -> {self.std_end}")
        for name in ("shift_pad", "learning_starts", "warmup_sweep_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.replay_size <= self.frame_stack + self.n_step:
            raise ValueError(f"replay_size {self.replay_size} must exceed frame_stack + n_step")
        for name, allowed in (("pvm_mode", PVM_MODES), ("sugarl_reward", SUGARL_REWARDS), ("sugarl_nstep", SUGARL_NSTEPS),
                              ("sensory_policy", SENSORY_POLICIES), ("inverse_input", INVERSE_INPUTS),
                              ("motor_policy", MOTOR_POLICIES), ("random_motor_values", RANDOM_MOTOR_VALUES),
                              ("inverse_readout", INVERSE_READOUTS), ("warmup_camera", WARMUP_CAMERAS),
                              ("inverse_frames", INVERSE_FRAMES), ("bf16_scope", BF16_SCOPES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.inverse_stabilise and self.inverse_input != "own_encoder":
            raise ValueError("inverse_stabilise turns the frames of a pair: it needs inverse_input own_encoder")
        if not self.joint_learning and not self.single_policy and self.sensory_policy == "learned" \
                and self.sugarl_reward == "none":
            raise ValueError("joint_learning false with sugarl_reward none leaves the sensory critic Q^s without any "
                             "reward: use joint learning, a sugarl_reward or a scripted sensory_policy")
        scale = self.random_motor_scale
        if not isinstance(scale, (tuple, list)) or not scale or \
                not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1 for v in scale):
            raise ValueError(f"random_motor_scale must be a list of amplitudes in [0, 1], got {scale!r}")
        object.__setattr__(self, "random_motor_scale", tuple(float(v) for v in scale))   # YAML gives a list
        if not (isinstance(self.env_reward_weight, (int, float)) and 0 <= self.env_reward_weight < float("inf")):
            raise ValueError(f"env_reward_weight must be a number >= 0, got {self.env_reward_weight!r}")
        if self.beta is None:             # the earlier spelling of "the task's value" (a ROS parameter cannot be null)
            object.__setattr__(self, "beta", -1.0)
        if not isinstance(self.beta, (int, float)) or isinstance(self.beta, bool) or self.beta != self.beta:
            raise ValueError(f"beta must be a number (negative: the task's value), got {self.beta!r}")

    def beta_for(self, task: str, action_repeat: int) -> float:
        """beta per agent step: the configured value, else the paper's per-control-step value of the task
        (Lift 0.3, other robosuite tasks 0.2) times action_repeat, since an agent step's env reward sums
        action_repeat control steps."""
        if self.beta >= 0:
            return float(self.beta)
        if action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1, got {action_repeat}")
        return TASK_BETA.get(task, DEFAULT_BETA) * action_repeat

    @property
    def uses_sugarl(self) -> bool:
        """r_sugarl trains a learned sensory policy; the single-policy and scripted-camera baselines are
        DrQ on the env reward (as the reference code's raster agent)."""
        return self.sugarl_reward != "none" and not self.single_policy and self.sensory_policy == "learned"


DQN_PVM_MODES = ("stack", "max")
DQN_SENSORY_POLICIES = ("learned", "random", "raster", "static")
DQN_SUGARL_REWARDS = ("negative", "information")
DQN_COINS = ("per_head", "one")
# beta of SUGARL-DQN per game: the reference code's get_sugarl_reward_scale_atari (4 x a per-game scale);
# games not listed there take its default 4/200.
GAME_BETA = {**dict.fromkeys(("alien", "assault", "asterix", "battle_zone", "seaquest", "qbert", "private_eye",
                              "road_runner"), 4 / 100),
             **dict.fromkeys(("kangaroo", "krull", "chopper_command", "demon_attack"), 4 / 200),
             **dict.fromkeys(("up_n_down", "frostbite", "ms_pacman", "amidar", "gopher", "boxing"), 4 / 50),
             **dict.fromkeys(("hero", "jamesbond", "kung_fu_master"), 4 / 25),
             "crazy_climber": 4 / 20, "freeway": 4 / 1600, "pong": 4 / 800, "bank_heist": 4 / 250, "breakout": 4 / 35}
DEFAULT_GAME_BETA = 4 / 200


def _check_atari_agent(cfg, choices: tuple[tuple[str, tuple], ...]) -> None:
    """What SUGARL-DQN's and SUGARL-SAC's configs check alike: the replay against the PVM, the choices, the
    weight of r_env and beta (ValueError names the field)."""
    if cfg.replay_size <= cfg.frame_stack + 1:
        raise ValueError(f"replay_size {cfg.replay_size} must exceed frame_stack + 1")
    for name, allowed in (("pvm_mode", DQN_PVM_MODES), ("sensory_policy", DQN_SENSORY_POLICIES),
                          ("sugarl_reward", DQN_SUGARL_REWARDS), ("motor_policy", MOTOR_POLICIES),
                          ("inverse_frames", INVERSE_FRAMES), *choices):
        if getattr(cfg, name) not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {getattr(cfg, name)!r}")
    if not (isinstance(cfg.env_reward_weight, (int, float)) and 0 <= cfg.env_reward_weight < float("inf")):
        raise ValueError(f"env_reward_weight must be a number >= 0, got {cfg.env_reward_weight!r}")
    if not isinstance(cfg.beta, (int, float)) or isinstance(cfg.beta, bool) or cfg.beta != cfg.beta:
        raise ValueError(f"beta must be a number (negative: the game's value), got {cfg.beta!r}")


def game_beta(beta: float, game: str) -> float:
    """beta of r_sugarl for a game: `beta` where given (>= 0), else the game's (GAME_BETA, the reference code's)."""
    return float(beta) if beta >= 0 else GAME_BETA.get(game, DEFAULT_GAME_BETA)


@dataclass(frozen=True)
class DqnConfig:
    """SUGARL-DQN (the paper's Atari agent, after Nature DQN). The schedule and optimiser are the paper's
    appendix table; where the project differs from the paper (held-out scoring, a coin per head, bf16,
    the PVM), the defaults are the project's and the atari backend's `paper` profile
    (`sugarl_ros.core.backends.atari.PAPER`) switches each back."""

    # what a config written before a field existed meant (checkpoints and run records of then read so)
    IMPLIED: ClassVar[dict[str, Any]] = {"inverse_frames": "pair"}

    # optimisation
    lr: float = 1e-4                   # Adam learning rate of the Q network and the inverse models
    batch_size: int = 32               # transitions per update
    gamma: float = 0.99                # discount
    replay_size: int = 100_000         # replay capacity in agent steps (single uint8 frames)
    learning_starts: int = 80_000      # agent steps before the Q network learns (the inverse models learn from the start)
    update_every: int = 4              # agent steps per update
    target_update: int = 1_000         # agent steps between copies of the Q network into its target
    # exploration: epsilon-greedy
    eps_start: float = 1.0             # epsilon at step 0 ...
    eps_end: float = 0.01              # ... falling linearly to this ...
    eps_steps: int = 100_000           # ... over this many agent steps
    coins: str = "per_head"            # per_head: each head draws its own coin | one: one coin, both random (paper's code)
    # PVM over the canvases (each crop at its own position on a blank frame)
    pvm_mode: str = "stack"            # stack (channels: DQN's 4-frame input) | max (the union of the recent views)
    frame_stack: int = 4               # PVM memory length B
    # the sensory policy and the baselines
    sensory_policy: str = "learned"    # learned (Q^s) | random | raster (grid cells in turn) | static (the start view)
    single_policy: bool = False        # baseline: one Q head over every (motor, sensory) pair, env reward only
    # the learning-to-look diagnostic (not a paper setting): can the crop learn where to look from r_sugarl alone?
    motor_policy: str = "learned"      # learned (Q^o) | random: uniform game actions, in training and evaluation
    env_reward_weight: float = 1.0     # weight of r_env in the TD target (0: r_sugarl alone)
    # SUGARL
    sugarl: bool = True                # r_sugarl = -(1 - p(a^o | o_t, o_t+1)) from an inverse model (softmax head)
    sugarl_reward: str = "negative"    # negative (paper) | information: max(0, p(a^o | o_t, o_t+1) - the blind guess's p(a^o)), never < 0
    sugarl_heldout: bool = True        # r_sugarl from cross-fitted inverse models not trained on it (false: own samples, paper's code)
    inverse_frames: str = "difference"  # the inverse models read (o_t+1 - o_t, o_t+1) | pair: (o_t, o_t+1) (the paper's)
    beta: float = -1.0                 # weight of r_sugarl; negative: the game's value (GAME_BETA, the reference code's)
    clip_reward: bool = True           # r_env clipped to its sign when learning (DQN's; bags keep the game's score)
    # speed
    bf16: bool = True                  # bfloat16 convolutions and Linear where the device computes them natively (1.5x at batch 32)

    def __post_init__(self) -> None:
        for name in ("lr", "batch_size", "replay_size", "update_every", "target_update", "eps_steps", "frame_stack"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {self.learning_starts}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        if not 0 <= self.eps_end <= self.eps_start <= 1:
            raise ValueError(f"epsilon schedule needs 0 <= eps_end <= eps_start <= 1, got {self.eps_start} -> {self.eps_end}")
        _check_atari_agent(self, (("coins", DQN_COINS),))
        if self.single_policy and self.motor_policy != "learned":
            raise ValueError("single_policy picks the game action in its one head: it needs motor_policy learned")
        if self.single_policy and self.sensory_policy != "learned":
            raise ValueError("single_policy learns the view in its one head: it needs sensory_policy learned")

    def beta_for(self, game: str) -> float:
        return game_beta(self.beta, game)

    @property
    def uses_sugarl(self) -> bool:
        """r_sugarl trains a learned sensory head; the baselines (scripted views, single policy) are DQN on the
        env reward, as for SUGARL-DrQ."""
        return self.sugarl and not self.single_policy and self.sensory_policy == "learned"


SAC_ALPHA_MODES = ("fixed", "auto")


@dataclass(frozen=True)
class SacConfig:
    """SUGARL-SAC (the paper's second Atari agent): discrete soft actor-critic with twin soft-Q networks and
    a categorical actor, each a Nature-DQN stem with a motor and a sensory head, and r_sugarl in the soft
    target. Schedule and optimisers are the reference code's (`sac_atari_sugarl.py`) but for the replay
    (SUGARL-DQN's 100k, the paper's; the script's default is 1M); the temperature is the paper's best,
    alpha fixed at 0.2 (its table: auto-tuned alpha scored lower). The PVM, start view
    and the project's improvements follow the atari backend's profile as for SUGARL-DQN."""

    # what a config written before a field existed meant (checkpoints and run records of then read so)
    IMPLIED: ClassVar[dict[str, Any]] = {"inverse_frames": "pair"}

    # optimisation
    q_lr: float = 3e-4                 # Adam learning rate of the twin soft-Q networks (and of the temperature)
    policy_lr: float = 3e-4            # Adam learning rate of the actor and of the inverse models
    adam_eps: float = 1e-4             # Adam epsilon of the Q, actor and temperature optimisers (the reference's)
    batch_size: int = 64               # transitions per update
    gamma: float = 0.99                # discount
    replay_size: int = 100_000         # replay capacity in agent steps (single uint8 frames)
    learning_starts: int = 20_000      # agent steps of uniform random actions before Q and the actor learn (inverse models: from the start)
    update_every: int = 4              # agent steps per update
    target_update: int = 8_000         # agent steps between copies of the soft-Q networks into their targets
    tau: float = 1.0                   # target <- tau Q + (1 - tau) target at each copy (1: replaced)
    # temperature
    alpha: float = 0.2                 # entropy weight of each head (auto: its starting value)
    alpha_mode: str = "fixed"          # fixed | auto: each head's alpha tuned toward target_entropy_scale x log(its options)
    target_entropy_scale: float = 0.2  # auto: the target entropy as a share of the uniform policy's (the reference's)
    greedy_eval: bool = False          # evaluation takes each head's most probable action (false: samples, the reference's)
    # PVM over the canvases, as SUGARL-DQN's
    pvm_mode: str = "stack"            # stack (channels) | max (the union of the recent views)
    frame_stack: int = 4               # PVM memory length B
    # the sensory policy and the baselines
    sensory_policy: str = "learned"    # learned (the actor's sensory head) | random | raster | static (the start view)
    motor_policy: str = "learned"      # learned | random: uniform game actions (the learning-to-look diagnostic)
    env_reward_weight: float = 1.0     # weight of r_env in the soft target (0: r_sugarl alone)
    # SUGARL
    sugarl: bool = True                # r_sugarl = -(1 - p(a^o | o_t, o_t+1)) in the soft target (false: the baseline without it)
    sugarl_reward: str = "negative"    # negative (paper) | information: max(0, p(a^o | o_t, o_t+1) - the blind guess's p(a^o))
    sugarl_heldout: bool = True        # r_sugarl from cross-fitted inverse models not trained on it (false: own samples, paper's code)
    inverse_frames: str = "difference"  # the inverse models read (o_t+1 - o_t, o_t+1) | pair: (o_t, o_t+1) (the paper's)
    beta: float = -1.0                 # weight of r_sugarl; negative: the game's value (GAME_BETA, the reference code's)
    clip_reward: bool = True           # r_env clipped to its sign when learning (bags keep the game's score)
    # speed
    bf16: bool = True                  # bfloat16 convolutions and Linear where the device computes them natively

    def __post_init__(self) -> None:
        for name in ("q_lr", "policy_lr", "adam_eps", "batch_size", "replay_size", "update_every", "target_update",
                     "frame_stack", "alpha"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {self.learning_starts}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma!r} and {self.tau!r}")
        if not 0 < self.target_entropy_scale < 1:
            raise ValueError(f"target_entropy_scale must be in (0, 1), got {self.target_entropy_scale!r}")
        _check_atari_agent(self, (("alpha_mode", SAC_ALPHA_MODES),))

    def beta_for(self, game: str) -> float:
        return game_beta(self.beta, game)

    @property
    def uses_sugarl(self) -> bool:
        """r_sugarl trains a learned sensory head; the baselines (scripted views, no r_sugarl) learn on r_env."""
        return self.sugarl and self.sensory_policy == "learned"


def load_config(path: str | Path | None = None, **overrides: Any) -> AgentConfig:
    """AgentConfig from a YAML mapping (and keyword overrides); unknown keys and bad values name themselves."""
    values: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        try:
            loaded = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"cannot read config {path}: {exc}") from exc
        if loaded is not None and not isinstance(loaded, dict):
            raise ValueError(f"config {path} must be a YAML mapping, got {type(loaded).__name__}")
        values.update(loaded or {})
    values.update(overrides)
    known = {f.name for f in dataclasses.fields(AgentConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown config keys {unknown} in {path or 'overrides'}; known keys: {sorted(known)}")
    return AgentConfig(**values)


def defaults_yaml() -> str:
    """config/agent.yaml: every AgentConfig field with its default and comment."""
    return params.defaults_yaml(AgentConfig, "python -m sugarl_ros.core.config > config/agent.yaml")


if __name__ == "__main__":
    from sugarl_ros.core import config   # the importable module (not __main__), so the header names it

    print(config.defaults_yaml(), end="")

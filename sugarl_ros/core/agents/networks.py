"""The networks of SUGARL-DrQ (after DrQ-v2): the conv encoder, the LSTM PVM encoder, the actor, the factored
twin critic and the inverse models behind r_sugarl, and the numerics they share.

Numerics: the convolutions run in bfloat16 when `bf16` is on and the device computes bfloat16
natively (`native_bf16`: CUDA, or a CPU with AMX or AVX512-BF16; elsewhere oneDNN emulates it at ~1/4
of fp32's speed, so fp32 runs instead). `bf16_hidden` (`bf16_scope: all_but_outputs`) extends it to the
trunks' Linear and the hidden layers of every MLP, as mixed precision does on a GPU. Always float32: the
last Linear of every head (OutputLinear: Q values, action means, inverse predictions), LayerNorm
statistics, and whatever the agent computes from their outputs (bf16 cannot resolve a 0.01 reward
difference at |Q| ~ 60).
"""
from __future__ import annotations

import contextlib

import torch
import torch.nn as nn
import torch.nn.functional as F

from sugarl_ros.core.agents.sugarl import prediction_error
from sugarl_ros.core.config import AgentConfig

# oneDNN's fused convolution + ReLU (inference only); absent in builds without mkldnn.
_FUSED_CONV_RELU = getattr(getattr(torch.ops, "mkldnn", None), "_convolution_pointwise", None) \
    if torch.backends.mkldnn.is_available() else None


NO_BF16 = "SUGARL_NO_BF16"   # set (to 1) in the environment: behave as a device that cannot compute bf16 at all


def native_bf16(device: torch.device) -> bool:
    """The device computes bfloat16 natively: CUDA with bf16, or a CPU with AMX or AVX512-BF16 (measured on
    an AVX-512 CPU without them: a bf16 matmul at ~1/4 of fp32's speed); never with SUGARL_NO_BF16 set."""
    import os

    if os.environ.get(NO_BF16):
        return False
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    cpu = getattr(torch, "cpu", None)
    checks = [getattr(cpu, name, None) for name in ("_is_amx_tile_supported", "_is_avx512_bf16_supported")]
    return any(check() for check in checks if check is not None)



def bf16_unsupported(device: torch.device | str = "cpu") -> str:
    """Why bfloat16 convolutions cannot run on `device` at all ('' : they can, natively or emulated by
    oneDNN). An AVX2-only CPU has no bf16 path ('bf16 path needs the cpu support avx_ne_convert or
    avx512bw, avx512vl and avx512dq'); benches skip the bf16 modes there and say so."""
    import os

    if os.environ.get(NO_BF16):
        return f"{NO_BF16} is set"
    device = torch.device(device)
    encoder = Encoder(9, 32, bf16=True).to(device)   # the project's encoder, with and without autograd
    try:
        encoder(torch.zeros(1, 9, 32, 32, device=device)).sum().backward()
        with torch.no_grad():
            encoder(torch.zeros(1, 9, 32, 32, device=device))
    except RuntimeError as exc:
        return str(exc).splitlines()[0]
    return ""


def weight_init(m: nn.Module) -> None:
    """DrQ-v2's init: orthogonal weights (ReLU gain for convolutions), zero biases."""
    if isinstance(m, nn.Linear):
        nn.init.orthogonal_(m.weight.data)
        if m.bias is not None:
            m.bias.data.fill_(0.0)
    elif isinstance(m, nn.Conv2d):
        nn.init.orthogonal_(m.weight.data, nn.init.calculate_gain("relu"))
        if m.bias is not None:
            m.bias.data.fill_(0.0)


@contextlib.contextmanager
def frozen(module: nn.Module):
    """Parameters of `module` need no gradient inside the block (restored after)."""
    flags = [p.requires_grad for p in module.parameters()]
    module.requires_grad_(False)
    try:
        yield module
    finally:
        for p, flag in zip(module.parameters(), flags):
            p.requires_grad_(flag)


def hidden_precision(x: torch.Tensor, bf16: bool):
    """The region of a module's trunk and hidden MLP layers: bfloat16 autocast with `bf16`
    (`bf16_scope: all_but_outputs`); their output layers and LayerNorms compute in float32 whatever it says."""
    return torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=bf16)


class OutputLinear(nn.Linear):
    """A head's last Linear (a Q value, an action mean, an inverse-model prediction): input, weights and
    result in the weights' dtype (float32) inside a bfloat16 region too (bf16 resolves 0.25 at |Q| ~ 60,
    coarser than beta * r_sugarl)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, enabled=False):
            return F.linear(x.to(self.weight.dtype), self.weight, self.bias)


class FloatLayerNorm(nn.LayerNorm):
    """LayerNorm whose statistics and result are in its weights' dtype (float32) inside a bfloat16 region too."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, enabled=False):
            return F.layer_norm(x.to(self.weight.dtype), self.normalized_shape, self.weight, self.bias, self.eps)


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), OutputLinear(hidden, out))


def trunk(repr_dim: int, feature_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(repr_dim, feature_dim), FloatLayerNorm(feature_dim), nn.Tanh())


class Encoder(nn.Module):
    """DrQ-v2 conv encoder: 4 conv layers of 32 filters (first stride 2) on pixels scaled to [-0.5, 0.5].

    uint8 (or float 0..255) pixels (N,C,H,W) -> float32 features (N, repr_dim). With `bf16` the
    convolutions run in bfloat16 (autocast); the features come out float32. With `difference` the input
    is a frame pair (o, o'), channels C/2 each, and the first convolution's weights read o' and o' - o.
    """

    def __init__(self, channels: int, image_size: int, bf16: bool = False, difference: bool = False) -> None:
        super().__init__()
        self.bf16 = bf16
        self.difference = difference
        self.first = nn.Conv2d(channels, 32, 3, stride=2)
        self.rest = nn.Sequential(nn.ReLU(), nn.Conv2d(32, 32, 3, stride=1), nn.ReLU(),
                                  nn.Conv2d(32, 32, 3, stride=1), nn.ReLU(),
                                  nn.Conv2d(32, 32, 3, stride=1), nn.ReLU())
        side = (image_size - 3) // 2 + 1 - 6
        if side < 1:
            raise ValueError(f"image size {image_size} is too small for the encoder (at least 17 pixels)")
        self.repr_dim = 32 * side * side

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The scaling x / 255 - 0.5 is folded into the first (unpadded) convolution's weights and bias:
        the same function, without two full-size elementwise passes over the input. Without autograd
        on the CPU, oneDNN's fused conv+ReLU runs each layer in one pass (same result)."""
        dtype = torch.bfloat16 if self.bf16 else torch.float32
        weight = self.first.weight
        if self.difference:   # weights (W_frame, W_diff) on (o', o' - o) are (-W_diff, W_frame + W_diff) on (o, o')
            half = weight.shape[1] // 2
            weight = torch.cat([-weight[:, half:], weight[:, :half] + weight[:, half:]], dim=1)
        w, b = weight * (1.0 / 255.0), self.first.bias - 0.5 * weight.sum(dim=(1, 2, 3))
        x = obs.to(dtype, memory_format=torch.channels_last)
        if not torch.is_grad_enabled() and x.device.type == "cpu" and _FUSED_CONV_RELU is not None:
            convs = [(w, b, 2)] + [(m.weight, m.bias, 1) for m in self.rest if isinstance(m, nn.Conv2d)]
            for weight, bias, stride in convs:
                x = _FUSED_CONV_RELU(x, weight.to(dtype), bias.to(dtype), [0, 0], [stride, stride], [1, 1], 1, "relu", [], "")
        else:
            with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=self.bf16):
                x = self.rest(F.conv2d(x, w, b, stride=2))
        # Flatten in (H, W, C) order: a view for channels_last maps (no copy), and just as good a feature order.
        return x.permute(0, 2, 3, 1).flatten(1).float()


class LSTMEncoder(nn.Module):
    """PVM `lstm`: the conv encoder on each frame, a small neck (Linear + LayerNorm + tanh to `neck`
    features per frame), then an LSTM over the B frames (oldest first); its last output is the feature."""

    def __init__(self, frames: int, image_size: int, neck: int, hidden: int, bf16: bool = False, channels: int = 3) -> None:
        super().__init__()
        self.frames, self.channels = frames, channels
        self.conv = Encoder(channels, image_size, bf16)
        self.neck = trunk(self.conv.repr_dim, neck)
        self.lstm = nn.LSTM(neck, hidden, batch_first=True)
        self.repr_dim = hidden

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (N, CB, H, W): the B frames' C channels each, oldest first."""
        n = obs.shape[0]
        per_frame = self.neck(self.conv(obs.reshape(n * self.frames, self.channels, *obs.shape[-2:])))
        out, _ = self.lstm(per_frame.reshape(n, self.frames, -1))
        return out[:, -1]


class Actor(nn.Module):
    """One trunk; a motor head and a sensory head, each its own MLP (or one MLP over both actions for
    the single-policy ablation). Returns the tanh means (motor (N,m), sensory (N,s))."""

    def __init__(self, repr_dim: int, motor_dim: int, sensory_dim: int, cfg: AgentConfig, bf16_hidden: bool = False) -> None:
        super().__init__()
        self.motor_dim, self.bf16_hidden = motor_dim, bf16_hidden
        self.trunk = trunk(repr_dim, cfg.feature_dim)
        if cfg.single_policy:
            self.heads = nn.ModuleList([mlp(cfg.feature_dim, cfg.hidden_dim, motor_dim + sensory_dim)])
        else:
            self.heads = nn.ModuleList([mlp(cfg.feature_dim, cfg.hidden_dim, motor_dim),
                                        mlp(cfg.feature_dim, cfg.hidden_dim, sensory_dim)])

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        with hidden_precision(h, self.bf16_hidden):
            z = self.trunk(h)
            mean = torch.tanh(torch.cat([head(z) for head in self.heads], dim=-1))
        return mean[:, : self.motor_dim], mean[:, self.motor_dim:]


class Critic(nn.Module):
    """Factored twin critic on one trunk: Q^o_i(z, a^o) and Q^s_i(z, a^s), i = 1, 2 (Q^o never sees the
    sensory action, Q^s never the motor action); single-policy ablation: Q_i(z, a^o, a^s).

    The heads form *groups*, each fit to one TD target: joint learning [Q^o + Q^s]; separate [Q^o], [Q^s];
    single policy [Q]. `forward` gives each group's twins (Q_1, Q_2), the sums of its heads' copies i,
    for the critic loss; `values` gives each group's value for the TD target and the actor loss: the
    minimum over the twins of those sums, min_i (Q^o_i + Q^s_i) for a joint group. Clipped double Q
    belongs on what is fitted: only the sums are, so the twins may split a state value f_i(o) between
    their heads any way, and the per-head min_i Q^o_i + min_i Q^s_i of the reference code subtracts about
    |f_1 - f_2| from every target, compounding over ~1/(1-gamma) steps (`split_gap` measures it).
    """

    def __init__(self, repr_dim: int, motor_dim: int, sensory_dim: int, cfg: AgentConfig, bf16_hidden: bool = False) -> None:
        super().__init__()
        self.trunk = trunk(repr_dim, cfg.feature_dim)
        self.single, self.joint, self.bf16_hidden = cfg.single_policy, cfg.joint_learning, bf16_hidden
        f, hid = cfg.feature_dim, cfg.hidden_dim
        if self.single:
            self.q_joint = nn.ModuleList([mlp(f + motor_dim + sensory_dim, hid, 1) for _ in range(2)])
        else:
            self.q_motor = nn.ModuleList([mlp(f + motor_dim, hid, 1) for _ in range(2)])
            self.q_sensory = nn.ModuleList([mlp(f + sensory_dim, hid, 1) for _ in range(2)])

    def heads(self, h: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor) -> dict[str, tuple[torch.Tensor, ...]]:
        """The raw twin heads: {"motor": (Q^o_1, Q^o_2), "sensory": (Q^s_1, Q^s_2)} or {"joint": (Q_1, Q_2)}."""
        with hidden_precision(h, self.bf16_hidden):
            z = self.trunk(h)
            run = lambda qs, *a: tuple(q(torch.cat([z, *a], dim=-1)).squeeze(-1) for q in qs)  # noqa: E731
            if self.single:
                return {"joint": run(self.q_joint, motor, sensory)}
            return {"motor": run(self.q_motor, motor), "sensory": run(self.q_sensory, sensory)}

    def groups(self) -> list[tuple[str, ...]]:
        if self.single:
            return [("joint",)]
        return [("motor", "sensory")] if self.joint else [("motor",), ("sensory",)]

    def forward(self, h: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return self.twins(self.heads(h, motor, sensory))

    def twins(self, q: dict[str, tuple[torch.Tensor, ...]]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Each group's twins (Q_1, Q_2) from the raw heads: the sums of its heads' copies i."""
        return [tuple(sum(q[name][i] for name in group) for i in range(2)) for group in self.groups()]

    def values(self, h: torch.Tensor, motor: torch.Tensor, sensory: torch.Tensor) -> list[torch.Tensor]:
        """Each group's value for the TD target and the actor loss (see the class docstring)."""
        return [torch.min(*twins) for twins in self.forward(h, motor, sensory)]

    def split_gap(self, q: dict[str, tuple[torch.Tensor, ...]]) -> float:
        """Mean of min_i (Q^o_i + Q^s_i) - (min_i Q^o_i + min_i Q^s_i) of the joint group, from the raw heads
        (0 without one): how far a per-head min would pull the target down, because only the sums are
        fitted and the twins may split a state value between their heads any way."""
        if self.single or not self.joint:
            return 0.0
        (q1, q2), = self.twins(q)
        return float((torch.min(q1, q2) - torch.min(*q["motor"]) - torch.min(*q["sensory"])).detach().mean())


class InverseModel(nn.Module):
    """u(o_t, o_{t+1}) -> motor action a_t (tanh).

    own_encoder (the paper's text): its own conv encoder on the two consecutive single frames (6
    channels), a trunk and an MLP. The trunk reads every conv feature (`inverse_readout: flatten`,
    DrQ-v2's) or each channel's mean and max over the image (`pool`: where the arm is in the image does
    not change how a motion looks, and 64 features leave far less to memorise than 39,200).
    shared_features (the reference code): a trunk on the concatenated, *detached* shared-encoder
    features of the PVM observations o_t and o_{t+1} (2 repr_dim -> 2 feature_dim), then an MLP.
    """

    def __init__(self, motor_dim: int, image_size: int, repr_dim: int, cfg: AgentConfig, bf16: bool = False,
                 bf16_hidden: bool = False, channels: int = 3) -> None:
        super().__init__()
        self.own_encoder, self.bf16_hidden = cfg.inverse_input == "own_encoder", bf16_hidden
        self.pool = self.own_encoder and cfg.inverse_readout == "pool"
        if self.own_encoder:
            self.encoder = Encoder(2 * channels, image_size, bf16, difference=cfg.inverse_frames == "difference")
            self.trunk = trunk(2 * 32 if self.pool else self.encoder.repr_dim, cfg.feature_dim)
            self.head = mlp(cfg.feature_dim, cfg.hidden_dim, motor_dim)
        else:
            self.trunk = trunk(2 * repr_dim, 2 * cfg.feature_dim)
            self.head = mlp(2 * cfg.feature_dim, cfg.hidden_dim, motor_dim)

    def forward(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """own_encoder: frames (N,3,H,W) uint8; shared_features: shared-encoder features (N, repr_dim)."""
        if self.own_encoder:
            return self.pairs(torch.cat([first, second], dim=1))
        # the trunk's Linear on [first, second] as two matmuls on its weight's halves: the same sum,
        # without writing a (N, 2 repr_dim) concatenation of the features first
        linear, half = self.trunk[0], first.shape[-1]
        with hidden_precision(first, self.bf16_hidden):
            joined = F.linear(first, linear.weight[:, :half]) + F.linear(second, linear.weight[:, half:], linear.bias)
            return torch.tanh(self.head(self.trunk[1:](joined)))

    def pairs(self, frames: torch.Tensor) -> torch.Tensor:
        """own_encoder on frame pairs already joined: (N,2C,H,W) uint8, o_t's channels then o_{t+1}'s.
        With `inverse_frames: difference` the encoder reads o_{t+1} / 255 - 0.5 and (o_{t+1} - o_t) / 255
        instead: the same information, but the motion is there from the first convolution rather than
        something to discover (done on the first convolution's weights: no copy of the frames)."""
        features = self.encoder(frames)
        if self.pool:   # (N, H'W'32) in (H, W, C) order -> each channel's mean and max over the image
            maps = features.unflatten(1, (-1, 32))
            features = torch.cat([maps.mean(1), maps.amax(1)], dim=1)
        with hidden_precision(features, self.bf16_hidden):
            return torch.tanh(self.head(self.trunk(features)))


HELDOUT_EMA = 0.02   # update rate of the running held-out and blind errors (about the last 50 updates)
GATE_AFTER = round(2 / HELDOUT_EMA)   # updates before the gate may open: the running errors average ~50 batches by then


class InverseModels(nn.Module):
    """The inverse models behind r_sugarl and what they are measured by.

    With `sugarl_heldout` there are two, cross-fitted: every episode belongs to one of two folds (a
    fixed hash, `replay.fold_of`), model k trains only on fold k's transitions and scores only the
    other fold's. So a transition's reward always comes from a model that never trained on it, and
    measures what its view shows rather than what a model remembers (a memorising model drives its
    own training error to ~0 whatever the view). Without it, one model trains on and scores the same
    samples (the paper's code).

    Running measures (buffers, so checkpoints keep them), all on transitions the scoring model did
    not train on: `heldout_error` of the inverse models, `blind_error` of the blind guess (the running
    mean action, which sees no image), and `informative_since`, the update at which the held-out error
    first fell below (1 - `informative_margin`) x the blind guess (-1: not yet). Not before update
    GATE_AFTER: until then the running errors hold a few batches' noise (a seed opened the gate at
    update 1, 5% margin or not); the margin keeps a later noisy crossing out. The `information`
    reward is 0 until then.
    """

    def __init__(self, motor_dim: int, image_size: int, repr_dim: int, cfg: AgentConfig, bf16: bool = False,
                 bf16_hidden: bool = False, channels: int = 3) -> None:
        super().__init__()
        self.models = nn.ModuleList([InverseModel(motor_dim, image_size, repr_dim, cfg, bf16, bf16_hidden, channels)
                                     for _ in range(2 if cfg.sugarl_heldout else 1)])
        self.own_encoder = self.models[0].own_encoder
        self.margin = cfg.informative_margin
        self.register_buffer("action_mean", torch.full((motor_dim,), float("nan")))
        self.register_buffer("blind_error", torch.tensor(float("nan")))
        self.register_buffer("heldout_error", torch.tensor(float("nan")))
        self.register_buffer("informative_since", torch.tensor(-1, dtype=torch.int64))

    @property
    def crossfit(self) -> bool:
        return len(self.models) == 2

    @property
    def informative(self) -> bool:
        return int(self.informative_since) >= 0

    @torch.no_grad()
    def track(self, heldout: torch.Tensor, motor: torch.Tensor, update: int) -> dict[str, float]:
        """Update the running measures from one batch: `heldout` (N,) errors of the scoring models and the
        motor actions (N, m) they predicted. The blind guess is scored before this batch moves its mean."""
        first = not bool(torch.isfinite(self.action_mean).all()) or not bool(torch.isfinite(self.heldout_error))
        blind = prediction_error(self.action_mean.expand_as(motor), motor).mean()
        if first:
            self.action_mean.copy_(motor.float().mean(0))
            self.heldout_error.copy_(heldout.mean())
            return {"inverse_heldout_error": float(heldout.mean())}
        self.heldout_error.lerp_(heldout.mean(), HELDOUT_EMA)
        self.blind_error.copy_(blind if not bool(torch.isfinite(self.blind_error)) else self.blind_error.lerp(blind, HELDOUT_EMA))
        self.action_mean.lerp_(motor.float().mean(0), HELDOUT_EMA)
        if not self.informative and update >= GATE_AFTER and bool(self.heldout_error < (1.0 - self.margin) * self.blind_error):
            self.informative_since.fill_(update)
        return {"inverse_heldout_error": float(heldout.mean()), "inverse_blind_error": float(blind)}

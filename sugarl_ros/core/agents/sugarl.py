"""The sensorimotor reward's parts every agent family shares (pure: torch, no ROS).

r_sugarl is the inverse model's error at predicting the motor action a^o_t from (o_t, o_t+1): continuous
actions score -mean squared error (`sugarl_reward`), discrete ones -(1 - p(a | o, o')) (`sugarl_reward_discrete`).
Held out (DESIGN.md): two cross-fitted models, each training on one fold of the episodes and scoring the
other (`fold_pairs`), so a transition's reward never comes from a model that trained on it.
"""
from __future__ import annotations

import torch

def prediction_error(predicted: torch.Tensor, motor: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the motor dimensions, per sample (...,), in float32."""
    return (predicted.float() - motor.float()).pow(2).mean(dim=-1)


def sugarl_reward(predicted: torch.Tensor, motor: torch.Tensor, kind: str = "negative",
                  blind_error: float | None = None) -> torch.Tensor:
    """Per-sample sensorimotor reward from the inverse model's prediction (..., m) of the motor action.

    negative: -mean squared error over the motor dimensions (the paper's); positive (naive ablation):
    exp(-error), always positive; information: max(0, blind_error - error), what seeing adds over the
    blind guess (`blind_error`: the held-out error of predicting the mean action, one number, so the
    reward never pays a motor action for being far from the mean); a view the model cannot read
    earns 0, exactly as a blank one, and with no `blind_error` (the models have not yet beaten the
    blind guess) every view earns 0. Shape (...,): one value per sample, never averaged over the batch.
    """
    error = prediction_error(predicted, motor)
    if kind == "information":
        return torch.zeros_like(error) if blind_error is None else (blind_error - error).clamp(min=0.0)
    return -error if kind == "negative" else torch.exp(-error)


def sugarl_reward_discrete(logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Discrete-action variant: -(1 - p(a | o, o')) per sample."""
    return -(1.0 - torch.softmax(logits.float(), dim=-1).gather(-1, actions.long().unsqueeze(-1)).squeeze(-1))


def fold_pairs(fold: torch.Tensor, crossfit: bool) -> list[tuple[int, torch.Tensor, torch.Tensor]]:
    """(model k, the samples it trains on, the samples it scores) for cross-fitted inverse models: model k
    trains on fold k and scores the other fold, so no sample's reward comes from a model that trained on
    it. Without cross-fitting there is one model, training on and scoring every sample."""
    if not crossfit:
        every = torch.arange(len(fold), device=fold.device)
        return [(0, every, every)]
    return [(k, torch.nonzero(fold == k).squeeze(1), torch.nonzero(fold == 1 - k).squeeze(1)) for k in (0, 1)]

"""The sensorimotor reward's parts every agent family shares (pure: torch, no ROS).

r_sugarl is the inverse model's error at predicting the motor action a^o_t from (o_t, o_t+1): continuous
actions score -mean squared error (`sugarl_reward`), discrete ones -(1 - p(a | o, o')) (`sugarl_reward_discrete`).
Held out (DESIGN.md): two cross-fitted models, each training on one fold of the episodes and scoring the
other (`fold_order`, `fold_pairs`), so a transition's reward never comes from a model that trained on it.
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


def fold_order(fold: torch.Tensor, crossfit: bool) -> tuple[torch.Tensor | None, list[tuple[int, slice, slice]]]:
    """The cross-fitted split as slices: (the samples ordered by fold, a permutation (N,), or None without
    cross-fitting; (model k, the slice of that order it trains on, the slice it scores)). Model k trains on
    fold k and scores the other fold, so no sample's reward comes from a model that trained on it; without
    cross-fitting one model trains on and scores every sample. A batch put in this order once gives each
    model its share as a view, not a copy."""
    n = len(fold)
    if not crossfit:
        return None, [(0, slice(0, n), slice(0, n))]
    order = torch.argsort(fold, stable=True)
    split = int((fold == 0).sum())
    return order, [(0, slice(0, split), slice(split, n)), (1, slice(split, n), slice(0, split))]


def fold_pairs(fold: torch.Tensor, crossfit: bool) -> list[tuple[int, torch.Tensor, torch.Tensor]]:
    """`fold_order`'s split as index tensors into the batch: (model k, the samples it trains on, the samples
    it scores)."""
    order, shares = fold_order(fold, crossfit)
    if order is None:
        order = torch.arange(len(fold), device=fold.device)
    return [(k, order[mine], order[scored]) for k, mine, scored in shares]

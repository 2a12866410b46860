"""Every hyperparameter of SUGARL-DrQ in one dataclass; YAML files override its defaults."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

PVM_MODES = ("stack", "max", "reproject", "lstm", "reproject_lstm")
SENSORY_POLICIES = ("learned", "fixed", "random", "raster")
SUGARL_REWARDS = ("negative", "positive", "none")
TASK_BETA = {"Lift": 0.3}  # average env return per step of a reference agent; other robosuite tasks 0.2
DEFAULT_BETA = 0.2


@dataclass(frozen=True)
class AgentConfig:
    """SUGARL-DrQ (after DrQ-v2) with its ablation switches; defaults follow the paper."""

    # optimisation
    lr: float = 1e-4
    batch_size: int = 256
    gamma: float = 0.99
    n_step: int = 3
    tau: float = 0.01
    # networks
    feature_dim: int = 50
    hidden_dim: int = 1024
    # exploration: linear std schedule std_start -> std_end over std_steps, clipped samples
    std_start: float = 1.0
    std_end: float = 0.1
    std_steps: int = 50_000
    std_clip: float = 0.3
    # augmentation
    shift_pad: int = 4
    # PVM: mode (reproject_lstm: reprojected frames fed to the LSTM) and memory length B;
    # frame_stack 1 is the "no PVM" ablation
    pvm_mode: str = "stack"
    frame_stack: int = 3
    lstm_hidden: int = 256
    # SUGARL: sensorimotor reward r = -mean squared inverse-model error, weighted by beta
    sugarl_reward: str = "negative"   # negative | positive (naive ablation) | none (no r_sugarl)
    beta: float | None = None          # None: per task (Lift 0.3, others 0.2)
    joint_learning: bool = True        # False: separate TD targets for the motor and sensory critics
    single_policy: bool = False        # one head over concat(motor, sensory), env reward only
    sensory_policy: str = "learned"    # learned | fixed | random | raster (paired with the motor policy)
    # speed
    bf16: bool = True                  # autocast updates to bfloat16 (CPU with AMX, or CUDA)
    channels_last: bool = True

    def __post_init__(self) -> None:
        positive = ("lr", "batch_size", "n_step", "feature_dim", "hidden_dim", "std_steps", "frame_stack", "lstm_hidden")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        for name, low, high in (("gamma", 0.0, 1.0), ("tau", 0.0, 1.0), ("std_clip", 0.0, 10.0)):
            if not low < getattr(self, name) <= high:
                raise ValueError(f"{name} must be in ({low}, {high}], got {getattr(self, name)!r}")
        if not 0 < self.std_end <= self.std_start:
            raise ValueError(f"std schedule needs 0 < std_end <= std_start, got {self.std_start} -> {self.std_end}")
        if self.shift_pad < 0:
            raise ValueError(f"shift_pad must be >= 0, got {self.shift_pad}")
        for name, allowed in (("pvm_mode", PVM_MODES), ("sugarl_reward", SUGARL_REWARDS), ("sensory_policy", SENSORY_POLICIES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.beta is not None and not self.beta >= 0:
            raise ValueError(f"beta must be >= 0, got {self.beta!r}")

    def beta_for(self, task: str) -> float:
        """beta of a task: the configured value, else Lift 0.3 and other robosuite tasks 0.2."""
        return self.beta if self.beta is not None else TASK_BETA.get(task, DEFAULT_BETA)

    @property
    def uses_sugarl(self) -> bool:
        return self.sugarl_reward != "none" and not self.single_policy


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

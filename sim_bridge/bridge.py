"""ROS-free core of the sim_bridge node: input validation, sim time, episodes, counters.

The node only converts messages to the plain values these methods take and
publishes what they return, so lockstep semantics are testable without ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sugarl_ros.core.camera import SENSORY_DIM, twist_to_sensory_action
from sim_bridge.env import ActiveCameraEnv

NS_PER_S = 1_000_000_000


@dataclass
class Observation:
    """One observation set: everything the bridge publishes with one stamp."""

    stamp_ns: int
    rgb: np.ndarray
    depth: np.ndarray
    world_from_optical: np.ndarray
    episode_id: int
    step: int
    reward: float
    terminated: bool
    truncated: bool
    success: bool
    motor_action: np.ndarray
    sensory_action: np.ndarray
    camera_delta: np.ndarray

    @property
    def episode_over(self) -> bool:
        return self.terminated or self.truncated


@dataclass
class RejectionCounters:
    """Cumulative counts of input the bridge refused or altered."""

    rejected_motor_commands: int = 0
    clipped_motor_commands: int = 0
    rejected_cmd_vel: int = 0
    reasons: dict[str, int] = field(default_factory=dict)

    def count(self, kind: str) -> None:
        self.reasons[kind] = self.reasons.get(kind, 0) + 1

    def first(self, kind: str) -> bool:
        """True right after the first event of a kind (the one to log)."""
        return self.reasons.get(kind) == 1


class InputRejected(ValueError):
    """A command that must not be applied; `kind` names the reason for the counters and the log."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


class BridgeCore:
    """Steps an ActiveCameraEnv on validated commands and keeps a monotonic sim clock."""

    def __init__(self, env: ActiveCameraEnv) -> None:
        self.env = env
        self.counters = RejectionCounters()
        self.sim_time_ns = 0
        self.episode_id = -1
        self.step_index = 0
        self.last: Observation | None = None
        self._step_ns = int(round(env.config.step_duration * NS_PER_S))

    @property
    def motor_dim(self) -> int:
        return self.env.motor_dim

    @property
    def step_duration(self) -> float:
        return self.env.config.step_duration

    def reset(self, seed: int | None = None) -> Observation:
        """New episode; sim time advances by one step so stamps never repeat or go back."""
        obs, info = self.env.reset(seed=seed)
        self.episode_id += 1
        self.step_index = 0
        self.sim_time_ns += self._step_ns
        self.last = self._observation(obs, 0.0, False, False, info)
        return self.last

    def step(self, motor_action: np.ndarray, sensory_action: np.ndarray) -> Observation:
        """Apply one validated motor action (clipped) and normalised sensory action."""
        if self.last is None or self.last.episode_over:
            raise RuntimeError("step() needs a running episode: reset first")
        action = np.concatenate([motor_action, sensory_action])
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.step_index += 1
        self.sim_time_ns += self._step_ns
        self.last = self._observation(obs, reward, terminated, truncated, info)
        return self.last

    def validate_motor(self, action: np.ndarray) -> np.ndarray:
        """Return the action to apply, clipped to [-1, 1]; raise InputRejected for wrong length or NaN/inf."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.motor_dim,):
            raise self._reject("rejected_motor_commands", "motor_wrong_length",
                               f"motor/command has {action.size} values, the env needs {self.motor_dim}")
        if not np.all(np.isfinite(action)):
            raise self._reject("rejected_motor_commands", "motor_not_finite", "motor/command contains NaN or inf")
        if np.any(np.abs(action) > 1.0):
            self.counters.clipped_motor_commands += 1
            self.counters.count("motor_out_of_range")
            return np.clip(action, -1.0, 1.0)
        return action

    def reject_stale_motor(self, stamp_ns: int) -> InputRejected:
        """Count a lockstep motor command that answers an observation other than the latest one."""
        pending = self.last.stamp_ns if self.last is not None else None
        return self._reject("rejected_motor_commands", "motor_stale_stamp",
                            f"motor/command stamp {stamp_ns} ns does not match the pending observation {pending} ns")

    def validate_twist(self, linear: tuple[float, float, float], angular: tuple[float, float, float]) -> np.ndarray:
        """Normalised sensory action of a camera Twist over one step; raise InputRejected for NaN/inf or roll."""
        values = (*linear, *angular)
        if not all(math.isfinite(v) for v in values):
            raise self._reject("rejected_cmd_vel", "cmd_vel_not_finite", "camera/cmd_vel contains NaN or inf")
        if angular[0] != 0.0:
            raise self._reject("rejected_cmd_vel", "cmd_vel_roll",
                               f"camera/cmd_vel angular.x (roll) is {angular[0]}, but roll is not a degree of freedom")
        return twist_to_sensory_action(np.array(linear), angular[2], angular[1], self.step_duration, self.env.config.camera)

    def zero_sensory(self) -> np.ndarray:
        return np.zeros(SENSORY_DIM)

    def zero_motor(self) -> np.ndarray:
        return np.zeros(self.motor_dim)

    def _reject(self, counter: str, kind: str, message: str) -> InputRejected:
        setattr(self.counters, counter, getattr(self.counters, counter) + 1)
        self.counters.count(kind)
        return InputRejected(kind, message)

    def _observation(self, obs: dict, reward: float, terminated: bool, truncated: bool, info: dict) -> Observation:
        return Observation(
            stamp_ns=self.sim_time_ns, rgb=obs["rgb"], depth=obs["depth"], world_from_optical=obs["pose"],
            episode_id=self.episode_id, step=self.step_index, reward=float(reward), terminated=terminated,
            truncated=truncated, success=info["success"], motor_action=info["motor_action"],
            sensory_action=info["sensory_action"], camera_delta=info["camera_delta"],
        )

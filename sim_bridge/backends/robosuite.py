"""The Robosuite backend's simulator: `sim_bridge.env.ActiveCameraEnv` (a task and a 5-DoF camera) behind
the bridge. Its spec (settings, spaces, the camera Twist) is `sugarl_ros.core.backends.robosuite`.

Motor command: the arm controller's action, values outside [-1, 1] clipped (and counted). Sensory
command: a camera Twist (REP-103 body frame), integrated over the step and normalised by the limits
(`camera.twist_to_sensory_action`); roll (angular.x) is not a degree of freedom and is rejected.
Publishes camera/depth (`publish_depth`) and camera/camera_info (K from the MuJoCo fovy); camera/pose
is the optical frame in `world`.
"""
from __future__ import annotations

import numpy as np

from sim_bridge.backends.base import Backend
from sugarl_ros.core.backends import backend
from sugarl_ros.core.backends.robosuite import EnvConfig
from sugarl_ros.core.camera import SENSORY_DIM, twist_to_sensory_action
from sugarl_ros.core.checks import InputRejected


class RobosuiteBackend(Backend):
    """An ActiveCameraEnv as the bridge steps it (see the module docstring)."""

    pose_frame = "world"

    def __init__(self, env) -> None:
        self.env, self.settings = env, env.config
        self.spec = backend("robosuite")
        self.motor_dim = env.motor_dim
        self.step_duration = env.config.step_duration
        self.intrinsics = env.intrinsics
        self.publishes_depth = env.config.depth

    @classmethod
    def make(cls, settings: EnvConfig, seed: int = 0) -> "RobosuiteBackend":
        from sim_bridge.env import ActiveCameraEnv

        return cls(ActiveCameraEnv(settings))

    @classmethod
    def evaluation(cls, checkpoints: list[str], args) -> int:
        from sim_bridge.backends import robosuite_eval

        return robosuite_eval.evaluation(checkpoints, args)

    def start_notes(self, mode: str) -> list[str]:
        notes = super().start_notes(mode)
        horizon, freq = self.settings.horizon, self.settings.control_freq
        if mode == "free_run":
            notes.append("free_run: no time limit (horizon 0)" if horizon == 0 else
                         f"free_run: each episode ends after {horizon} control steps ({horizon / freq:.0f} s) and the "
                         "camera goes back to its start view; -p horizon:=0 for no time limit")
        return notes

    def motor_command(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        if np.any(np.abs(action) > 1.0):
            return np.clip(action, -1.0, 1.0), True
        return action, False

    def sensory_command(self, topic: str, payload) -> np.ndarray:
        if topic != "camera/cmd_vel":
            raise InputRejected("sensory_topic_unknown", f"{topic} is not a sensory command of a robosuite camera (camera/cmd_vel)")
        linear, angular = self.twist_values(payload)
        if angular[0] != 0.0:
            raise InputRejected("cmd_vel_roll",
                                f"camera/cmd_vel angular.x (roll) is {angular[0]}, but roll is not a degree of freedom")
        return twist_to_sensory_action(np.array(linear), angular[2], angular[1], self.step_duration, self.settings.camera)

    def zero_sensory(self) -> np.ndarray:
        return np.zeros(SENSORY_DIM)

    def reset(self, seed: int | None = None) -> tuple[dict, dict]:
        return self.env.reset(seed=seed)

    def step(self, motor: np.ndarray, sensory: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        return self.env.step(np.concatenate([motor, sensory]))

    def close(self) -> None:
        self.env.close()

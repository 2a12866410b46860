"""What the bridge steps (pure: no rclpy): the runtime interface every backend's simulator implements.

`BridgeCore` (sim_bridge/bridge.py) holds the step semantics every backend shares (lockstep, free-run,
sim time, episodes, rejection counters); a `Backend` holds what differs: its simulator, what it publishes,
and how a motor or sensory command is validated and applied. Its agent-side half (settings, spaces, the
sensory command's wire format) is `spec`, a `sugarl_ros.core.backends.spec.BackendSpec`.
"""
from __future__ import annotations

import math

import numpy as np

from sugarl_ros.core.checks import InputRejected


class Backend:
    """A simulator the bridge steps. Subclasses set the attributes and override what raises here.

    Observations are dicts: "rgb" (H, W, C) uint8, "depth" (H, W) float32 metres or None, "pose" (4, 4)
    world_from_optical (a 2D backend: the crop's pixel position as its translation), and any extra image
    stream named in `extra_images` (its key, the topic). Infos hold "motor_action" and "sensory_action"
    as applied, "camera_delta" (the camera's motion, zeros without one) and "success".
    """

    spec = None                       # the BackendSpec of this backend
    motor_dim = 0                     # values of a motor command
    step_duration = 0.0               # seconds of sim time per agent step
    intrinsics: np.ndarray | None = None   # K of the camera (camera/camera_info), None: none published
    publishes_depth = False           # camera/depth is published
    pose_frame = "world"              # frame_id of camera/pose
    extra_images: dict[str, str] = {}   # extra image topics -> the frame_id they carry
    image_encoding: str | None = None   # of camera/image_raw; None: by its channels (rgb8 3, mono8 1, 8UC<n>)
    settings = None                   # its settings (the spec's settings_type)

    @classmethod
    def make(cls, settings, seed: int = 0) -> "Backend":
        """This simulator built from its settings; `seed` seeds what is drawn at construction."""
        raise NotImplementedError

    @classmethod
    def evaluation(cls, checkpoints: list[str], args) -> int:
        """`sugarl-eval` of checkpoints trained on this backend: each checkpoint's motor policy with each
        evaluation view (`args.views`, the spec's `eval_views` by default); writes its report into
        `args.out` and returns the exit code (2: a bad checkpoint or argument, named on stderr)."""
        raise NotImplementedError

    @property
    def sensory_topics(self) -> dict[str, str]:
        """The sensory command topics the bridge subscribes to, and their message kinds (the spec's)."""
        return self.spec.sensory_topics(self.settings)

    def start_notes(self, mode: str) -> list[str]:
        """What the bridge says at start about the scene and its episodes."""
        return [f"building {self.spec.describe(self.settings)} ({mode})"]

    # --- commands ---------------------------------------------------------------------------------
    def motor_command(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """The motor action to apply, from a finite command of `motor_dim` values, and whether it was
        clipped into range; raises InputRejected(kind, message) for one that must not be applied."""
        raise NotImplementedError

    def sensory_command(self, topic: str, payload) -> np.ndarray:
        """The sensory action a command on `topic` asks for (the payload of its message kind, see the
        spec module); raises InputRejected for one that must not be applied."""
        raise NotImplementedError

    def zero_sensory(self) -> np.ndarray:
        """The sensory action of no command: the camera (or the crop) holds still."""
        raise NotImplementedError

    def zero_motor(self) -> np.ndarray:
        """The motor action of no command (free_run)."""
        return np.zeros(self.motor_dim)

    @staticmethod
    def twist_values(payload) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(linear, angular) of a Twist payload; InputRejected when a value is NaN or inf."""
        linear, angular = (tuple(float(v) for v in part) for part in payload)
        if not all(math.isfinite(v) for v in (*linear, *angular)):
            raise InputRejected("cmd_vel_not_finite", "camera/cmd_vel contains NaN or inf")
        return linear, angular

    # --- stepping ---------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> tuple[dict, dict]:
        raise NotImplementedError

    def step(self, motor: np.ndarray, sensory: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """One agent step with validated actions: (observation, reward, terminated, truncated, info)."""
        raise NotImplementedError

    def close(self) -> None:
        pass

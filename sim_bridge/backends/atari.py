"""The Atari backend's simulator: `sim_bridge.atari_env.ActiveAtariEnv` (a game seen through a foveal crop)
behind the bridge. Its spec (settings, spaces, how a policy sends an option) is `sugarl_ros.core.backends.atari`.

Motor command: [the game's action index], an integer, never clipped into another action. Sensory
command: an absolute grid cell on camera/cell (absolute mode) or a relative move as a Twist's linear.y
(left) and linear.z (up) on camera/cmd_vel (relative mode, `fovea.twist_to_option`); none: the crop
stays (`fovea.STAY`). Published image: the canvas (the crop at its place on zeros, or on the scaled-up
periphery; mono8 when grey; with a frame history of K frames, their crops at the newest position as
the channels of one 8UC<K x C> image); camera/pose: the crop's top-left pixel (x column, y row) in `atari_screen`;
no depth or camera_info; camera/periphery (with a periphery): the whole frame at low resolution.
Reward: the game's score change, unclipped (bags keep the score; a learner clips it).
"""
from __future__ import annotations

import numpy as np

from sim_bridge.atari_env import SCREEN_FRAME, ActiveAtariEnv
from sim_bridge.backends.base import Backend
from sugarl_ros.core.backends import backend
from sugarl_ros.core.backends.atari import AtariConfig
from sugarl_ros.core.checks import InputRejected
from sugarl_ros.core.fovea import STAY, twist_to_option

PERIPHERY_TOPIC = "camera/periphery"


class AtariBackend(Backend):
    """ActiveAtariEnv in the shape the bridge steps: one flat action, an image and a pose per observation,
    the applied actions in the info.

    Observation: {"rgb": the canvas (H, W, C) uint8 (C = 1 grey), "depth": None, "pose": 4x4 identity
    rotation with translation (column, row, 0) of the crop's top-left pixel, camera/periphery: the
    low-resolution frame (p, p, C) when there is one}. Info: "motor_action" [index], "sensory_action"
    [option taken (`FoveaGrid.taken`), row, column, 0, 0], "camera_delta" zeros, "success" False,
    "raw_reward" the game's score change.
    """

    pose_frame = SCREEN_FRAME

    def __init__(self, env: ActiveAtariEnv) -> None:
        self.env, self.settings = env, env.config
        self.spec = backend("atari")
        self.grid = env.grid
        self.motor_dim = 1
        self.motor_actions = len(env.actions)
        self.step_duration = env.config.step_duration
        self.extra_images = {PERIPHERY_TOPIC: SCREEN_FRAME} if env.config.periphery else {}
        # a frame history is its frames' channels side by side, whatever their count (3 grey frames are not rgb8)
        self.image_encoding = None if env.config.frame_history == 1 else f"8UC{env.config.image_channels}"

    @classmethod
    def make(cls, settings: AtariConfig, seed: int = 0) -> "AtariBackend":
        return cls(ActiveAtariEnv(settings, seed=max(seed, 0)))

    @classmethod
    def evaluation(cls, checkpoints: list[str], args) -> int:
        from sim_bridge.backends import atari_runs

        return atari_runs.evaluation(checkpoints, args)

    # --- commands ---------------------------------------------------------------------------------
    def motor_command(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        n = self.motor_actions
        if action[0] != round(action[0]) or not 0 <= action[0] < n:
            raise InputRejected("motor_not_an_action", f"motor/command {action[0]:g} is not one of the game's actions 0..{n - 1}")
        return action, False

    def sensory_command(self, topic: str, payload) -> np.ndarray:
        mode = self.grid.mode
        if topic == "camera/cell":
            if mode != "absolute":
                raise InputRejected("cell_not_absolute_mode", "camera/cell needs the atari backend in the absolute sensory "
                                                              "mode (relative: camera/cmd_vel)")
            if not 0 <= int(payload) < self.grid.options:
                raise InputRejected("cell_out_of_range", f"camera/cell {payload} is outside the grid's cells "
                                                         f"0..{self.grid.options - 1}")
            return np.array([int(payload)], np.float64)
        if topic != "camera/cmd_vel":
            raise InputRejected("sensory_topic_unknown", f"{topic} is not a sensory command of an atari crop")
        linear, angular = self.twist_values(payload)
        if mode != "relative":
            raise InputRejected("cmd_vel_absolute_mode", "camera/cmd_vel moves a crop in the relative sensory mode; this "
                                                         "bridge's is absolute: send the cell on camera/cell")
        if linear[0] != 0.0 or any(v != 0.0 for v in angular):
            raise InputRejected("cmd_vel_not_a_crop_move", "camera/cmd_vel of a crop has linear.y (left) and linear.z (up) "
                                                           f"only; got linear.x={linear[0]}, angular={tuple(angular)}")
        try:
            return np.array([self.grid.option_of(twist_to_option(linear[1], linear[2]))], np.float64)
        except ValueError as exc:   # e.g. a diagonal for a view of the 4 neighbouring cells
            raise InputRejected("cmd_vel_not_a_crop_move", f"camera/cmd_vel: {exc}") from None

    def zero_sensory(self) -> np.ndarray:
        return np.array([STAY], np.float64)

    # --- stepping ---------------------------------------------------------------------------------
    def _observation(self, obs: dict) -> dict:
        pose = np.eye(4)
        pose[0, 3], pose[1, 3] = float(obs["position"][1]), float(obs["position"][0])
        out = {"rgb": self.env.canvas(obs), "depth": None, "pose": pose}
        if "periphery" in obs:
            out[PERIPHERY_TOPIC] = obs["periphery"]
        return out

    def _info(self, motor: list[float], option: int, info: dict) -> dict:
        row, col = (float(v) for v in info["position"])
        taken = self.grid.taken(option, info["position"])
        return {"motor_action": np.asarray(motor, np.float32), "sensory_action": np.array([taken, row, col, 0, 0], np.float32),
                "camera_delta": np.zeros(5), "success": False, "raw_reward": float(info["raw_reward"])}

    def reset(self, seed: int | None = None) -> tuple[dict, dict]:
        obs, info = self.env.reset(seed=seed)
        return self._observation(obs), self._info([], STAY, info)

    def step(self, motor: np.ndarray, sensory: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        action, option = int(motor[0]), int(sensory[0])
        obs, _, terminated, truncated, info = self.env.step({"motor": action, "sensory": option})
        # the game's score change, unclipped: bags keep the score, a learner clips it (clip_reward)
        return self._observation(obs), info["raw_reward"], terminated, truncated, self._info([action], option, info)

    def close(self) -> None:
        self.env.ale = None

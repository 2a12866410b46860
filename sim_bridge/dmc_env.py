"""Active-vision DeepMind Control (the paper's DMC setting): a gymnasium.Env that shows only a foveal crop.

The simulator is dm_control's suite (MuJoCo, rendered through EGL like the rest: `sim_bridge` sets
MUJOCO_GL). Settings and the paper's choices: `sugarl_ros.core.backends.dmc` (DmcConfig). The crop, its
moves and its canvas are Atari's (`sugarl_ros.core.fovea.FoveaGrid`, relative compass moves).
"""
from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np

import sim_bridge  # noqa: F401  (MUJOCO_GL before dm_control loads MuJoCo's renderer)
from sugarl_ros.core.backends.dmc import DmcConfig, split_task
from sugarl_ros.core.fovea import MOVE_NAMES, twist_to_option


def sensory_move(sensory) -> int:
    """The crop move (an index into fovea.MOVES: stay or a compass move) of a continuous sensory action
    (linear.y left, linear.z up, in [-1, 1]): each thresholded at +-0.5 (`twist_to_option`'s rounding).
    ValueError for a value that is not 2 finite numbers."""
    values = np.asarray(sensory, np.float64).reshape(-1)
    if values.shape != (2,):
        raise ValueError(f"a sensory action is 2 values (linear.y, linear.z), got {values.size}")
    return twist_to_option(float(values[0]), float(values[1]))


class ActiveDmcEnv(gym.Env):
    """A DeepMind Control task seen through a movable foveal crop (gymnasium API).

    Action: {"motor": Box(-1, 1, (the task's action dims,)) float32, scaled to the task's bounds; "sensory":
    Box(-1, 1, (2,)) float32, the crop's velocity (linear.y left, linear.z up), thresholded at +-0.5 per axis
    into stay or one of 8 compass moves (`sensory_move`)}: the motor action is held for `action_repeat`
    control steps, then the crop moves, so the sensory action decides where the *next* observation looks.
    Observation: {"fovea": (f, f, C x K) uint8, the crop O[r:r+f, c:c+f] of the last K = `frame_history`
    rendered frames (oldest first; zeros before an episode's first); "position": (2,) int64 (row, col) of its
    top-left pixel}. `canvas(obs)` is the frame-sized image a PVM fuses: the crop at its position on zeros.
    Reward: the task's reward summed over the step's control steps (in [0, action_repeat]).
    Episode end: truncated at the task's time limit (1,000 control steps: 500 agent steps at action repeat 2;
    `episode_control_steps`: fewer);
    terminated where the task's discount is 0 (none of the paper's six tasks does that).
    Info: "raw_reward" (the same reward), "position", "move" (the move applied: its index into fovea.MOVES),
    "move_name", "control_steps" (of the episode so far).
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, config: DmcConfig = DmcConfig(), seed: int = 0) -> None:
        self.config = config
        self.grid = config.grid
        self._seed = int(seed)
        self._env = self._load(self._seed)
        spec = self._env.action_spec()
        self._low, self._high = spec.minimum.astype(np.float64), spec.maximum.astype(np.float64)
        f, c = config.fovea, config.image_channels
        self.action_space = gym.spaces.Dict({"motor": gym.spaces.Box(-1.0, 1.0, spec.shape, np.float32),
                                             "sensory": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)})
        self.observation_space = gym.spaces.Dict({"fovea": gym.spaces.Box(0, 255, (f, f, c), np.uint8),
                                                  "position": gym.spaces.Box(0, self.grid.span, (2,), np.int64)})
        self.frames = np.zeros((config.frame_size, config.frame_size, c), np.uint8)
        self.position = self.grid.start()
        self.control_steps = 0
        self._needs_reset = True

    def _load(self, seed: int):
        from dm_control import suite

        domain, task = split_task(self.config.task)
        if (domain, task) not in suite.ALL_TASKS:
            raise ValueError(f"DMC task {self.config.task!r} is not in dm_control's suite")
        return suite.load(domain, task, task_kwargs={"random": seed})

    # --- frames ----------------------------------------------------------------------------------
    def _render(self) -> np.ndarray:
        size = self.config.frame_size
        rgb = self._env.physics.render(height=size, width=size, camera_id=self.config.camera_id)
        if self.config.grayscale:
            return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[..., None]
        return rgb

    def _push(self, frame: np.ndarray, new_episode: bool) -> None:
        if new_episode:
            self.frames[:] = 0
        channels = self.config.channels
        self.frames = np.concatenate([self.frames[..., channels:], frame], axis=2)

    def _observation(self) -> dict[str, np.ndarray]:
        return {"fovea": self.grid.crop(self.frames, self.position), "position": self.position.copy()}

    def canvas(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The frame-sized image of an observation (what the PVM stores and fuses)."""
        return self.grid.canvas(obs["fovea"], obs["position"])

    # --- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:   # the task's random state is set at load: a new seed loads it again
            self._seed = int(seed)
            self._env = self._load(self._seed)
        self._env.reset()
        self._push(self._render(), new_episode=True)
        self.position = self.grid.start()
        self.control_steps = 0
        self._needs_reset = False
        return self._observation(), {"raw_reward": 0.0, "position": self.position.copy(), "control_steps": 0}

    def step(self, action: dict):
        if self._needs_reset:
            raise RuntimeError("step() after the episode ended: call reset()")
        motor = np.asarray(action["motor"], np.float64).reshape(-1)
        if motor.shape != self._low.shape or not np.all(np.isfinite(motor)):
            raise ValueError(f"motor action must be {self._low.size} finite values in [-1, 1] ({self.config.task}), "
                             f"got {np.asarray(action['motor']).tolist()}")
        move = sensory_move(action["sensory"])   # raises on a bad sensory action before the task moves
        scaled = self._low + (np.clip(motor, -1.0, 1.0) + 1.0) * 0.5 * (self._high - self._low)
        reward, last, discount = 0.0, False, 1.0
        for _ in range(self.config.action_repeat):
            time_step = self._env.step(scaled)
            reward += float(time_step.reward or 0.0)
            self.control_steps += 1
            last, discount = time_step.last(), float(time_step.discount if time_step.discount is not None else 1.0)
            if self.control_steps >= self.config.episode_control_steps:   # a shorter episode than the task's
                last = True
            if last:
                break
        self._push(self._render(), new_episode=False)
        self.position = self.grid.apply(self.position, self.grid.option_of(move))
        terminated = last and discount == 0.0
        truncated = last and not terminated
        self._needs_reset = last
        info = {"raw_reward": reward, "position": self.position.copy(), "move": move, "move_name": MOVE_NAMES[move],
                "control_steps": self.control_steps}
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> np.ndarray:
        """The task's RGB frame from the configured camera at the frame's size, for videos."""
        size = self.config.frame_size
        return self._env.physics.render(height=size, width=size, camera_id=self.config.camera_id)

    def close(self) -> None:
        self._env.close()

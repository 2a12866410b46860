"""Active-vision Atari (the paper's Active-Gym setting): a gymnasium.Env that shows only a foveal crop.

The emulator is ale-py's ALE (ROMs ship with the package). Preprocessing is DQN's (Mnih et al. 2015),
as the paper's Active-Gym does it: each agent step repeats the motor action for `frame_skip` (4)
emulator frames and keeps the pixel-wise max of the last two RGB screens, turned grey (OpenCV's
luminance; or kept RGB) and resized to 84x84 with area averaging (the reference code resizes ALE's grey
screen linearly, frame by frame); 1 to 30 no-op frames after a game reset; FIRE after a reset in games
that need it to start (and, when a lost life does not end the episode, after a lost life, so a greedy
evaluation never idles with the ball unserved); a lost life ends the agent's episode in training (the
game goes on at the next reset); rewards clipped to their sign in training (info["raw_reward"] keeps the
score); no sticky actions; at most 108,000 emulator frames per game (30 min of play). With
`frame_history` K > 1 an observation shows the last K preprocessed frames (zeros before a game's first),
all cut at the newest crop position: the reference's 4-frame stack cropped where the crop is now (its
stack, too, goes on through a lost life).
"""
from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np

from sim_bridge.atari_objects import in_view, object_boxes
from sugarl_ros.core.backends.atari import AtariConfig, check_game, games   # noqa: F401 (imported from here by users)
from sugarl_ros.core.fovea import downsample

SCREEN_FRAME = "atari_screen"   # frame_id of the crop's pose: pixels of the preprocessed frame


class ActiveAtariEnv(gym.Env):
    """An Atari game seen through a movable foveal crop (gymnasium API).

    Action: {"motor": Discrete(the game's minimal action set), "sensory": Discrete(grid options)}: the
    motor action plays `frame_skip` frames, then the sensory option moves the crop (absolute: to a grid
    cell; relative: by a move; `fovea.STAY`, -1: no move), so it decides where the *next* observation looks.
    Observation: {"fovea": (f, f, C x K) uint8, the crop O[r:r+f, c:c+f] of the last K = `frame_history`
    preprocessed frames (oldest first); "position": (2,) int64 (row, col) of its top-left pixel;
    "periphery": (p, p, C x K) uint8, those frames at low resolution, only when `periphery` > 0}. `canvas(obs)` is the frame-sized image a
    PVM fuses: the crop at its position on zeros (or on the periphery scaled up).
    Reward: the game's score change over the step (clipped to its sign with `clip_reward`).
    Episode end: terminated at game over (and at a lost life with `terminal_on_life_loss`); truncated
    after `max_frames` emulator frames of one game.
    Info: "raw_reward" (the score change), "lives", "position", "frame_number"; for a game with a RAM map
    (`atari_objects`: Boxing, Pong, Breakout) "in_view": {object: whether the crop shows it} and
    "in_view_best": {object: whether a cell of the grid would (the oracle's view: the best cell per frame)}.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, config: AtariConfig = AtariConfig(), seed: int = 0) -> None:
        from ale_py import ALEInterface, LoggerMode, roms

        self.config = config
        check_game(config.game)
        ALEInterface.setLoggerMode(LoggerMode.Error)
        self.ale = ALEInterface()
        self.ale.setInt("random_seed", int(seed) % 2**31)
        self.ale.setFloat("repeat_action_probability", 0.0)
        self.ale.setInt("frame_skip", 1)
        self.ale.setInt("max_num_frames_per_episode", config.max_frames)
        self._rom = roms.get_rom_path(config.game)
        self.ale.loadROM(self._rom)
        self.actions = list(self.ale.getMinimalActionSet())
        self.action_names = [a.name for a in self.actions]
        self.fire_reset = len(self.actions) >= 3 and self.action_names[1] == "FIRE"
        self.grid = config.grid
        h, w = self.ale.getScreenDims()
        c, f, p = config.image_channels, config.fovea, config.periphery
        self._screens = np.zeros((2, h, w, 3), np.uint8)   # the last two emulator frames of a step
        self.rng = np.random.default_rng(seed)
        self.action_space = gym.spaces.Dict({"motor": gym.spaces.Discrete(len(self.actions)),
                                             "sensory": gym.spaces.Discrete(self.grid.options)})
        spaces = {"fovea": gym.spaces.Box(0, 255, (f, f, c), np.uint8),
                  "position": gym.spaces.Box(0, self.grid.span, (2,), np.int64)}
        if p:
            spaces["periphery"] = gym.spaces.Box(0, 255, (p, p, c), np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self.position = self.grid.start()
        # the last frame_history preprocessed full frames, oldest first (channels concatenated); frame: the newest
        self.frames = np.zeros((config.frame_size, config.frame_size, c), np.uint8)
        self.lives = 0
        self._life_lost = False   # the last episode ended at a lost life: the game goes on at reset
        self._needs_reset = True

    # --- preprocessing ---------------------------------------------------------------------------
    def _preprocess(self, screen: np.ndarray) -> np.ndarray:
        if self.config.grayscale:   # ALE's own luminance of its palette
            screen = cv2.cvtColor(screen, cv2.COLOR_RGB2GRAY)
        size = self.config.frame_size
        return cv2.resize(screen, (size, size), interpolation=cv2.INTER_AREA).reshape(size, size, self.config.channels)

    @property
    def frame(self) -> np.ndarray:
        """The newest preprocessed full frame (H, W, C)."""
        return self.frames[..., self.frames.shape[2] - self.config.channels:]

    def _push(self, frame: np.ndarray, new_game: bool) -> None:
        """Add the newest frame to the history (a new game's history is zeros before it)."""
        if new_game:
            self.frames[:] = 0
        self.frames = np.concatenate([self.frames[..., self.config.channels:], frame], axis=2)

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {"fovea": self.grid.crop(self.frames, self.position), "position": self.position.copy()}
        if self.config.periphery:
            obs["periphery"] = downsample(self.frames, self.config.periphery)
        return obs

    def canvas(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The frame-sized image of an observation (what the PVM stores and fuses)."""
        return self.grid.canvas(obs["fovea"], obs["position"], obs.get("periphery"))

    # --- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            self.ale.setInt("random_seed", int(seed) % 2**31)
            self.ale.loadROM(self._rom)   # the emulator's seed takes effect at load
            self._life_lost = False
        new_game = not (self._life_lost and not self.ale.game_over())
        if not new_game:
            self._life_lost = False
            self.ale.act(self.actions[0])   # the game goes on after a lost life
        else:
            self.ale.reset_game()
            for _ in range(int(self.rng.integers(1, self.config.noop_max + 1)) if self.config.noop_max else 0):
                self.ale.act(self.actions[0])
                if self.ale.game_over():
                    self.ale.reset_game()
        if self.fire_reset:
            self.ale.act(self.actions[1])
            if self.ale.game_over():
                self.ale.reset_game()
        self.ale.getScreenRGB(self._screens[1])
        self._push(self._preprocess(self._screens[1]), new_game)
        self.lives = self.ale.lives()
        self.position = self.grid.start()
        self._needs_reset = False
        info = {"lives": self.lives, "raw_reward": 0.0, "position": self.position.copy()}
        self._objects(info)
        return self._observation(), info

    def step(self, action: dict):
        if self._needs_reset:
            raise RuntimeError("step() after the episode ended: call reset()")
        motor, sensory = int(action["motor"]), int(action["sensory"])
        if not 0 <= motor < len(self.actions):
            raise ValueError(f"motor action {motor} is outside 0..{len(self.actions) - 1} ({self.config.game})")
        position = self.grid.apply(self.position, sensory)   # raises on a bad option before the game moves
        raw, skip = 0.0, self.config.frame_skip
        for k in range(skip):
            raw += self.ale.act(self.actions[motor])
            if k >= skip - 2:   # the last two frames of the step
                self.ale.getScreenRGB(self._screens[k - (skip - 2)])
            if self.ale.game_over():
                break
        if k < skip - 1 or skip == 1:   # the game ended early (or one frame per step): the last frame alone
            self.ale.getScreenRGB(self._screens[1])
            self._screens[0] = self._screens[1]
        self._push(self._preprocess(self._screens.max(axis=0)), new_game=False)
        self.position = position
        game_over = self.ale.game_over()
        lives = self.ale.lives()
        life_lost = self.config.terminal_on_life_loss and 0 < lives < self.lives and not game_over
        if self.fire_reset and not self.config.terminal_on_life_loss and 0 < lives < self.lives and not game_over:
            raw += self.ale.act(self.actions[1])   # serve again: the episode goes on through a lost life
        self.lives = lives
        truncated = game_over and self.ale.getEpisodeFrameNumber() >= self.config.max_frames
        terminated = (game_over and not truncated) or life_lost
        self._life_lost = life_lost
        self._needs_reset = terminated or truncated
        reward = float(np.sign(raw)) if self.config.clip_reward else float(raw)
        info = {"lives": lives, "raw_reward": float(raw), "position": self.position.copy(),
                "frame_number": int(self.ale.getEpisodeFrameNumber())}
        self._objects(info)
        return self._observation(), reward, terminated, truncated, info

    def _objects(self, info: dict) -> None:
        """info["in_view"]: which of the game's objects the crop shows now, and info["in_view_best"]: which the
        best cell for each would (games with a RAM map only)."""
        boxes = object_boxes(self.config.game, self.ale.getRAM())
        if boxes is not None:
            info["in_view"] = {name: in_view(box, self.position, self.grid) for name, box in boxes.items()}
            info["in_view_best"] = {name: any(in_view(box, cell, self.grid) for cell in self.grid.positions)
                                    for name, box in boxes.items()}

    def render(self) -> np.ndarray:
        """The emulator's RGB screen (210x160), for videos."""
        out = np.zeros(self._screens.shape[1:], np.uint8)
        self.ale.getScreenRGB(out)
        return out

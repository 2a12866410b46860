"""The Atari backend's spec (pure: no emulator until asked): what defines an active-vision Atari episode,
the spaces it declares and how a policy sends it a sensory option. Its runtime is
`sim_bridge.backends.atari` (the game, `sim_bridge.atari_env`).

The bridge's env, the policy and the trainer read the same `AtariConfig`, so one block of `atari_*`
parameters configures all three. Motor actions are the game's minimal action set (discrete), sensory
options the foveal grid's: an absolute cell (sent on camera/cell) or a relative move (a Twist's linear.y
and linear.z, `fovea.option_to_twist`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sugarl_ros.core.backends.spec import BackendSpec
from sugarl_ros.core.fovea import FoveaGrid, option_to_twist
from sugarl_ros.core.spaces import Discrete, Spaces

MAX_NOOPS = 30
FRAME_RATE = 60.0   # emulator frames per second of game time (NTSC)


@dataclass(frozen=True)
class AtariConfig:
    """Everything that defines an active-vision Atari episode; defaults are the paper's main setting."""

    game: str = "boxing"                # an ale-py ROM id (ale_py.roms.get_all_rom_ids())
    grayscale: bool = True              # luminance (1 channel) or RGB (3)
    frame_size: int = 84                # side of the preprocessed full frame, pixels
    frame_skip: int = 4                 # emulator frames per agent step (max over the last two)
    fovea: int = 50                     # side of the foveal crop (the paper: 20, 30, 50; = frame_size: full view)
    periphery: int = 0                  # side of the low-resolution whole frame beside the crop (paper: 20); 0: none
    sensory_mode: str = "absolute"      # absolute: one of cells x cells crop positions | relative: moves of the crop
    cells: int = 4                      # absolute: grid cells per side (the paper: 4x4)
    move_pixels: int = 10               # relative: pixels per move along each axis
    start_view: str = "center"          # crop position at each reset: center | upper_left | bottom_right
    terminal_on_life_loss: bool = True  # training: a lost life ends the agent's episode (evaluation: false)
    clip_reward: bool = True            # training: rewards clipped to -1, 0, 1 (the gym env; a bridge publishes the score)
    max_frames: int = 108_000           # emulator frames per game before truncation
    noop_max: int = MAX_NOOPS           # at most this many random no-op frames (at least 1) after a game reset (0: none)

    def __post_init__(self) -> None:
        for name in ("frame_size", "frame_skip", "fovea", "cells", "move_pixels", "max_frames"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.periphery < 0 or self.periphery > self.frame_size or self.noop_max < 0:
            raise ValueError(f"periphery must be within 0..{self.frame_size} and noop_max non-negative, "
                             f"got {self.periphery} and {self.noop_max}")
        self.grid.start(self.start_view)   # raises on an unknown view

    @property
    def grid(self) -> FoveaGrid:
        return FoveaGrid(self.frame_size, self.fovea, self.sensory_mode, self.cells, self.move_pixels)

    @property
    def channels(self) -> int:
        return 1 if self.grayscale else 3

    @property
    def step_duration(self) -> float:
        """Game seconds per agent step (frame_skip frames at 60 Hz)."""
        return self.frame_skip / FRAME_RATE


def games() -> list[str]:
    """The ROM ids ale-py ships."""
    from ale_py import roms
    return sorted(roms.get_all_rom_ids())


def check_game(game: str) -> None:
    """ValueError naming a game ale-py does not ship."""
    if game not in games():
        raise ValueError(f"unknown Atari game {game!r}: choose one of ale-py's ROMs, e.g. boxing, breakout, freeway, "
                         "kung_fu_master, pong")


@lru_cache(maxsize=None)
def game_actions(game: str) -> int:
    """The size of a game's minimal action set (the motor head's outputs; the bridge's motor indices);
    ValueError names an unknown game."""
    from ale_py import ALEInterface, LoggerMode, roms

    check_game(game)
    ALEInterface.setLoggerMode(LoggerMode.Error)
    ale = ALEInterface()
    ale.loadROM(roms.get_rom_path(game))
    return len(ale.getMinimalActionSet())


class AtariSpec(BackendSpec):
    """atari: an ale-py game seen through a foveal crop (the paper's active-vision Atari)."""

    name, settings_type, runtime = "atari", AtariConfig, "sim_bridge.backends.atari:AtariBackend"
    suite = "sim_bridge.backends.atari_runs"
    eval_views = ("learned", "random", "raster", "static_center", "static_upper_left", "static_bottom_right")
    description = "an Atari game seen through a foveal crop (discrete game actions and crop positions)"

    def spaces(self, settings: AtariConfig) -> Spaces:
        try:
            actions = game_actions(settings.game)
        except ValueError as exc:
            raise ValueError(f"parameter atari_game: {exc}") from None
        grid = settings.grid
        return Spaces(self.name, Discrete(actions), Discrete(grid.options), settings.channels, settings.frame_size,
                      settings.game, settings.frame_skip, grid)

    def step_duration(self, settings: AtariConfig) -> float:
        return settings.step_duration

    def sensory_topics(self, settings: AtariConfig) -> dict[str, str]:
        """camera/cmd_vel always (a Twist moves the crop in the relative mode; in the absolute mode the bridge
        rejects one, naming camera/cell), and camera/cell in the absolute mode."""
        return {"camera/cmd_vel": "twist", **({"camera/cell": "cell"} if settings.sensory_mode == "absolute" else {})}

    def sensory_command(self, sensory: np.ndarray, settings: AtariConfig) -> tuple[str, object]:
        option = int(sensory[0])
        if settings.sensory_mode == "absolute":
            return "camera/cell", option
        return "camera/cmd_vel", ((0.0, *option_to_twist(option)), (0.0, 0.0, 0.0))

    def describe(self, settings: AtariConfig) -> str:
        return f"{settings.game} seen through a {settings.fovea}x{settings.fovea} crop ({settings.sensory_mode})"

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
from sugarl_ros.core.fovea import FoveaGrid, FrameChannels, option_to_twist
from sugarl_ros.core.spaces import Discrete, Spaces

MAX_NOOPS = 30
MAX_CHANNELS = 16   # the widest image the stack publishes and reads (checks.STACKED: 8UC1 .. 8UC16)
FRAME_RATE = 60.0   # emulator frames per second of game time (NTSC)


@dataclass(frozen=True)
class AtariConfig(FrameChannels):
    """Everything that defines an active-vision Atari episode; defaults are the paper's main setting."""

    game: str = "boxing"                # an ale-py ROM id (ale_py.roms.get_all_rom_ids())
    grayscale: bool = True              # luminance (1 channel) or RGB (3)
    frame_size: int = 84                # side of the preprocessed full frame, pixels
    frame_skip: int = 4                 # emulator frames per agent step (max over the last two)
    fovea: int = 50                     # side of the foveal crop (the paper: 20, 30, 50; = frame_size: full view; 0: none, periphery only)
    periphery: int = 0                  # side of the low-resolution whole frame beside the crop (paper: 20); 0: none
    sensory_mode: str = "absolute"      # absolute: one of cells x cells crop positions | relative: moves of the crop
    cells: int = 4                      # absolute: grid cells per side (the paper: 4x4)
    move_pixels: int = 10               # relative, compass moves: pixels per move along each axis
    relative_moves: str = "compass"     # relative: compass (stay + 8 moves of move_pixels) | grid (stay + 4 cell moves) | grid_no_stay
    frame_history: int = 1              # frames one observation shows, all cut at the newest crop position (paper's code: 4)
    start_view: str = "center"          # crop position at each reset: center | upper_left | bottom_right
    terminal_on_life_loss: bool = True  # training: a lost life ends the agent's episode (evaluation: false)
    clip_reward: bool = True            # training: rewards clipped to -1, 0, 1 (the gym env; a bridge publishes the score)
    max_frames: int = 108_000           # emulator frames per game before truncation
    noop_max: int = MAX_NOOPS           # at most this many random no-op frames (at least 1) after a game reset (0: none)

    def __post_init__(self) -> None:
        for name in ("frame_size", "frame_skip", "cells", "move_pixels", "max_frames", "frame_history"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.fovea, (int, np.integer)) or isinstance(self.fovea, bool) or self.fovea < 0:
            raise ValueError(f"fovea must be an integer >= 0, got {self.fovea!r}")
        if self.fovea == 0 and self.periphery == 0:
            raise ValueError("fovea 0 (no crop) needs a periphery: the periphery-only view; nothing would be seen")
        if self.image_channels > MAX_CHANNELS:
            raise ValueError(f"frame_history {self.frame_history} of {self.channels}-channel frames makes "
                             f"{self.image_channels} channels an image; at most {MAX_CHANNELS} travel (8UC<n>)")
        if self.periphery < 0 or self.periphery > self.frame_size or self.noop_max < 0:
            raise ValueError(f"periphery must be within 0..{self.frame_size} and noop_max non-negative, "
                             f"got {self.periphery} and {self.noop_max}")
        self.grid   # raises on an unknown view, moves or history

    @property
    def grid(self) -> FoveaGrid:
        return FoveaGrid(self.frame_size, self.fovea, self.sensory_mode, self.cells, self.move_pixels, self.relative_moves,
                         self.frame_history, self.start_view)

    @property
    def step_duration(self) -> float:
        """Game seconds per agent step (frame_skip frames at 60 Hz)."""
        return self.frame_skip / FRAME_RATE


@dataclass(frozen=True)
class Switch:
    """A setting where the `paper` profile (the paper, and its reference code where the paper defers to it)
    differs from `ours` (the dataclasses' defaults): where it lives, the paper's value and why ours differs."""

    settings: str       # atari (AtariConfig, the atari_* parameters) | dqn (DqnConfig, the dqn_* parameters)
    name: str           # the field
    paper: object       # the paper profile's value (ours: the field's default)
    why: str            # why the project's default differs


PAPER = (
    Switch("atari", "frame_history", 4, "one frame per observation: bags and replay hold a quarter of the bytes "
           "(ours shows no motion inside the crop, the paper's 4-frame stack does)"),
    Switch("dqn", "pvm_mode", "max", "the last 4 steps' canvases side by side (Nature DQN's 4-frame input, each crop "
           "at its own position)"),
    Switch("dqn", "frame_stack", 3, "4 steps of memory (the stack's length)"),
    Switch("atari", "start_view", "upper_left", "each game starts with the crop over the middle of the screen, where "
           "most games' play is, not over a corner"),
    Switch("atari", "relative_moves", "grid", "8 compass moves of 10 px: diagonals, and steps finer than a cell"),
    Switch("atari", "clip_reward", False, "rewards clipped to their sign in training (DQN's): scores that differ by "
           "orders of magnitude across games meet one learning rate and one beta"),
    Switch("dqn", "clip_reward", False, "the same clip where the learner reads a bag's (unclipped) scores"),
    Switch("dqn", "sugarl_heldout", False, "a view earns what it shows: each sample is scored by the inverse model that "
           "did not train on it, not by one that has just memorised it"),
    Switch("dqn", "inverse_frames", "pair", "the inverse models read the motion (o_t+1 - o_t) beside o_t+1: with the crop "
           "held on Boxing's player, 7,500 updates on 30k steps of random actions reach a held-out p(a) of 0.096 from it, "
           "0.055 from the pair (chance 0.056; bench/atari_inverse.py)"),
    Switch("dqn", "coins", "one", "each head draws its own coin: the crop keeps exploring while the game action is "
           "greedy, and the other way round"),
    Switch("dqn", "bf16", False, "bfloat16 convolutions and Linear where the device computes them natively (1.5x "
           "faster at batch 32, learning unchanged on the toy tests); fp32 elsewhere either way"),
)
PROFILES = ("ours", "paper")


def switches_table() -> str:
    """The README's table of the profiles' switches (a test keeps the README's equal to it)."""
    from sugarl_ros.core.config import DqnConfig

    defaults = {"atari": AtariConfig(), "dqn": DqnConfig()}
    rows = [f"| `{s.settings}_{s.name}` | `{getattr(defaults[s.settings], s.name)}` | `{s.paper}` | {s.why} |" for s in PAPER]
    return "\n".join(["| parameter | ours | paper | why ours differs |", "|---|---|---|---|", *rows])


def profile(name: str, method: str = "") -> tuple[dict, dict]:
    """The (AtariConfig, DqnConfig) field values of a profile for a method of `sugarl-atari train`: none for
    `ours` (the defaults), `PAPER`'s for `paper`, where two baselines are the reference code's own: the
    dqn_full normaliser is Nature DQN on the 4-frame stack (no memory beyond it) and the single policy
    moves the crop to one of the 4 neighbouring cells (no stay) with its one head. ValueError names an
    unknown profile."""
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}: one of {', '.join(PROFILES)}")
    chosen = {"atari": {}, "dqn": {}}
    for switch in PAPER if name == "paper" else ():
        chosen[switch.settings][switch.name] = switch.paper
    if name == "paper" and method == "dqn_full":
        chosen["dqn"]["frame_stack"] = 1
    if name == "paper" and method == "single":
        chosen["atari"].update(sensory_mode="relative", relative_moves="grid_no_stay")
    return chosen["atari"], chosen["dqn"]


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
        return Spaces(self.name, Discrete(actions), Discrete(grid.options), settings.image_channels, settings.frame_size,
                      settings.game, settings.frame_skip, grid)

    def step_duration(self, settings: AtariConfig) -> float:
        return settings.step_duration

    def sensory_topics(self, settings: AtariConfig) -> dict[str, str]:
        """camera/cmd_vel always (a Twist moves the crop in the relative mode; in the absolute mode the bridge
        rejects one, naming camera/cell), and camera/cell in the absolute mode."""
        return {"camera/cmd_vel": "twist", **({"camera/cell": "cell"} if settings.sensory_mode == "absolute" else {})}

    def sensory_command(self, sensory: np.ndarray, settings: AtariConfig, step_s: float | None = None) -> tuple[str, object]:
        option = int(sensory[0])   # a grid cell or a move of one cell: no rate to scale
        if settings.sensory_mode == "absolute":
            return "camera/cell", option
        return "camera/cmd_vel", ((0.0, *option_to_twist(settings.grid.move_of(option))), (0.0, 0.0, 0.0))

    profiles = PROFILES

    def profile_parameters(self, name: str) -> dict[str, object]:
        """Every switch of `PAPER` as its parameter (atari_*, dqn_*, and sac_* where SUGARL-SAC has the field:
        both Atari agents see the same observation and scoring): the paper's values, or ours (the defaults)."""
        if name not in PROFILES:
            return super().profile_parameters(name)
        from sugarl_ros.core.config import DqnConfig, SacConfig

        defaults = {"atari": AtariConfig(), "dqn": DqnConfig()}
        chosen = {}
        for switch in PAPER:
            value = switch.paper if name == "paper" else getattr(defaults[switch.settings], switch.name)
            chosen[f"{switch.settings}_{switch.name}"] = value
            if switch.settings == "dqn" and hasattr(SacConfig(), switch.name):
                chosen[f"sac_{switch.name}"] = value
        return chosen

    def describe(self, settings: AtariConfig) -> str:
        return f"{settings.game} seen through a {settings.fovea}x{settings.fovea} crop ({settings.sensory_mode})"

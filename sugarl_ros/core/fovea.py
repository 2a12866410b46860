"""The 2D active view: a foveal crop of a frame that a sensory action moves (pure: no ROS).

The Atari counterpart of `camera.py`. A `FoveaGrid` knows where the crop may go and what each sensory
option does; the env crops with it, the PVM places crops back on a blank canvas at their positions (a
stack or max of canvases is memory "at crop positions"), and the baselines' scripted views are
sequences of its options. Positions are (row, col) of the crop's top-left pixel in the frame.

Sensory options (one discrete set either way, so a Q head has one output per option):
- absolute: option i puts the crop at cell i of a `cells` x `cells` grid (row-major). The cells span the
  whole frame, first at 0, last at frame - fovea (the reference code's `range(0, 34, 8)[:4]` for fovea 50
  stops at 24 and never looks at the last 10 rows and columns).
- relative, `moves: compass`: option i moves the crop by MOVES[i] x `move_pixels` (stay, then the 8
  compass moves), clipped to the frame; `moves: grid` (the paper's): stay or a move to one of the 4
  neighbouring cells of the absolute grid (MOVES[:5] in cells), staying at the grid's edge;
  `grid_no_stay` (the reference's single-policy baseline): the 4 moves alone (MOVES[1:5]).

A crop may show the last `history` frames (channels concatenated, oldest first), all cut at the newest
crop position: the reference code's 4-frame stack cropped where the crop is now, so that motion inside
the crop is visible in one observation.

Over ROS (DESIGN.md) a relative option travels as a Twist on camera/cmd_vel (linear.y left, linear.z up,
in moves per step: `option_to_twist` / `twist_to_option`, one function each way) and an absolute cell as
its index.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

SENSORY_MODES = ("absolute", "relative")
RELATIVE_MOVES = ("compass", "grid", "grid_no_stay")
MOVES = np.array([(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)], np.int64)
MOVE_NAMES = ("stay", "up", "down", "left", "right", "up-left", "up-right", "down-left", "down-right")
STATIC_VIEWS = ("center", "upper_left", "bottom_right")   # the paper's static baselines
# each relative move set's moves (indices into MOVES), option by option
MOVE_SETS = {"compass": tuple(range(9)), "grid": (0, 1, 2, 3, 4), "grid_no_stay": (1, 2, 3, 4)}
STAY = -1   # no sensory command (a bridge step without one): the crop stays where it is, in either mode


class FrameChannels:
    """The image channels of a foveal env's config (its `grayscale` and `frame_history` fields)."""

    @property
    def channels(self) -> int:
        """Colour channels of one frame (1 grey, 3 RGB)."""
        return 1 if self.grayscale else 3

    @property
    def image_channels(self) -> int:
        """Channels of an observation's image: each of the `frame_history` frames' colour channels."""
        return self.channels * self.frame_history


@dataclass(frozen=True)
class FoveaGrid:
    """Where a `fovea` x `fovea` crop of a `frame` x `frame` image may go, and the sensory options."""

    frame: int = 84                 # side of the (square) full frame, pixels
    fovea: int = 50                 # side of the foveal crop, pixels (the paper: 20, 30, 50; = frame: full view; 0: none)
    mode: str = "absolute"          # absolute (grid cells) | relative (moves)
    cells: int = 4                  # absolute: cells per side of the grid of crop positions (the paper: 4)
    move_pixels: int = 10           # relative, compass moves: pixels per move along each axis
    moves: str = "compass"          # relative: compass (stay + 8 moves of move_pixels) | grid (stay + 4 cell moves) | grid_no_stay
    history: int = 1                # frames one crop shows, all at the newest position (the paper's code: 4)
    start_view: str = "center"      # where the crop is at a game's start: center | upper_left | bottom_right

    def __post_init__(self) -> None:
        if self.mode not in SENSORY_MODES:
            raise ValueError(f"sensory mode must be one of {', '.join(SENSORY_MODES)}, got {self.mode!r}")
        if self.moves not in RELATIVE_MOVES:
            raise ValueError(f"relative moves must be one of {', '.join(RELATIVE_MOVES)}, got {self.moves!r}")
        if self.history < 1:
            raise ValueError(f"history (frames a crop shows) must be positive, got {self.history}")
        self.start()   # raises on an unknown view
        if not 0 <= self.fovea <= self.frame:   # 0: no crop (the periphery alone)
            raise ValueError(f"fovea size must be within 0..{self.frame} (the frame), got {self.fovea}")
        if self.cells < 1 or self.move_pixels < 1:
            raise ValueError(f"cells and move_pixels must be positive, got {self.cells} and {self.move_pixels}")

    def matches(self, other: "FoveaGrid") -> bool:
        """The same crops and options, the start view aside: where a game starts changes nothing a network
        reads (and a checkpoint written before the start view was kept holds none)."""
        return isinstance(other, FoveaGrid) and dataclasses.replace(self, start_view=other.start_view) == other

    def describe(self) -> str:
        """The view in words, for errors: its mode, crop, grid and (relative mode) moves."""
        text = f"{self.mode}, fovea {self.fovea} of {self.frame}, {self.cells}x{self.cells} cells"
        if self.mode == "absolute":
            return text
        if self.moves == "compass":
            return text + f", stay or 8 compass moves of {self.move_pixels} px"
        return text + (", stay or " if self.moves == "grid" else ", ") + "a move to one of the 4 neighbouring cells"

    @property
    def span(self) -> int:
        """The largest row (or column) of a crop's top-left pixel."""
        return self.frame - self.fovea

    @cached_property
    def positions(self) -> np.ndarray:
        """(cells^2, 2) absolute crop positions, row-major (a full view: one position); read-only, computed once
        (`apply` reads it every step)."""
        side = np.rint(np.linspace(0, self.span, self.cells if self.span else 1)).astype(np.int64)
        rows, cols = np.meshgrid(side, side, indexing="ij")
        out = np.stack([rows.ravel(), cols.ravel()], axis=1)
        out.setflags(write=False)
        return out

    @property
    def options(self) -> int:
        """How many sensory options there are (the size of a Q^s head)."""
        return len(self.positions) if self.mode == "absolute" else len(MOVE_SETS[self.moves])

    def move_of(self, option: int) -> int:
        """The move (an index into MOVES, what a Twist carries) of a relative option."""
        return MOVE_SETS[self.moves][int(option)]

    def option_of(self, move: int) -> int:
        """The relative option of a move (`twist_to_option`'s); ValueError for one this view has not."""
        moves = MOVE_SETS[self.moves]
        if move not in moves:
            raise ValueError(f"the move {MOVE_NAMES[move]} is not one of this view's ({', '.join(MOVE_NAMES[m] for m in moves)})")
        return moves.index(move)

    def clip(self, position) -> np.ndarray:
        return np.clip(np.asarray(position, np.int64), 0, self.span)

    def apply(self, position, option: int) -> np.ndarray:
        """The crop position after sensory option `option` from `position` (row, col); STAY keeps it."""
        option = int(option)
        if option == STAY:
            return self.clip(position)
        if not 0 <= option < self.options:
            raise ValueError(f"sensory option {option} is outside 0..{self.options - 1} ({self.mode} mode)")
        if self.mode == "absolute":
            return self.positions[option].copy()
        move = MOVES[self.move_of(option)]
        if self.moves != "compass":   # to the neighbouring cell (from the nearest one, were it off the grid)
            side = self.positions[:: self.cells, 0]   # the grid's rows (= its columns)
            cell = np.abs(side[None, :] - np.asarray(position, np.int64)[:, None]).argmin(axis=1)
            return side[np.clip(cell + move, 0, len(side) - 1)]
        return self.clip(np.asarray(position, np.int64) + move * self.move_pixels)

    def taken(self, option: int, position) -> int:
        """The option a step took, as a learner reads it: STAY becomes relative mode's "stay" (0; STAY where its
        moves have none), or in absolute mode the cell the crop stays at (STAY when it stays off the grid, e.g.
        at the center start)."""
        if int(option) != STAY:
            return int(option)
        if self.mode == "relative":
            return self.option_of(0) if 0 in MOVE_SETS[self.moves] else STAY
        match = np.nonzero((self.positions == np.asarray(position)).all(axis=1))[0]
        return int(match[0]) if len(match) else STAY

    def start(self, view: str | tuple[int, int] | None = None) -> np.ndarray:
        """A named start position (STATIC_VIEWS) or an explicit (row, col), clipped; None: `start_view`."""
        view = self.start_view if view is None else view
        if isinstance(view, str):
            named = {"center": (self.span // 2, self.span // 2), "upper_left": (0, 0), "bottom_right": (self.span, self.span)}
            if view not in named:
                raise ValueError(f"start view must be one of {', '.join(named)} or (row, col), got {view!r}")
            return np.array(named[view], np.int64)
        return self.clip(view)

    def crop(self, frame: np.ndarray, position) -> np.ndarray:
        """O[r:r+f, c:c+f] of a frame (H, W, ...)."""
        r, c = (int(v) for v in position)
        return frame[r:r + self.fovea, c:c + self.fovea].copy()

    def canvas(self, crop: np.ndarray, position, periphery: np.ndarray | None = None) -> np.ndarray:
        """The crop placed at its position on a frame-sized canvas: zeros elsewhere, or the periphery
        (a low-resolution full frame) scaled up to the frame's size when given."""
        shape = (self.frame, self.frame) + crop.shape[2:]
        out = np.zeros(shape, crop.dtype) if periphery is None else upsample(periphery, self.frame).reshape(shape)
        r, c = (int(v) for v in position)
        out[r:r + self.fovea, c:c + self.fovea] = crop
        return out

    def seen(self, position) -> np.ndarray:
        """(frame, frame) bool: the pixels a crop at this position shows (for heat maps of the gaze)."""
        mask = np.zeros((self.frame, self.frame), bool)
        r, c = (int(v) for v in position)
        mask[r:r + self.fovea, c:c + self.fovea] = True
        return mask


def twist_to_option(linear_y: float, linear_z: float) -> int:
    """The move (an index into MOVES: the compass view's option; another view's is `FoveaGrid.option_of`) a
    Twist asks for: its linear.y (left, REP-103) and linear.z (up) in moves per agent step, each rounded to
    -1, 0 or +1 (a crop moving left lowers its column, up its row). Raises ValueError on a non-finite
    value. `option_to_twist` is the inverse."""
    if not (np.isfinite(linear_y) and np.isfinite(linear_z)):
        raise ValueError(f"crop velocity must be finite, got linear.y={linear_y}, linear.z={linear_z}")
    move = (-int(np.clip(np.rint(linear_z), -1, 1)), -int(np.clip(np.rint(linear_y), -1, 1)))
    return int(np.nonzero((MOVES == move).all(axis=1))[0][0])


def option_to_twist(option: int) -> tuple[float, float]:
    """(linear.y, linear.z) of a move (MOVES index; a view's option: `FoveaGrid.move_of`): what a policy
    publishes on camera/cmd_vel."""
    drow, dcol = (int(v) for v in MOVES[int(option)])
    return float(-dcol), float(-drow)


def downsample(frame: np.ndarray, size: int) -> np.ndarray:
    """The periphery: the whole frame at size x size (area averaging)."""
    import cv2   # here, not at import: the policy and the trainer import this module and need no image library

    out = cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
    return out.reshape((size, size) + frame.shape[2:])


def upsample(image: np.ndarray, size: int) -> np.ndarray:
    """A periphery drawn back at the frame's size (nearest: each low-resolution pixel a block)."""
    import cv2

    out = cv2.resize(image, (size, size), interpolation=cv2.INTER_NEAREST)
    return out.reshape((size, size) + image.shape[2:])


def option_histogram(options: np.ndarray, count: int) -> tuple[np.ndarray, float]:
    """How often each sensory option was taken (frequencies, sum 1) and their KL divergence from uniform
    (nats; 0: every option equally often, log(count): always one option), as in the paper's figure."""
    freq = np.bincount(np.asarray(options, np.int64).ravel(), minlength=count)[:count].astype(np.float64)
    if freq.sum() == 0:
        raise ValueError("no sensory options to count")
    freq /= freq.sum()
    nz = freq > 0
    return freq, float((freq[nz] * np.log(freq[nz] * count)).sum())

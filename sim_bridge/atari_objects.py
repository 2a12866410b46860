"""Where a game's objects are, read from the emulator's RAM: the 2D counterpart of Robosuite's segmentation.

The per-game RAM maps are OCAtari's (ocatari 2.2.1, MIT licence, Delfosse et al. 2023: `ocatari/ram/boxing.py`,
`pong.py`, `breakout.py`), taken as data: the package itself pins opencv-python (not the headless build this
project uses) and pulls in pygame, keyboard, scikit-learn and seaborn, so it is not installed. Boxes are
(x, y, w, h) in pixels of the 160x210 screen (x the column); an object that is not on the screen is None.

An object is in view when its box, mapped onto the preprocessed frame (`frame` x `frame`, each axis scaled
on its own), overlaps the crop by at least half of the box's area (`in_view`).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sugarl_ros.core.fovea import FoveaGrid

SCREEN = (210, 160)   # ALE's screen: rows, columns
OBJECTS = ("player", "ball", "opponent")
Box = tuple[int, int, int, int]


def _boxing(ram: np.ndarray) -> dict[str, Box | None]:
    """The two boxers (14x46): the player white, the opponent black; no ball."""
    return {"player": (int(ram[32]) + 5, int(ram[34]) + 38, 14, 46),
            "opponent": (int(ram[33]) + 4, int(ram[35]) + 38, 14, 46)}


def _pong(ram: np.ndarray) -> dict[str, Box | None]:
    """The player's paddle (right, green), the opponent's (left, orange) and the ball (2x4)."""
    ball = (int(ram[49]) - 49, int(ram[54]) - 14, 2, 4) if ram[54] != 0 and ram[49] > 49 else None
    enemy, player = int(ram[50]), int(ram[51])
    opponent = None
    if enemy > 33:
        opponent = (16, 34, 4, enemy - 33) if enemy - 15 < 34 else \
            (16, enemy - 15, 4, 209 - enemy) if enemy > 194 else (16, enemy - 15, 4, 15)
    paddle = None
    if player > 13:
        paddle = (140, 34, 4, player - 33) if player < 47 else \
            (140, player - 13, 4, 207 - player) if player > 192 else (140, player - 13, 4, 15)
    return {"player": paddle, "ball": ball, "opponent": opponent}


def _breakout(ram: np.ndarray) -> dict[str, Box | None]:
    """The paddle (16x4, on row 189) and the ball (2x4); no opponent."""
    ball = (int(ram[99]) - 49, int(ram[101]) + 9, 2, 4) if ram[101] != 0 and int(ram[101]) + 9 <= 196 else None
    return {"player": (int(ram[72]) - 47, 189, 16, 4), "ball": ball}


GAMES: dict[str, Callable[[np.ndarray], dict[str, Box | None]]] = {"boxing": _boxing, "pong": _pong, "breakout": _breakout}


def object_boxes(game: str, ram: np.ndarray) -> dict[str, Box | None] | None:
    """The boxes of a game's objects (OBJECTS it has; None: not on screen), or None for a game without a map."""
    reader = GAMES.get(game)
    return None if reader is None else reader(np.asarray(ram, np.uint8))


def frame_box(box: Box, grid: FoveaGrid) -> tuple[float, float, float, float]:
    """(top, left, bottom, right) of a screen box mapped onto the `frame` x `frame` frame (each axis scaled on
    its own)."""
    x, y, w, h = box
    sy, sx = grid.frame / SCREEN[0], grid.frame / SCREEN[1]
    return y * sy, x * sx, (y + h) * sy, (x + w) * sx


def overlap(box: Box, positions, grid: FoveaGrid) -> np.ndarray:
    """The area of the box (on the frame) inside the crop at each of `positions` ((N, 2) rows, cols), (N,)."""
    top, left, bottom, right = frame_box(box, grid)
    r, c = (np.asarray(positions, float).reshape(-1, 2)[:, i] for i in (0, 1))
    rows = np.clip(np.minimum(bottom, r + grid.fovea) - np.maximum(top, r), 0.0, None)
    cols = np.clip(np.minimum(right, c + grid.fovea) - np.maximum(left, c), 0.0, None)
    return rows * cols


def in_view(box: Box | None, position, grid: FoveaGrid) -> bool:
    """Whether at least half of the box (mapped from the screen onto the frame) lies inside the crop at
    `position` (row, col)."""
    if box is None or grid.fovea == 0:
        return False
    top, left, bottom, right = frame_box(box, grid)
    return float(overlap(box, position, grid)[0]) >= 0.5 * (bottom - top) * (right - left) > 0

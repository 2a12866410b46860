"""Scripted sensory policies, the baselines' cameras (pure: numpy only).

- The 5-DoF camera's (continuous sensory actions in [-1, 1]): `fixed` holds still, `random` is uniform,
  `raster` sweeps a yaw x pitch grid from the start view (`raster_action`), restarting every episode.
- The foveal grid's (discrete options of a `fovea.FoveaGrid`): `random`, `raster` over the absolute
  grid's cells, `static` (the relative mode's stay, so the crop keeps its start view): `scripted_options`.

An agent whose sensory policy is scripted acts with these, and so does an evaluation of a checkpoint's
motor policy under another view; the learners fit what the scripted camera did, never the learned head.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from sugarl_ros.core.camera import SENSORY_DIM
from sugarl_ros.core.fovea import FoveaGrid

CAMERA_POLICIES = ("fixed", "random", "raster")   # the 5-DoF camera's scripted policies
VIEW_POLICIES = ("random", "raster", "static")    # the foveal grid's

RASTER_YAW_CELLS, RASTER_PITCH_CELLS = 5, 3   # grid of camera poses swept by the raster policy
RASTER_CELL_STEPS = 2                         # agent steps at full speed between neighbouring cells (10 deg)
RASTER_DWELL = 2                              # steps the camera holds still at each cell


@lru_cache(maxsize=1)
def _raster_cycle() -> np.ndarray:
    """One period of the raster sweep, (T, 5) sensory actions: from the start view to the first cell,
    a serpentine over the yaw x pitch grid (holding RASTER_DWELL steps at each cell), back to the start."""
    half_yaw, half_pitch = RASTER_YAW_CELLS // 2, RASTER_PITCH_CELLS // 2
    cells = []
    for row, pitch in enumerate(range(-half_pitch, half_pitch + 1)):
        yaws = list(range(-half_yaw, half_yaw + 1))
        cells += [(yaw, pitch) for yaw in (yaws if row % 2 == 0 else yaws[::-1])]
    actions, here = [], np.zeros(2, int)
    for i, target in enumerate([*cells, (0, 0)]):
        goal = np.array(target) * RASTER_CELL_STEPS
        while np.any(here != goal):
            move = np.zeros(SENSORY_DIM, np.float32)
            axis = 0 if here[0] != goal[0] else 1
            move[3 + axis] = np.sign(goal[axis] - here[axis])
            here[axis] += int(move[3 + axis])
            actions.append(move)
        actions += [np.zeros(SENSORY_DIM, np.float32)] * (RASTER_DWELL if i < len(cells) else 0)
    return np.stack(actions)


def raster_action(episode_step: np.ndarray | int) -> np.ndarray:
    """The raster policy's sensory action at an agent step of an episode ((5,) or (N,5)); it restarts
    at every episode from the start view and repeats its sweep if the episode is longer."""
    cycle = _raster_cycle()
    return cycle[np.asarray(episode_step) % len(cycle)]


def camera_actions(kind: str, episode_steps: np.ndarray, rng: np.random.Generator, dim: int = SENSORY_DIM,
                   dtype=np.float32) -> np.ndarray:
    """A scripted camera's sensory actions (N, dim) of `dtype` at these agent steps of an episode: fixed
    zeros, random uniform in [-1, 1] (drawn from `rng`), raster the sweep (the 5-DoF camera's only)."""
    n = len(episode_steps)
    if kind == "fixed":
        return np.zeros((n, dim), dtype)
    if kind == "random":
        return rng.uniform(-1, 1, (n, dim)).astype(dtype)
    if kind == "raster":
        if dim != SENSORY_DIM:
            raise ValueError(f"the raster sweep turns a 5-DoF camera; this sensory action has {dim} dimensions")
        return raster_action(episode_steps).astype(dtype)
    raise ValueError(f"unknown scripted camera {kind!r}: one of {', '.join(CAMERA_POLICIES)}")


def scripted_options(kind: str, grid: FoveaGrid, episode_steps: np.ndarray | int,
                     rng: np.random.Generator | None = None) -> np.ndarray:
    """The baselines' sensory options at these agent steps of an episode (int array of the same shape).

    random: uniform over the options (absolute: a random cell each step; relative: a random move);
    raster: absolute mode's cells in row-major order, one per step, from cell 0 at every episode start
    (then again); static: always the relative "stay" (0), so the crop keeps the episode's start view.
    """
    steps = np.asarray(episode_steps, np.int64)
    if kind == "random":
        return (rng or np.random.default_rng()).integers(0, grid.options, size=steps.shape)
    if kind == "raster":
        if grid.mode != "absolute":
            raise ValueError("a raster scan visits the grid cells: it needs the absolute sensory mode")
        return steps % grid.options
    if kind == "static":
        if grid.mode != "relative":
            raise ValueError("a static view never moves: it needs the relative sensory mode (option 0 stays)")
        return np.zeros_like(steps)
    raise ValueError(f"unknown scripted view {kind!r}: random, raster or static")

"""The 2D active view without an emulator: crop geometry, moves and their Twists, the baselines' scripted
views, the sensory histogram."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.atari_env import ActiveAtariEnv, AtariConfig
from sugarl_ros.core.fovea import MOVE_NAMES, MOVES, FoveaGrid, option_histogram, option_to_twist, twist_to_option
from sugarl_ros.core.scripted import scripted_options


# --- crop geometry -------------------------------------------------------------------------------------
def test_grid_cells_span_the_frame_and_a_crop_is_the_frames_window_placed_back_on_a_blank_canvas():
    grid = FoveaGrid(84, 50, "absolute", cells=4)
    assert grid.options == 16
    assert grid.positions[:4].tolist() == [[0, 0], [0, 11], [0, 23], [0, 34]]   # 34 = 84 - 50: the last cell ends at the edge
    assert grid.positions[15].tolist() == [34, 34] and grid.positions[4].tolist() == [11, 0]   # row-major
    frame = np.arange(84 * 84, dtype=np.int64).reshape(84, 84, 1)
    crop = grid.crop(frame, (11, 23))
    assert crop.shape == (50, 50, 1)
    assert crop[0, 0, 0] == 11 * 84 + 23 and crop[49, 49, 0] == 60 * 84 + 72   # O[x:x+h, y:y+w]
    canvas = grid.canvas(crop, (11, 23))
    assert (canvas[11:61, 23:73] == frame[11:61, 23:73]).all()
    inside = grid.seen((11, 23))
    assert inside.sum() == 2500 and (canvas[~inside] == 0).all()
    # a periphery (the whole frame at 20x20) fills the rest, each low-resolution pixel a block
    periphery = np.arange(400, dtype=np.int64).reshape(20, 20, 1)
    with_periphery = grid.canvas(crop, (11, 23), periphery)
    assert (with_periphery[11:61, 23:73] == crop).all()
    assert with_periphery[0, 0, 0] == 0 and with_periphery[83, 83, 0] == 399 and with_periphery[83, 0, 0] == 380
    assert FoveaGrid(84, 84).positions.tolist() == [[0, 0]]   # the full view: one position


def test_relative_moves_are_clipped_to_the_frame_and_bad_options_and_sizes_are_named():
    grid = FoveaGrid(84, 30, "relative", move_pixels=10)
    assert grid.options == 9 and MOVES[0].tolist() == [0, 0]
    assert grid.apply((20, 20), 2).tolist() == [30, 20]      # down
    assert grid.apply((20, 20), 5).tolist() == [10, 10]      # up-left
    assert grid.apply((50, 3), 8).tolist() == [54, 13]       # down-right, clipped at 84 - 30
    assert grid.apply((0, 0), 3).tolist() == [0, 0]          # left of the edge stays at it
    assert grid.start("center").tolist() == [27, 27] and grid.start("bottom_right").tolist() == [54, 54]
    with pytest.raises(ValueError, match="sensory option 9 is outside 0..8"):
        grid.apply((0, 0), 9)
    with pytest.raises(ValueError, match="fovea size must be within 0..84"):
        FoveaGrid(84, 90)
    with pytest.raises(ValueError, match="start view must be one of"):
        AtariConfig(start_view="top")


def test_a_relative_option_travels_as_a_twist_and_back_left_and_up_as_rep103_says():
    for option in range(len(MOVES)):
        assert twist_to_option(*option_to_twist(option)) == option
    assert option_to_twist(MOVE_NAMES.index("left")) == (1.0, 0.0)      # +y is left: the column falls
    assert option_to_twist(MOVE_NAMES.index("up")) == (0.0, 1.0)        # +z is up: the row falls
    assert MOVE_NAMES[twist_to_option(-0.8, 0.7)] == "up-right"          # rounded to one move per step
    assert MOVE_NAMES[twist_to_option(0.2, -3.0)] == "down"              # small is none, large is one
    grid = FoveaGrid(84, 30, "relative", move_pixels=10)
    assert grid.apply((20, 20), twist_to_option(1.0, 0.0)).tolist() == [20, 10]
    with pytest.raises(ValueError, match="crop velocity must be finite"):
        twist_to_option(float("nan"), 0.0)


def test_grid_moves_go_to_a_neighbouring_cell_and_travel_as_the_twists_of_their_moves():
    """The paper's relative control: stay or one of the 4 neighbouring cells of the 4x4 grid (clipped at its
    edge); the reference single policy's: the 4 moves without stay. A Twist carries the move, the view maps
    it to its option, and a move the view has not (a diagonal) is named."""
    from sugarl_ros.core.backends.atari import AtariSpec

    grid, no_stay = (FoveaGrid(84, 30, "relative", moves=moves) for moves in ("grid", "grid_no_stay"))
    assert (grid.options, no_stay.options) == (5, 4) and grid.positions[:4, 1].tolist() == [0, 18, 36, 54]
    position = np.array([0, 0])
    for name, expected in (("right", [0, 18]), ("down", [18, 18]), ("down", [36, 18]), ("down", [54, 18]),
                           ("down", [54, 18]), ("left", [54, 0]), ("up", [36, 0]), ("stay", [36, 0])):
        position = grid.apply(position, grid.option_of(MOVE_NAMES.index(name)))
        assert position.tolist() == expected, name
    assert grid.apply((27, 27), grid.option_of(MOVE_NAMES.index("right"))).tolist() == [18, 36]   # off the grid: the nearest cell
    for view in (grid, no_stay):
        for option in range(view.options):
            assert view.option_of(twist_to_option(*option_to_twist(view.move_of(option)))) == option
            topic, (linear, _) = AtariSpec().sensory_command(np.array([option]), AtariConfig(
                fovea=30, sensory_mode="relative", relative_moves=view.moves))
            assert topic == "camera/cmd_vel" and twist_to_option(linear[1], linear[2]) == view.move_of(option)
    assert [MOVE_NAMES[no_stay.move_of(o)] for o in range(4)] == ["up", "down", "left", "right"]
    assert (grid.taken(-1, (0, 0)), no_stay.taken(-1, (0, 0))) == (0, -1), "no command: stay, or none without it"
    with pytest.raises(ValueError, match="the move up-left is not one of this view's \\(stay, up, down, left, right\\)"):
        grid.option_of(MOVE_NAMES.index("up-left"))


# --- the baselines' views ---------------------------------------------------------------------------------
def test_raster_visits_the_cells_in_order_static_keeps_the_start_view_and_random_uses_every_option():
    grid = FoveaGrid(84, 50, "absolute")
    steps = np.arange(40)
    assert scripted_options("raster", grid, steps).tolist() == [s % 16 for s in range(40)]
    env = ActiveAtariEnv(AtariConfig(game="boxing"), seed=1)
    env.reset(seed=1)
    seen = [env.step({"motor": 0, "sensory": int(o)})[0]["position"].tolist() for o in scripted_options("raster", grid, steps[:17])]
    assert seen == grid.positions.tolist() + [[0, 0]]   # row-major over the whole frame, then again
    for view, expected in (("center", [17, 17]), ("upper_left", [0, 0]), ("bottom_right", [34, 34])):
        static = ActiveAtariEnv(AtariConfig(game="boxing", sensory_mode="relative", start_view=view), seed=1)
        obs, _ = static.reset(seed=1)
        options = scripted_options("static", static.grid, np.arange(30))
        positions = [obs["position"].tolist()] + [static.step({"motor": 2, "sensory": int(o)})[0]["position"].tolist()
                                                  for o in options]
        assert positions == [expected] * 31, view
    draws = scripted_options("random", grid, np.arange(4000), np.random.default_rng(0))
    freq, kl = option_histogram(draws, 16)
    assert (freq > 0.04).all() and kl < 0.01
    assert (scripted_options("random", grid, steps, np.random.default_rng(7)) ==
            scripted_options("random", grid, steps, np.random.default_rng(7))).all()
    with pytest.raises(ValueError, match="raster scan visits the grid cells"):
        scripted_options("raster", FoveaGrid(84, 50, "relative"), steps)


def test_the_sensory_histogram_and_its_kl_from_uniform():
    freq, kl = option_histogram(np.array([0, 0, 1, 3]), 4)
    assert freq.tolist() == [0.5, 0.25, 0.0, 0.25]
    assert kl == pytest.approx(0.5 * math.log(2) + 0.25 * math.log(1) + 0.25 * math.log(1))
    assert option_histogram(np.full(10, 2), 4)[1] == pytest.approx(math.log(4))   # always one option
    assert option_histogram(np.arange(8) % 4, 4)[1] == pytest.approx(0.0)

"""The active-vision Atari env (ale-py): each observation the crop of the preprocessed frame, DQN's
preprocessing, lost lives, reward clipping, and a bag's crops checked against the view."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sim_bridge.atari_env import ActiveAtariEnv, AtariConfig
from sugarl_ros.core.bags import BagError
from sugarl_ros.core.fovea import FoveaGrid
from sugarl_ros.core.ingest import Episodes, Fit, Observation, check_fit


# --- the env --------------------------------------------------------------------------------------------
def test_each_observation_is_the_crop_of_the_preprocessed_frame_where_the_last_sensory_option_put_it():
    env = ActiveAtariEnv(AtariConfig(game="boxing", fovea=30, periphery=20), seed=3)
    obs, info = env.reset(seed=3)
    assert obs["position"].tolist() == env.grid.start("center").tolist() == [27, 27]
    assert env.observation_space.contains(obs)
    for option in (0, 15, 6, 6, 9):
        obs, _, _, _, info = env.step({"motor": 3, "sensory": option})
        assert obs["position"].tolist() == env.grid.positions[option].tolist() == info["position"].tolist()
        r, c = obs["position"]
        assert (obs["fovea"] == env.frame[r:r + 30, c:c + 30]).all()
        expected = cv2.resize(env.frame, (20, 20), interpolation=cv2.INTER_AREA)[:, :, None]
        assert (obs["periphery"] == expected).all()
        assert env.observation_space.contains(obs)
    assert env.frame.std() > 0   # a real game screen, not a blank
    with pytest.raises(ValueError, match="sensory option 16 is outside"):
        env.step({"motor": 0, "sensory": 16})
    with pytest.raises(ValueError, match="motor action 18 is outside 0..17 \\(boxing\\)"):
        env.step({"motor": 18, "sensory": 0})
    with pytest.raises(ValueError, match="unknown Atari game 'boxen'"):
        ActiveAtariEnv(AtariConfig(game="boxen"))


def test_the_paper_profiles_observation_is_the_last_four_frames_cut_at_the_newest_crop_and_its_pvm_the_max_of_three():
    """The reference's input: the 4-frame stack cropped where the crop is now (zeros before the game's first
    frame), on a blank canvas; its PVM the pixel-wise max over the last 3 such canvases. The paper profile's
    crop starts at (0, 0) and moves to a neighbouring grid cell (or stays)."""
    from sugarl_ros.core.backends.atari import profile
    from sugarl_ros.core.pvm import PVMBuffer

    atari, dqn = profile("paper")
    assert (dqn["pvm_mode"], dqn["frame_stack"], atari["frame_history"]) == ("max", 3, 4)
    env = ActiveAtariEnv(AtariConfig(game="breakout", fovea=30, sensory_mode="relative", **atari), seed=2)
    assert env.grid.options == 5 and env.observation_space["fovea"].shape == (30, 30, 4)
    obs, _ = env.reset(seed=2)
    assert obs["position"].tolist() == [0, 0]
    frames = [np.zeros((84, 84), np.uint8)] * 3 + [env.frame[:, :, 0].copy()]   # every full frame, by hand
    pvm, canvases = PVMBuffer(dqn["frame_stack"], dqn["pvm_mode"]), []
    # stay, down, right, right, up, left, then right past the grid's edge: it stays in the last column
    for step, (option, position) in enumerate(((0, (0, 0)), (2, (18, 0)), (4, (18, 18)), (4, (18, 36)), (1, (0, 36)),
                                               (3, (0, 18)), (4, (0, 36)), (4, (0, 54)), (4, (0, 54)))):
        if step:
            obs, _, _, _, _ = env.step({"motor": 1 if step < 3 else 2 + step % 2, "sensory": option})
            frames.append(env.frame[:, :, 0].copy())
        r, c = obs["position"]
        assert (r, c) == position
        for k in range(4):   # channel k: the frame 3 - k steps back, at today's crop position
            assert (obs["fovea"][:, :, k] == frames[-4 + k][r:r + 30, c:c + 30]).all(), (step, k)
        canvas = env.canvas(obs)
        assert canvas.shape == (84, 84, 4) and (canvas[r:r + 30, c:c + 30] == obs["fovea"]).all()
        assert canvas.sum() == obs["fovea"].sum()   # zeros around the crop
        canvases.append(canvas)
        pvm.push(canvas, None, np.eye(4))
        expected = np.max(([np.zeros_like(canvas)] * 2 + canvases)[-3:], axis=0).transpose(2, 0, 1)
        assert (pvm.observation() == expected).all(), step
    assert len({f.tobytes() for f in frames[3:]}) > 5, "the ball and paddle move: the frames differ"
    with pytest.raises(ValueError, match="sensory option 5 is outside 0..4"):
        env.step({"motor": 0, "sensory": 5})
    # as the reference's stack: it goes on through a lost life (the game goes on), zeros after a game's reset
    full = ActiveAtariEnv(AtariConfig(game="breakout", fovea=84, frame_history=4), seed=3)
    obs, _ = full.reset(seed=3)
    rng, terminated = np.random.default_rng(3), False
    while not terminated:   # random play loses a life within a few hundred steps
        obs, _, terminated, _, info = full.step({"motor": int(rng.integers(4)), "sensory": 0})
    assert info["lives"] > 0, "a lost life, not the game's end"
    after, _ = full.reset()
    assert (after["fovea"][:, :, :3] == obs["fovea"][:, :, 1:]).all() and obs["fovea"][:, :, :3].any()
    again, _ = full.reset(seed=4)
    assert not again["fovea"][:, :, :3].any() and again["fovea"][:, :, 3].any()
    with pytest.raises(ValueError, match="makes 18 channels an image; at most 16"):
        AtariConfig(grayscale=False, frame_history=6)


@pytest.mark.parametrize("game, colours", [
    ("boxing", {"player": (214, 214, 214), "opponent": (0, 0, 0)}),
    ("pong", {"player": (92, 186, 92), "opponent": (213, 130, 74), "ball": (236, 236, 236)}),
    ("breakout", {"player": (200, 72, 72), "ball": (200, 72, 72)})])
def test_the_ram_maps_put_each_object_where_ale_py_draws_it_and_the_crop_shows_it_when_half_of_it_is_inside(game, colours):
    """OCAtari's RAM maps checked against ale-py's screens: on every sampled frame of random play, an object's
    box holds its own colour (the boxers are outlines: about half of their box); the oracle's best cell shows
    every object on the screen."""
    from sim_bridge.atari_objects import in_view, object_boxes

    env = ActiveAtariEnv(AtariConfig(game=game, fovea=30, terminal_on_life_loss=False), seed=1)
    env.reset(seed=1)
    rng, found = np.random.default_rng(1), {name: [] for name in colours}
    for t in range(400):
        _, _, terminated, truncated, info = env.step({"motor": int(rng.integers(len(env.actions))),
                                                      "sensory": int(rng.integers(16))})
        screen, boxes = env.render(), object_boxes(game, env.ale.getRAM())
        assert set(info["in_view"]) == set(boxes) and set(boxes) == set(colours)
        for name, box in boxes.items():
            if box is not None:
                x, y, w, h = box
                found[name].append((screen[max(y, 0):y + h, max(x, 0):x + w] == colours[name]).all(axis=2).mean())
                assert info["in_view"][name] == in_view(box, info["position"], env.grid)
            # the oracle's best cell: at fovea 30 the cells overlap by 12 px, so a box up to 12 frame px on one
            # axis and 24 on the other (every object here) has half of it inside one of them
            assert info["in_view_best"][name] == (box is not None), (name, box)
        if terminated or truncated:
            env.reset()
    for name, shares in found.items():
        assert len(shares) > 100 and np.mean(np.array(shares) > 0.2) > 0.95, (name, len(shares), np.mean(shares))
    # by hand: a 20x20 screen box at (x 80, y 105) is 10.5 x 8 frame pixels at (row 42, col 42)
    grid = FoveaGrid(84, 30)
    assert in_view((80, 105, 20, 20), (27, 27), grid) and in_view((80, 105, 20, 20), (40, 40), grid)
    assert not in_view((80, 105, 20, 20), (0, 0), grid) and not in_view(None, (27, 27), grid)


def test_a_step_plays_four_frames_and_keeps_the_max_of_the_last_two_grey_and_resized():
    config = AtariConfig(game="breakout", noop_max=0, clip_reward=False)
    skip4 = ActiveAtariEnv(config, seed=5)
    skip1 = ActiveAtariEnv(AtariConfig(game="breakout", noop_max=0, clip_reward=False, frame_skip=1), seed=5)
    skip4.reset(seed=5)
    skip1.reset(seed=5)
    for motor in (1, 2, 2, 3, 0, 2):
        screens, raw = [], 0.0
        for _ in range(4):
            raw += skip1.step({"motor": motor, "sensory": 0})[4]["raw_reward"]
            screens.append(skip1.render())
        _, reward, _, _, info = skip4.step({"motor": motor, "sensory": 0})
        grey = cv2.cvtColor(np.maximum(screens[2], screens[3]), cv2.COLOR_RGB2GRAY)
        assert (skip4.frame[:, :, 0] == cv2.resize(grey, (84, 84), interpolation=cv2.INTER_AREA)).all()
        assert info["raw_reward"] == raw == reward
    assert skip4.frame.shape == (84, 84, 1)


def test_a_lost_life_ends_the_training_episode_and_the_game_goes_on_and_rewards_are_clipped():
    env = ActiveAtariEnv(AtariConfig(game="breakout"), seed=0)
    obs, info = env.reset(seed=0)
    assert info["lives"] == 5 and env.fire_reset
    rng = np.random.default_rng(0)
    lives, ends, clipped = [5], [], []
    for _ in range(20_000):
        _, reward, terminated, truncated, info = env.step({"motor": int(rng.integers(4)), "sensory": 0})
        if info["raw_reward"]:
            clipped.append((reward, info["raw_reward"]))
        if terminated or truncated:
            ends.append((info["lives"], terminated, env.ale.game_over()))
            if env.ale.game_over():
                break
            _, info = env.reset()
            lives.append(info["lives"])
    assert lives == [5, 4, 3, 2, 1], lives   # each reset after a lost life goes on with the game
    assert [e[:2] for e in ends] == [(4, True), (3, True), (2, True), (1, True), (0, True)] and ends[-1][2]
    assert env.reset()[1]["lives"] == 5   # game over: a new game
    boxing = ActiveAtariEnv(AtariConfig(game="boxing"), seed=0)
    boxing.reset(seed=0)
    for _ in range(1500):
        _, reward, _, _, info = boxing.step({"motor": int(rng.integers(18)), "sensory": 0})
        if info["raw_reward"]:
            clipped.append((reward, info["raw_reward"]))
    assert len(clipped) > 5 and all(r == math.copysign(1.0, raw) for r, raw in clipped), clipped
    # in evaluation a game is one episode
    whole = ActiveAtariEnv(AtariConfig(game="breakout", terminal_on_life_loss=False), seed=0)
    whole.reset(seed=0)
    for steps in range(1, 20_000):
        _, _, terminated, truncated, info = whole.step({"motor": int(rng.integers(4)), "sensory": 0})
        if terminated or truncated:
            break
    assert terminated and info["lives"] == 0 and steps > 50


def test_a_bags_crops_must_follow_the_views_options_and_a_short_sensory_action_is_named_by_its_stamp(tmp_path):
    grid = FoveaGrid(84, 50, "absolute")
    fit = Fit((84, 84), 1, channels=1, motor_actions=18, view=grid)

    def episode(*sensory):   # step info's [option, row, col, 0, 0] per observation, the first an episode start
        return [Observation(stamp=1000 * (i + 1), episode=0, step=i, rgb=np.zeros((84, 84, 1), np.uint8), depth=None,
                            pose=None, reward=0.0, terminated=False, truncated=False, success=False,
                            motor=np.array([2.0]) if i else np.zeros(0), sensory=np.array(s, np.float64))
                for i, s in enumerate(sensory)]

    start, cell_5, cell_12 = [-1, 17, 17, 0, 0], [5, *grid.positions[5], 0, 0], [12, *grid.positions[12], 0, 0]
    check_fit(Episodes(tmp_path, [episode(start, cell_5, cell_12)]), fit)   # each crop where its option puts it
    with pytest.raises(BagError, match=r"stamp 3000 ns option 12 took the crop to \[0, 0\], where the agent's view "
                                       r"\(absolute, fovea 50 of 84, 4x4 cells\) puts it at \[34, 0\]"):
        check_fit(Episodes(tmp_path, [episode(start, cell_5, [12, 0, 0, 0, 0])]), fit)
    grid_moves = FoveaGrid(84, 50, "relative", moves="grid")   # named by its moves (move_pixels is not used there)
    assert grid_moves.describe() == "relative, fovea 50 of 84, 4x4 cells, stay or a move to one of the 4 neighbouring cells"
    assert FoveaGrid(84, 30, "relative").describe() == "relative, fovea 30 of 84, 4x4 cells, stay or 8 compass moves of 10 px"
    for short, stamp in ((2, 3000), (0, 1000)):   # the short one named, also where it is the previous step's
        sensory = [start, cell_5, cell_12]
        sensory[short] = [sensory[short][0]]
        with pytest.raises(BagError, match=f"bag {tmp_path}: the sensory action at stamp {stamp} ns has 1 values"):
            check_fit(Episodes(tmp_path, [episode(*sensory)]), fit)

"""The 2D active view: crop geometry, the Atari env, the baselines' views, and SUGARL-DQN (no ROS)."""
from __future__ import annotations

import csv
import json
import math

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from sim_bridge.atari_env import ActiveAtariEnv, AtariConfig
from sugarl_ros.core.agents.drq import CheckpointError, SugarlAgent
from sugarl_ros.core.agents.dqn import SugarlDqnAgent, epsilon, load_dqn
from sugarl_ros.core.bags import BagError
from sugarl_ros.core.config import AgentConfig, DqnConfig
from sugarl_ros.core.scripted import scripted_options
from sugarl_ros.core.fovea import (MOVE_NAMES, MOVES, FoveaGrid, option_histogram, option_to_twist,
                                   twist_to_option)
from sugarl_ros.core.ingest import Episodes, Fit, Observation, check_fit
from sugarl_ros.core.pvm import fuse
from sugarl_ros.core.replay import fold_of
from hardware import needs_bf16
from toy_runs import TOYS, pooled
from toy_tasks import FovealMotion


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
    with pytest.raises(ValueError, match="fovea size must be within 1..84"):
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
    with pytest.raises(BagError, match=r"stamp 3000 ns option 12 took the crop to \[0, 0\]"):
        check_fit(Episodes(tmp_path, [episode(start, cell_5, [12, 0, 0, 0, 0])]), fit)
    for short, stamp in ((2, 3000), (0, 1000)):   # the short one named, also where it is the previous step's
        sensory = [start, cell_5, cell_12]
        sensory[short] = [sensory[short][0]]
        with pytest.raises(BagError, match=f"bag {tmp_path}: the sensory action at stamp {stamp} ns has 1 values"):
            check_fit(Episodes(tmp_path, [episode(*sensory)]), fit)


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


# --- SUGARL-DQN -------------------------------------------------------------------------------------------
def keys_of_each_fold() -> tuple[str, str]:
    names = [f"ep{i}" for i in range(20)]
    return next(k for k in names if fold_of(k) == 0), next(k for k in names if fold_of(k) == 1)


def filled_replay(agent: SugarlDqnAgent, seed: int = 0):
    """Two episodes of random canvases, one per fold: the first ends in a true terminal, the second at a
    time limit."""
    rng = np.random.default_rng(seed)
    replay = agent.replay(seed)
    for key, terminal in zip(keys_of_each_fold(), (True, False)):
        replay.add_first(rng.integers(0, 256, (36, 36, 1), dtype=np.uint8), key=key)
        for t in range(6):
            last = t == 5
            replay.add_step(np.array([rng.integers(3)], np.float32), np.array([rng.integers(4)], np.float32),
                            float(rng.normal()), rng.integers(0, 256, (36, 36, 1), dtype=np.uint8),
                            terminated=last and terminal, truncated=last and not terminal)
    return replay


def small_agent(**cfg) -> SugarlDqnAgent:
    defaults = dict(learning_starts=0, frame_stack=2, beta=0.5, gamma=0.9, replay_size=100)
    return SugarlDqnAgent(3, FoveaGrid(36, 18, "absolute", cells=2), 1, DqnConfig(**{**defaults, **cfg}), "toy", seed=0)


def test_the_target_is_r_env_plus_beta_held_out_r_sugarl_plus_gamma_max_q_motor_plus_max_q_sensory():
    agent = small_agent()
    replay = filled_replay(agent)
    batch = replay.gather(replay.valid_indices())
    assert set(batch.fold.tolist()) == {0, 1}
    frames = torch.from_numpy(batch.obs)
    later = torch.from_numpy(batch.next_obs)
    obs, next_obs = fuse(frames, "stack").float() / 255, fuse(later, "stack").float() / 255
    motor = torch.as_tensor(batch.motor[:, 0]).long()
    with torch.no_grad():   # by hand, before the update moves anything: each sample scored by the other fold's model
        p = torch.stack([F.softmax(agent.inverse[1 - f](obs[i:i + 1], next_obs[i:i + 1]), dim=1)[0, motor[i]]
                         for i, f in enumerate(batch.fold)])
        r_by_hand = -(1 - p)
        q_motor, q_sensory = agent.q_target(next_obs)
        future = q_motor.max(1).values + q_sensory.max(1).values
        boot = torch.as_tensor(batch.bootstrap).float()
        reward = torch.sign(torch.as_tensor(batch.rewards[:, 0]))   # DQN's clip
        target_by_hand = reward + 0.5 * r_by_hand + 0.9 * boot * future
    # the terminal step does not bootstrap, the time limit does (and every other step does)
    last_of = {int(batch.fold[i]): bool(batch.bootstrap[i]) for i in range(len(batch))
               if batch.next_step_index[i] == 6}
    assert last_of == {fold_of(keys_of_each_fold()[0]): False, fold_of(keys_of_each_fold()[1]): True}
    assert batch.bootstrap.sum() == len(batch) - 1
    x, nx, m, _ = agent.inputs(batch)
    r, metrics = agent.update_inverse(batch, x, nx, m)
    assert torch.allclose(r, r_by_hand, atol=1e-6)
    assert metrics["inverse_heldout_error"] == pytest.approx(float(1 - p.mean()), abs=1e-6)
    assert torch.allclose(agent.target(batch, r, nx), target_by_hand, atol=1e-5)
    # information: max(0, p - the blind guess's frequency of the action), from the same held-out models
    informed = small_agent(sugarl_reward="information")
    informed.action_freq = torch.tensor([0.6, 0.3, 0.1])   # the blind guess's frequencies, before this batch moves them
    freq = informed.action_freq[motor].clone()
    r_info, _ = informed.update_inverse(batch, x, nx, m)
    assert torch.allclose(r_info, (p - freq).clamp(min=0), atol=1e-6) and (r_info >= 0).all() and (r_info > 0).any()
    # the loss fits Q^o(a^o) + Q^s(a^s) to it
    sensory = torch.as_tensor(batch.sensory[:, 0]).long()
    qo, qs = agent.q(x)
    assert torch.allclose(agent.q_values(x, m, sensory), qo.gather(1, m[:, None])[:, 0] + qs.gather(1, sensory[:, None])[:, 0])

    # a step that took no sensory option (STAY) fits Q^o alone
    stay = sensory.clone()
    stay[0] = -1
    assert torch.allclose(agent.q_values(x, m, stay)[:1], qo.gather(1, m[:1, None])[:, 0])
    # a scripted view: DQN on the env reward, Q^o alone
    scripted = small_agent(sensory_policy="raster")
    with torch.no_grad():
        expected = reward + 0.9 * boot * scripted.q_target(next_obs)[0].max(1).values
    assert torch.allclose(scripted.target(batch, torch.ones(len(batch)), nx), expected, atol=1e-5)
    # single policy: one head over the (motor, sensory) pairs
    single = small_agent(single_policy=True)
    with torch.no_grad():
        joint = single.q_target(next_obs)[0]
    assert joint.shape == (len(batch), 12)
    expected = reward + 0.9 * boot * joint.max(1).values
    assert torch.allclose(single.target(batch, torch.ones(len(batch)), nx), expected, atol=1e-5)
    qj = single.q(x)[0]
    assert torch.allclose(single.q_values(x, m, sensory), qj.gather(1, (m * 4 + sensory)[:, None])[:, 0])


def test_epsilon_greedy_per_head_follows_the_papers_schedule_and_a_checkpoint_resumes_exactly(tmp_path):
    cfg = DqnConfig()
    assert (epsilon(0, cfg), epsilon(50_000, cfg), epsilon(100_000, cfg), epsilon(400_000, cfg)) == \
        pytest.approx((1.0, 0.505, 0.01, 0.01))
    agent = small_agent(eps_start=0.5, eps_end=0.5)
    replay = filled_replay(agent)
    for _ in range(3):
        agent.update(replay.sample())
    obs = np.random.default_rng(1).integers(0, 256, (2, 36, 36), dtype=np.uint8)
    greedy = agent.act(obs, explore=False)
    explored = np.array([agent.act(obs) for _ in range(600)]) != np.array(greedy)
    # each head its own coin: exactly one head off its greedy choice in 1/3 x 5/8 + 2/3 x 3/8 = 11/24 of the
    # steps (3 motor actions, 4 sensory options, epsilon 0.5); with one coin for both only in 5/24
    assert 0.38 < (explored.sum(axis=1) == 1).mean() < 0.54, (explored.sum(axis=1) == 1).mean()
    agent.save(tmp_path / "dqn.pt")
    again = load_dqn(tmp_path / "dqn.pt")
    assert (again.step, again.updates) == (agent.step, agent.updates) == (600, 3)
    assert [again.act(obs) for _ in range(30)] == [agent.act(obs) for _ in range(30)]   # weights and exploration RNG
    batch = replay.sample()
    assert again.update(batch) == pytest.approx(agent.update(batch))
    (tmp_path / "half.pt").write_bytes((tmp_path / "dqn.pt").read_bytes()[:5000])
    with pytest.raises(CheckpointError, match="half.pt is damaged"):
        load_dqn(tmp_path / "half.pt")
    SugarlAgent(7, 36, AgentConfig(hidden_dim=32, feature_dim=16)).save(tmp_path / "drq.pt")
    with pytest.raises(CheckpointError, match=r"drq.pt is not a sugarl_ros.core.agents.dqn/1 checkpoint"):
        load_dqn(tmp_path / "drq.pt")


@pytest.mark.slow
@pytest.mark.parametrize("bf16", [False, pytest.param(True, marks=needs_bf16)], ids=["fp32", "bf16 convs"])
def test_sugarl_dqn_learns_to_look_where_the_motor_action_shows_from_r_sugarl_alone(bf16):
    """FovealMotion: env reward 0, only cell 3 shows what the motor did. SUGARL-DQN's greedy sensory head
    looks there in 1,000 steps, and the view it learned tells the held-out model the action; without
    r_sugarl the head is arbitrary (0.05, one seed), with r_sugarl's sign flipped or Q^s left out of the
    fitted value it never looks there (0.0). Learning is the same in both precision modes."""
    precision = {"bf16": bf16, "bf16_scope": "convs"} if bf16 else {"bf16": False}
    mean, runs = pooled("dqn_look", precision)
    print(f"dqn toy per seed: {runs}")
    # measured (fp32) per seed 0..7, share of greedy steps at cell 3: DQN_LOOK_SEEDS; held-out error / blind 0.49 0.45 0.44 0.40 0.51 ...
    assert mean > TOYS["dqn_look"].margin, runs
    assert np.mean([r["heldout_over_blind"] for r in runs]) < 0.7, runs


@pytest.mark.slow
def test_the_information_reward_plays_on_where_quitting_ends_the_episode_and_still_learns_to_look():
    """FovealMotion with a quit action (motor action 2 ends the episode, as a lost life ends one in Atari;
    env reward 0). The information reward max(0, p - f(a)) is never negative: the greedy agent plays the
    whole episode and still looks at the cell that shows the motor action. (The paper's -(1 - p) is never
    positive, so a shorter episode collects less of it; whether the greedy agent learns to quit depends on
    the seed: mean game lengths 15.4, 7.6, 20.7, 25.0 of 25 on seeds 0..3, so it is measured by
    bench/toys.py, not asserted.)"""
    _, runs = pooled("quit", {"bf16": False})
    print(f"quit toy, information reward, per seed: {runs}")
    # measured per seed 0..3: length 25.0 and look 1.0 on every one
    assert np.mean([r["length"] for r in runs]) >= TOYS["quit"].margin * FovealMotion.horizon, runs
    assert np.mean([r["look"] for r in runs]) >= 0.9, runs


def test_sugarl_atari_trains_evaluates_and_summarises_each_method_with_its_views(tmp_path, capsys):
    """The CLI end to end on Boxing, a few hundred steps per method: the files a user reads, the baselines'
    views as evaluated (raster: every cell alike; static: one place) and the IQM as normalised by hand."""
    from sim_bridge.backends import atari_runs as atari

    out = tmp_path / "atari"
    for method in ("sugarl", "raster", "static_upper_left"):
        assert atari.main(["train", "--game", "boxing", "--method", method, "--steps", "300", "--eval-episodes", "1",
                           "--out", str(out), "--quiet"]) == 0
    runs = {m: out / "boxing" / "fovea50" / m / "seed_0" for m in ("sugarl", "raster", "static_upper_left")}
    for method, path in runs.items():
        assert {"config.json", "episodes.csv", "updates.csv", "agent.pt", "eval.json", "seen.npy"} <= {p.name for p in path.iterdir()}
    config = json.loads((runs["sugarl"] / "config.json").read_text())
    assert config["agent"]["learning_starts"] == 24 and config["agent"]["eps_steps"] == 30 and config["beta"] == pytest.approx(0.08)
    updates = (runs["sugarl"] / "updates.csv").read_text().splitlines()
    assert "inverse_heldout_error" in updates[0] and "td_loss" in updates[0]
    evals = {m: json.loads((p / "eval.json").read_text()) for m, p in runs.items()}
    assert evals["sugarl"]["lengths"][0] > 1000   # a whole game of Boxing (2 minutes of play)
    raster = evals["raster"]
    assert max(raster["option_frequencies"]) - min(raster["option_frequencies"]) <= 1 / raster["lengths"][0] + 1e-9
    static = evals["static_upper_left"]
    assert static["option_kl_from_uniform"] == pytest.approx(math.log(9))   # always "stay"
    seen = np.load(runs["static_upper_left"] / "seen.npy")
    assert seen[:50, :50].min() == seen.max() == static["lengths"][0] + 1 and seen[50:].sum() == seen[:, 50:].sum() == 0
    capsys.readouterr()
    table = atari.summary(out)
    row = table["fovea50"]["raster"]
    assert row["human_normalised_iqm"] == pytest.approx((raster["mean_return"] - 0.1) / 12.0)
    assert "| raster |" in (out / "summary.md").read_text()
    assert (out / "boxing" / "fovea50" / "gaze.png").stat().st_size > 10_000
    # docs/results.md's section (d) is generated from the same files
    from sugarl_ros.tools.results import atari_section

    (tmp_path / "results").mkdir()
    lines: list[str] = []
    atari_section(lines, tmp_path / "results", tmp_path / "docs" / "results.md")
    text = "\n".join(lines)
    assert f"| raster | {raster['mean_return']:.1f} ({raster['mean_return']:.1f}) |" in text
    assert "300 agent steps a run (the paper: 1,000,000), learning from step 24" in text
    assert "Best human-normalised IQM" in text and "With 1 seed a method" in text
    assert next(line for line in lines if line.startswith("| raster |")).endswith("| - |"), "no game ended in 300 steps"
    # the training episode length column: each seed's episodes in its last 20% of steps, then over the seeds
    from sugarl_ros.tools.results import episode_length

    for seed, rows in ((0, [(10, 10), (50, 40), (90, 40), (100, 10)]), (1, [(100, 100), (240, 40), (250, 10)])):
        (tmp_path / "lengths" / f"seed_{seed}").mkdir(parents=True)
        with (tmp_path / "lengths" / f"seed_{seed}" / "episodes.csv").open("w", newline="") as f:
            csv.writer(f).writerows([("step", "return", "length")] + [(step, 0.0, n) for step, n in rows])
    assert episode_length(tmp_path / "lengths") == f"{np.mean([(40 + 10) / 2, (40 + 10) / 2]):.1f}"
    assert (tmp_path / "docs" / "results" / "atari" / "boxing_fovea50_gaze.png").exists()
    # --resume continues the checkpoint (a kill loses at most --checkpoint-every steps); a rerun is a fresh run
    run = ["train", "--game", "boxing", "--method", "sugarl", "--eval-episodes", "1", "--out", str(out), "--quiet"]
    assert atari.main(run + ["--steps", "400", "--resume"]) == 0
    assert load_dqn(runs["sugarl"] / "agent.pt").step == 400
    assert json.loads((runs["sugarl"] / "config.json").read_text()) == config   # the run's own schedule
    rows = (runs["sugarl"] / "updates.csv").read_text().splitlines()
    assert rows[0] == updates[0] and [int(r.split(",")[0]) for r in rows[1:]] == [300, 400]   # logged on, once each
    assert atari.main(run + ["--steps", "100"]) == 0
    assert (out / "boxing" / "fovea50" / "sugarl" / "seed_0.1" / "agent.pt").exists()   # the previous run, set aside
    assert [d.name for d in atari.seed_dirs(out / "boxing" / "fovea50" / "sugarl")] == ["seed_0"], "and not a run of its own"
    assert load_dqn(runs["sugarl"] / "agent.pt").step == 100
    assert atari.main(["train", "--game", "boxen", "--steps", "10", "--out", str(out)]) == 2
    assert "unknown Atari game 'boxen'" in capsys.readouterr().err


def test_q_starts_and_the_target_is_copied_on_the_schedules_steps_also_when_a_trainer_runs_a_bags_updates_at_once():
    """A trainer ingests a bag and runs its updates with `step` at the bag's end: Q must still start at
    learning_starts and the target be copied every target_update steps of the schedule (one update per
    update_every steps from batch_size on), not once per bag."""
    cfg = DqnConfig(batch_size=8, update_every=4, learning_starts=100, target_update=40, bf16=False)
    agent = SugarlDqnAgent(3, FoveaGrid(84, 50), 1, cfg, "boxing", "cpu", seed=0)
    replay = agent.replay(seed=0)
    rng = np.random.default_rng(0)
    replay.add_first(rng.integers(0, 256, (84, 84, 1), dtype=np.uint8))
    for _ in range(400):
        replay.add_step(np.array([rng.integers(3)], np.float32), np.array([rng.integers(16)], np.float32), 1.0,
                        rng.integers(0, 256, (84, 84, 1), dtype=np.uint8), False, False)
    agent.step = 400                       # the whole bag ingested at once
    assert agent.updates_due() == (400 - 8) // 4
    copies = []
    agent.q_target.load_state_dict = lambda state, _load=agent.q_target.load_state_dict: copies.append(agent.updates) or \
        _load(state)
    while agent.updates_due():
        agent.update(replay.sample())
    # update k (1-based) falls due at step 8 + 4k: Q from 8 + 4k >= 100 (k >= 23), a copy at each multiple of 40
    assert agent.q_updates == 98 - 22
    assert copies == [k for k in range(1, 99) if (8 + 4 * k) // 40 > (8 + 4 * (k - 1)) // 40]
    assert len(copies) == (8 + 4 * 98) // 40


def test_a_single_policy_checkpoint_is_evaluated_with_its_own_view_only(tmp_path, capsys):
    """Its one head picks the view with the action: the scripted views have no motor policy to pair with."""
    from sim_bridge.backends import atari_runs as atari

    agent = SugarlDqnAgent(18, AtariConfig().grid, 1, DqnConfig(single_policy=True, bf16=False), "boxing", seed=0)
    agent.save(tmp_path / "agent.pt")
    report = atari.evaluate_checkpoints([tmp_path / "agent.pt"], tmp_path / "eval", episodes=1)
    assert report["views"] == ["learned"] and list(report["results"]) == ["learned"]
    assert "single-policy checkpoint: only its own view" in capsys.readouterr().out
    assert (tmp_path / "eval" / "metrics.json").exists() and (tmp_path / "eval" / "gaze.png").exists()

"""The active-vision DMC env (sim_bridge/dmc_env.py): gymnasium's checks, what an observation shows (the last
3 rendered frames cut at the newest crop position), the reference's thresholded crop moves, the 1,000-control-step
episode, bad actions named, and the paper's six tasks with their beta."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from sim_bridge.dmc_env import ActiveDmcEnv, sensory_move
from sugarl_ros.core.backends.dmc import BETA, TASKS, DmcConfig
from sugarl_ros.core.fovea import MOVE_NAMES, MOVES

STAY = np.zeros(2, np.float32)


@pytest.fixture(scope="module")
def env():
    env = ActiveDmcEnv(DmcConfig(fovea=30), seed=0)
    yield env
    env.close()


def test_gymnasiums_env_checker_passes(env):
    check_env(env, skip_render_check=True)


def test_an_observation_is_the_last_3_rendered_frames_cut_at_the_newest_crop_position(env):
    obs, _ = env.reset(seed=3)
    frames = [np.zeros((84, 84, 3), np.uint8), np.zeros((84, 84, 3), np.uint8), env.render()]   # zeros before the first
    assert np.array_equal(obs["fovea"], np.concatenate(frames, axis=2)[:30, :30]) and obs["position"].tolist() == [0, 0]
    motor = env.action_space["motor"].sample()
    for sensory in ([-1.0, -1.0], [-1.0, 0.0]):   # down-right, then right: (84 - 30) // 4 = 13 px a move
        obs, *_ = env.step({"motor": motor, "sensory": np.array(sensory, np.float32)})
        frames = frames[1:] + [env.render()]
    assert obs["position"].tolist() == [13, 26]
    r, c = obs["position"]
    assert np.array_equal(obs["fovea"], np.concatenate(frames, axis=2)[r:r + 30, c:c + 30])
    assert np.array_equal(env.canvas(obs)[r:r + 30, c:c + 30], obs["fovea"]) and env.canvas(obs)[:r].max() == 0


@pytest.mark.parametrize("sensory, move", [((0.5, -0.5), "stay"), ((0.51, 0.0), "left"), ((0.0, 0.51), "up"),
                                           ((-0.6, 0.9), "up-right"), ((-1.0, -1.0), "down-right")])
def test_the_sensory_output_is_thresholded_at_half_per_axis_into_stay_or_a_compass_move(sensory, move):
    assert MOVE_NAMES[sensory_move(sensory)] == move


def test_step_info_reports_the_move_applied_and_the_crop_stops_at_the_frame_edge(env):
    env.reset(seed=0)
    motor = np.zeros(env.action_space["motor"].shape, np.float32)
    _, _, _, _, info = env.step({"motor": motor, "sensory": np.array([0.9, 0.2], np.float32)})   # left, at column 0
    assert info["move_name"] == "left" and info["position"].tolist() == [0, 0]
    positions = [env.step({"motor": motor, "sensory": np.array([0.0, -0.8], np.float32)})[4]["position"][0] for _ in range(6)]
    assert positions == [13, 26, 39, 52, 54, 54] and MOVES[info["move"]].tolist() == [0, -1]


def test_an_episode_is_1000_control_steps_then_truncated_500_agent_steps_at_the_default_repeat():
    assert DmcConfig().action_repeat == 2
    env = ActiveDmcEnv(DmcConfig(action_repeat=5), seed=0)   # 200 renders, not 500 (each ~25 ms without a GPU)
    env.reset(seed=0)
    steps, rewards = 0, []
    while True:
        _, reward, terminated, truncated, info = env.step({"motor": env.action_space["motor"].sample(), "sensory": STAY})
        steps += 1
        rewards.append(reward)
        if terminated or truncated:
            break
    assert (steps, info["control_steps"], terminated, truncated) == (200, 1000, False, True)
    assert 0.0 <= min(rewards) and max(rewards) <= 5.0 and max(rewards) > 0   # five control steps of rewards in [0, 1]
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"motor": env.action_space["motor"].sample(), "sensory": STAY})
    env.close()


def test_bad_actions_and_configs_are_named(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="motor action must be 1 finite values"):
        env.step({"motor": np.array([np.nan], np.float32), "sensory": STAY})
    with pytest.raises(ValueError, match="motor action must be 1"):
        env.step({"motor": np.zeros(3, np.float32), "sensory": STAY})
    with pytest.raises(ValueError, match="finite"):
        env.step({"motor": np.zeros(1, np.float32), "sensory": np.array([np.inf, 0.0])})
    with pytest.raises(ValueError, match="2 values"):
        env.step({"motor": np.zeros(1, np.float32), "sensory": np.zeros(3)})
    with pytest.raises(ValueError, match="'domain-task'"):
        DmcConfig(task="cartpole")
    with pytest.raises(ValueError, match="not in dm_control's suite"):
        ActiveDmcEnv(DmcConfig(task="cartpole-fly"))
    with pytest.raises(ValueError, match="fovea size"):
        DmcConfig(fovea=90)


def test_the_papers_six_tasks_load_render_and_step_with_the_reference_codes_beta():
    assert set(BETA) == set(TASKS) and BETA["cartpole-swingup"] == pytest.approx(0.76) and BETA["dog-fetch"] == pytest.approx(0.009)
    for task in TASKS:
        env = ActiveDmcEnv(DmcConfig(task=task, fovea=20), seed=0)
        try:
            obs, _ = env.reset(seed=0)
            obs, reward, *_ = env.step({"motor": env.action_space["motor"].sample(), "sensory": STAY})
            assert obs["fovea"].shape == (20, 20, 9) and np.isfinite(reward) and env.config.beta == BETA[task], task
            assert env.render().std() > 0, f"{task}: a blank render"
        finally:
            env.close()


def test_sugarl_drq_learns_on_the_dmc_envs_9_channel_canvases_and_its_checkpoint_keeps_their_depth(tmp_path):
    """SUGARL-DrQ through its family on what the DMC env shows (3 RGB frames a canvas: 9 channels, 2 continuous
    sensory values): it acts, stores, updates every part (critic, actor, inverse models) and round-trips."""
    import torch

    from sugarl_ros.core.agents import family
    from sugarl_ros.core.config import AgentConfig
    from sugarl_ros.core.pvm import PVMBuffer
    from sugarl_ros.core.spaces import Box, Spaces

    env = ActiveDmcEnv(DmcConfig(frame_size=32, fovea=16), seed=0)
    drq = family("drq")
    cfg = AgentConfig(hidden_dim=32, feature_dim=16, batch_size=8, replay_size=200, learning_starts=10, n_step=2,
                      frame_stack=2, inverse_stabilise=False, bf16=False)
    spaces = Spaces("robosuite", Box(1), Box(2), env.config.image_channels, 32, "cartpole-swingup", 2)
    drq.check(cfg, spaces)
    agent = drq.build(cfg, spaces, "cpu", seed=0)
    replay = drq.replay(agent, seed=0)
    pvm = PVMBuffer(cfg.frame_stack, cfg.pvm_mode)
    obs, _ = env.reset(seed=0)
    pvm.add(0, env.canvas(obs), None, np.eye(4))
    replay.add_first(env.canvas(obs))
    before = {k: v.clone() for k, v in agent.inverse.state_dict().items()}
    metrics = []
    for _ in range(30):
        observation = pvm.observation()
        assert observation.shape[0] == 9 * cfg.frame_stack
        motor, sensory = agent.act(observation)
        obs, reward, terminated, truncated, _ = env.step({"motor": motor, "sensory": sensory})
        replay.add_step(motor, sensory, reward, env.canvas(obs), terminated, truncated)
        pvm.add(0, env.canvas(obs), None, np.eye(4))
        if agent.updates_due() and len(replay) > cfg.batch_size:
            metrics.append(agent.update(replay.sample()))
    env.close()
    assert metrics and all(np.isfinite(m["critic_loss"]) and np.isfinite(m["inverse_loss"]) for m in metrics)
    assert any(not torch.equal(before[k], v) for k, v in agent.inverse.state_dict().items()), "the inverse models learned"
    agent.save(tmp_path / "agent.pt")
    again = drq.load(tmp_path / "agent.pt", "cpu")
    assert again.channels == 9 and drq.spaces_of(again).channels == 9
    with torch.no_grad():
        x = torch.as_tensor(pvm.observation())[None]
        assert torch.equal(again.actor(again.encoder(x))[1], agent.actor(agent.encoder(x))[1])


def test_the_loop_without_ros_plays_and_trains_sugarl_drq_on_dmc_episodes_recording_the_moves_applied():
    """`core.agents.loop.run` (SUGARL-DQN's loop, now every family's) on the DMC env: 20-step episodes
    (40 control steps), SUGARL-DrQ learning from its replay, each record's options the moves applied."""
    from sugarl_ros.core.agents import family
    from sugarl_ros.core.agents.loop import run
    from sugarl_ros.core.config import AgentConfig
    from sugarl_ros.core.spaces import Box, Spaces

    env = ActiveDmcEnv(DmcConfig(frame_size=32, fovea=16, episode_control_steps=40), seed=0)
    cfg = AgentConfig(hidden_dim=32, feature_dim=16, batch_size=8, replay_size=200, learning_starts=15, n_step=2,
                      frame_stack=2, inverse_stabilise=False, bf16=False)
    drq = family("drq")
    agent = drq.build(cfg, Spaces("robosuite", Box(1), Box(2), env.config.image_channels, 32, "cartpole-swingup", 2),
                      "cpu", seed=0)
    updates = []
    episodes = run(env, agent, 50, drq.replay(agent, seed=0), on_update=updates.append)
    env.close()
    assert [e["steps"] for e in episodes] == [20, 20] and agent.step == 50
    assert len(updates) == agent.updates == (50 - 15) // cfg.update_every + 1
    moves = {m for e in episodes for m in e["options"]}
    assert moves <= set(range(9)) and len(moves) > 1, "the uniform warm-up's sensory actions make several moves"
    assert all(e["seen"].sum() == 16 * 16 * (e["steps"] + 1) for e in episodes)

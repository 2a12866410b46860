"""SUGARL-DQN through the graph: `sugarl-launch configs/atari_boxing.yaml` collects Boxing through a
foveal crop, the trainer learns SUGARL-DQN from its bags and every policy hot-reloads the Q network;
the policy and the trainer refuse what does not belong to their game and view, by name."""
from __future__ import annotations

import dataclasses
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from launch_run import REPO, Launch, group_bags, read_bag
from sugarl_ros.core.agents.dqn import CheckpointError, SugarlDqnAgent, load_acting_weights, load_dqn
from sugarl_ros.core.backends import backend
from sugarl_ros.core.backends.atari import AtariConfig, game_actions
from sugarl_ros.core.config import AgentConfig, DqnConfig, SacConfig
from sugarl_ros.core.fovea import MOVE_NAMES, twist_to_option
from sugarl_ros.core.ingest import read_episodes
from conftest import BOXING_UPDATES
from factories import TINY, copy_bag, policy_config, trainer_config
from sugarl_ros.core.bags import DESCRIPTION
from sugarl_ros.core.policy import PolicyCore
from sugarl_ros.core.trainer import TrainerCore
from sugarl_ros.ros import ros_io
from sugarl_ros.tools import bag as bag_tool

CONFIG = REPO / "configs" / "atari_boxing.yaml"
UPDATES = BOXING_UPDATES   # the session's boxing_run (conftest.py): configs/atari_boxing.yaml, short


def dqn_trainer_config(run_dir: Path, **atari):
    return trainer_config(agent_family="dqn", dqn=DqnConfig(learning_starts=100), atari=AtariConfig(**atari),
                          bag_dirs=(str(run_dir / "bags" / "*"),), checkpoint_dir=str(run_dir / "checkpoints"))


def test_atari_boxing_yaml_plays_through_the_crop_trains_sugarl_dqn_and_hot_reloads_its_q_network(boxing_run):
    log = (boxing_run / "launch.log").read_text()
    assert log.count("loaded checkpoint") >= 2, "the policy did not hot-reload the trainer's Q network"
    assert "SUGARL-DQN on atari" in log and "required: stopping the launch" in log
    state = json.loads((boxing_run / "checkpoints" / "trainer_state.json").read_text())
    assert state["updates"] == UPDATES and state["bags"] and all(reason == "" for reason in state["bags"].values())
    # alternating on the paper's schedule (one update per 4 steps once a batch is stored): the policy collected
    # no further than that, plus the games it played before the trainer had ingested its first bag (the trainer
    # owes nothing until a game ends and its bag is read: a few games, more on a slow machine) and the one it
    # was in. A policy running free would collect thousands of steps in this run's time.
    assert 32 + 4 * UPDATES <= state["transitions"] <= 32 + 4 * UPDATES + 6 * 100, state["transitions"]

    grid, actions = AtariConfig().grid, game_actions("boxing")
    bags = group_bags(boxing_run)
    options, indices = [], []
    for path in bags:
        bag = read_bag(path)
        assert "camera/depth" not in bag and "camera/camera_info" not in bag
        infos = [m for _, _, m in bag["sim/step_info"]]
        poses = {s: m.pose.position for _, s, m in bag["camera/pose"]}
        for (_, stamp, info) in bag["sim/step_info"]:
            if info.step == 0:
                continue
            option, row, col = (int(v) for v in info.sensory_action[:3])
            options.append(option)
            indices.append(info.motor_action[0])
            # the cell the policy sent on camera/cell placed this observation's crop
            assert option != -1, f"step {info.step} of episode {info.episode_id} took no cell: the policy sent none"
            assert [row, col] == grid.positions[option].tolist()
            assert (poses[stamp].y, poses[stamp].x) == (row, col)
        image = bag["camera/image_raw"][0][2]
        assert image.encoding == "mono8" and (image.height, image.width) == (84, 84)
        assert [i.step for i in infos] == list(range(len(infos)))
    indices = np.array(indices)
    assert np.all(indices == np.round(indices)) and indices.min() >= 0 and indices.max() < actions
    # epsilon ~1 over this run: every head explores, each option and action taken
    assert set(options) == set(range(grid.options)) and len(set(indices.tolist())) == actions

    # what the trainer learned from: every bag's option and game action in the replay, and its metrics
    core = TrainerCore(dqn_trainer_config(boxing_run))
    assert core.agent.updates == UPDATES, "the trainer resumes from the run's checkpoint"
    core.scan()
    assert len(core.replay) == len(options) + len(bags)   # one episode a bag: its first frame, then a frame a step
    stored = core.replay.has_action[: len(core.replay)]
    assert sorted(core.replay.sensory[: len(core.replay)][stored, 0].tolist()) == sorted(options)
    assert sorted(core.replay.motor[: len(core.replay)][stored, 0].tolist()) == sorted(indices.tolist())
    rows = (boxing_run / "checkpoints" / "metrics" / "updates.csv").read_text().splitlines()
    header = rows[0].split(",")
    last = dict(zip(header, rows[-1].split(",")))
    assert float(last["td_loss"]) >= 0 and 0 < float(last["inverse_heldout_error"]) < 1, last
    assert (boxing_run / "checkpoints" / "metrics" / "learning_curves.png").exists()
    core.close()


def test_sugarl_sac_learns_from_the_same_bags_and_its_policy_loads_the_trainers_actor(boxing_run, tmp_path):
    """agent_family sac: the trainer learns SUGARL-SAC from the bags the launched graph recorded (the
    bridge, recorder and bags are the same for every Atari family), writes its metrics and acting weights,
    and a policy of the same family loads the actor and acts with it."""
    sac = SacConfig(learning_starts=100, batch_size=16, bf16=False)
    trainer = TrainerCore(trainer_config(agent_family="sac", sac=sac, bag_dirs=(str(boxing_run / "bags" / "*"),),
                                         checkpoint_dir=str(tmp_path / "ckpt"), max_updates=40))
    assert trainer.scan() > 100 and not any(trainer.seen.values()), trainer.seen
    trainer.train(budget_s=120)
    assert trainer.agent.updates == 40 and trainer.agent.q_updates > 0 and trainer.save() is not None
    rows = (tmp_path / "ckpt" / "metrics" / "updates.csv").read_text().splitlines()
    last = dict(zip(rows[0].split(","), rows[-1].split(",")))
    assert float(last["q_loss"]) >= 0 and 0 < float(last["entropy_sensory"]) <= np.log(16) + 1e-4, last
    assert float(last["alpha_motor"]) == pytest.approx(0.2) and 0 < float(last["inverse_heldout_error"]) < 1, last
    trainer.close()
    policy = PolicyCore(policy_config(agent_family="sac", sac=sac, mode="eval", checkpoint=str(tmp_path / "ckpt" / "acting.pt")))
    motor, sensory, log = policy.act(1, np.zeros((4, 84, 84), np.uint8), 0)
    assert any("loaded checkpoint" in line for line in log), log
    assert all(torch.equal(a, b) for a, b in zip(policy.agent.actor.state_dict().values(),
                                                 trainer.agent.actor.state_dict().values()))
    assert 0 <= motor[0] < game_actions("boxing") and 0 <= sensory[0] < 16
    # sugarl-eval's Atari evaluation reads the family from the checkpoint and plays it with its own sensory head
    from sim_bridge.backends.atari_runs import evaluate_checkpoints

    report = evaluate_checkpoints([tmp_path / "ckpt" / "agent.pt"], tmp_path / "eval", episodes=1, views=("learned",))
    row = report["results"]["learned"]
    assert report["updates"] == 40 and len(row["returns"][0]) == 1 and sum(row["option_frequencies"]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="of agent family dqn, .* of sac: evaluate them apart"):   # one IQM, one family
        evaluate_checkpoints([tmp_path / "ckpt" / "agent.pt", boxing_run / "checkpoints" / "agent.pt"], tmp_path / "mixed")


def test_the_policys_hot_reload_takes_the_trainers_q_network_and_refuses_another_games_or_views(boxing_run, tmp_path):
    acting = boxing_run / "checkpoints" / "acting.pt"
    trained = load_dqn(boxing_run / "checkpoints" / "agent.pt")
    policy = PolicyCore(policy_config(agent_family="dqn", dqn=DqnConfig(learning_starts=100), mode="eval",
                                     checkpoint=str(acting)))
    obs = np.zeros((4, 84, 84), np.uint8)
    obs[:, 10:60, 20:70] = 120
    motor, sensory, log = policy.act(1, obs, 0)
    assert any("loaded checkpoint" in line for line in log)
    for mine, theirs in zip(policy.agent.q.state_dict().values(), trained.q.state_dict().values()):
        assert torch.equal(mine, theirs), "the acting weights are the trainer's Q network"
    greedy = trained.greedy(trained.prep(torch.as_tensor(obs)[None]))
    assert (motor.tolist(), sensory.tolist()) == ([float(greedy[0][0])], [float(greedy[1][0])])
    with pytest.raises(CheckpointError, match="acting weights only"):
        load_dqn(acting)

    # a Q network of another game or view announced to a policy is refused by name, and its own weights act on
    for other, word in ((policy_config(agent_family="dqn", atari=AtariConfig(game="pong")), "game 'boxing'"),
                        (policy_config(agent_family="dqn", atari=AtariConfig(fovea=30)), "view")):
        core = PolicyCore(other)
        core.act(1, obs, 0)
        before = [v.clone() for v in core.agent.q.state_dict().values()]
        core.announce(str(acting))
        _, _, log = core.act(2, obs, 0)
        assert any(word in line and "previous weights act on" in line for line in log), log
        assert core.checkpoint == "" and core.rejections.values()["rejected.checkpoint_unloadable"] == 1
        assert all(torch.equal(a, b) for a, b in zip(before, core.agent.q.state_dict().values()))
    with pytest.raises(CheckpointError, match="game 'boxing'"):
        load_acting_weights(SugarlDqnAgent(6, AtariConfig().grid, 1, DqnConfig(bf16=False), "pong"), acting)
    # a PVM of other channels than the view's, and a scripted view in the wrong sensory mode, are named
    with pytest.raises(ValueError, match="the view's 4x84x84"):
        PolicyCore(policy_config(agent_family="dqn")).act(1, np.zeros((3, 84, 84), np.uint8), 0)
    with pytest.raises(ValueError, match="dqn_sensory_policy raster needs the absolute sensory mode"):
        policy_config(agent_family="dqn", dqn=DqnConfig(sensory_policy="raster"), atari=AtariConfig(sensory_mode="relative"))
    # a SUGARL-DrQ policy given SUGARL-DQN weights says so, and acts on with its own
    drq = PolicyCore(policy_config(checkpoint=str(acting), agent=AgentConfig(**TINY)))
    _, _, log = drq.act(1, np.zeros((9, 84, 84), np.uint8), 0)
    assert any(f"checkpoint {acting} is not a sugarl_ros.core.agents.drq/3 checkpoint" in line for line in log), log


def test_a_bag_of_another_game_view_or_agent_family_is_named_and_skipped(boxing_run, tmp_path):
    episodes = read_episodes(group_bags(boxing_run)[0], geometry=False)
    assert episodes.episodes[0][1].sensory.shape == (5,), "the bag keeps the bridge's [option, row, col, 0, 0]"
    # a bag says what made it (sim/description): another game's or view's trainer names the difference; a bag
    # without one (another tool's) is caught by its actions and crops, step by step
    # an undescribed bag is told by its steps: a short one (the graph's last) may by chance hold only actions
    # that fit another game (1 in 3 per step for pong's 6 of 18), so those runs copy bags of 20 steps or more
    told = [bag for bag in group_bags(boxing_run) if read_episodes(bag, geometry=False).transitions >= 20]
    assert len(told) >= 3, "the boxing run's bags are ~190 steps each"
    for atari, reason, old_reason in (
            ({"game": "pong"}, "task boxing (given: pong)", "is not one of the game's 6 actions (a bag of another game?)"),
            ({"sensory_mode": "relative"}, "sensory Discrete(n=16) (given: Discrete(n=9))", "the agent's view (relative"),
            ({"fovea": 30}, "(given: FoveaGrid(frame=84, fovea=30", "where the agent's view (absolute, fovea 30 of 84, 4x4 cells"),
            ({"cells": 3}, "sensory Discrete(n=16) (given: Discrete(n=9))", "the agent's view (absolute"),
            ({"grayscale": False}, "channels 1 (given: 3)", "an image of 1 channels at stamp")):
        for described in (True, False):
            run = tmp_path / ("_".join(map(str, atari.values())) + ("" if described else "_undescribed"))
            for bag in group_bags(boxing_run) if described else told:
                copy_bag(bag, run / "bags" / "actor_0" / bag.name, keep=lambda topic: described or DESCRIPTION not in topic)
            core = TrainerCore(dqn_trainer_config(run, **atari))
            assert core.scan() == 0
            # every bag with a step to check is named; one the graph stopped in right after a reset holds no
            # action or move to tell (a bag may end one step after a reset), and adds nothing
            named = {bag: why for bag, why in core.seen.items() if why}
            expected = reason if described else old_reason
            assert named and all(expected in why and "bag " in why for why in named.values()), core.seen
            if not described:
                assert {Path(bag).name for bag in named} == {bag.name for bag in told}, core.seen
            core.close()
    # a trainer resuming a checkpoint of another game or view says so before it reads a bag
    copy = tmp_path / "resume"
    shutil.copytree(boxing_run / "checkpoints", copy / "checkpoints")
    for atari in ({"game": "pong"}, {"fovea": 30}):
        with pytest.raises(ValueError, match="cannot resume: .* was trained for other spaces"):
            TrainerCore(dqn_trainer_config(copy, **atari))
    # SUGARL-DrQ's trainer of the robosuite backend names what made the bags, a bag without an observation (a
    # graph stopped as the recorder opened it) as well
    empty = tmp_path / "empty" / "actor_0" / "bag_0000"
    copy_bag(group_bags(boxing_run)[0], empty, drop=lambda topic, raw: not topic.endswith(DESCRIPTION))
    assert not read_episodes(empty, geometry=False).episodes
    drq = TrainerCore(trainer_config(bag_dirs=(str(boxing_run / "bags" / "*"), str(empty.parent)),
                                     checkpoint_dir=str(tmp_path / "drq"), agent=AgentConfig(**TINY, batch_size=8)))
    assert drq.scan() == 0
    assert str(empty) in drq.seen and all("made by backend atari (boxing); the agent learns on robosuite" in why
                                          for why in drq.seen.values()), drq.seen
    drq.close()


def test_sugarl_bag_check_applies_the_dqn_trainers_fit_from_the_launch_config_or_its_checkpoint(boxing_run):
    bags = group_bags(boxing_run)
    for config, checkpoint, skipped in ((CONFIG, None, 0), (None, boxing_run / "checkpoints" / "agent.pt", 0),
                                        (REPO / "configs" / "train.yaml", None, len(bags))):
        out = io.StringIO()
        assert bag_tool.check(bags, bag_tool.agent_fit(config, checkpoint), out) == skipped, out.getvalue()
    assert "made by backend atari (boxing); the agent learns on robosuite" in out.getvalue()


def test_sugarl_eval_plays_the_trainers_checkpoint_with_its_own_view_and_the_scripted_ones(boxing_run, tmp_path, capsys):
    from sugarl_ros.tools import evaluate

    out = tmp_path / "eval"
    checkpoint = boxing_run / "checkpoints" / "agent.pt"
    assert evaluate.main([str(checkpoint), "--config", str(CONFIG), "--episodes", "1", "--out", str(out)]) == 0
    report = json.loads((out / "metrics.json").read_text())
    assert report["game"] == "boxing" and report["updates"] == UPDATES and (out / "gaze.png").exists()
    results = report["results"]
    assert list(results) == ["learned", "random", "raster", "static_center", "static_upper_left", "static_bottom_right"]
    for view, row in results.items():
        assert len(row["returns"]) == 1 and len(row["returns"][0]) == 1, view
        # one checkpoint is one run: its normalised score, without a CI (its games are not runs)
        assert row["runs"] == 1 and "ci95" not in row, view
        assert row["human_normalised_iqm"] == pytest.approx((row["mean_return"] - 0.1) / 12.0), view
    # each scripted view's options as scripted: raster visits the 16 cells in turn, a static view stays (KL log 9)
    assert max(results["raster"]["option_frequencies"]) - min(results["raster"]["option_frequencies"]) < 0.01
    assert results["static_upper_left"]["option_frequencies"][0] == 1.0
    assert results["static_upper_left"]["option_kl_from_uniform"] == pytest.approx(np.log(9))
    # the learned view is the checkpoint's greedy sensory head: one option per state, not the uniform coin
    assert results["learned"]["option_kl_from_uniform"] > results["random"]["option_kl_from_uniform"]
    assert "static_upper_left" in capsys.readouterr().out
    # its acting weights are not a checkpoint to evaluate, and say where the full one is
    assert evaluate.main([str(boxing_run / "checkpoints" / "acting.pt"), "--episodes", "1", "--out", str(out)]) == 2
    assert "acting weights only" in capsys.readouterr().err


def test_in_the_relative_mode_the_policys_moves_travel_as_twists_and_move_the_crop(tmp_path, ros_domain):
    """The actors of atari_boxing.yaml in the relative sensory mode (no trainer): each step's move is the
    policy's Twist, read back by the bridge as the same option, and moves the crop by it."""
    sets = ["nodes.recorder.parameters.max_episodes=2", "nodes.policy_node.parameters.max_due_updates=-1",
            "shared.atari_sensory_mode=relative"]   # one --set for the bridge and the policy
    sets += [f"nodes.{n}.parameters.atari_max_frames=200" for n in ("sim_bridge", "policy_node")]
    with Launch(tmp_path, *sets, config=CONFIG, name="atari_relative", only="actors") as run:
        assert run.wait(180) == 0, run.output()[-3000:]
    grid = AtariConfig(sensory_mode="relative").grid
    moves = []
    for path in group_bags(run.run_dir):
        bag = read_bag(path)
        twists = {t: m for t, _, m in bag["camera/cmd_vel"]}
        infos = [m for _, _, m in bag["sim/step_info"]]
        for before, after in zip(infos, infos[1:]):
            if after.step == 0:
                continue
            option = int(after.sensory_action[0])
            moves.append(option)
            # step info: [option, row, col] of the crop after the step (at a reset: -1 and the start view)
            position = grid.apply(np.array(before.sensory_action[1:3], np.int64), option)
            assert list(after.sensory_action[1:3]) == position.tolist()
        assert len(twists) == sum(1 for i in infos if not (i.terminated or i.truncated))
        assert sorted(twist_to_option(m.linear.y, m.linear.z) for m in twists.values()) == \
            sorted(int(i.sensory_action[0]) for i in infos if i.step)
    assert set(moves) == set(range(grid.options)), "epsilon ~1: every move taken"
    # the trainer of the relative view takes these bags (each crop where its move put it), an absolute one does not
    relative = TrainerCore(dataclasses.replace(dqn_trainer_config(run.run_dir, sensory_mode="relative"),
                                               checkpoint_dir=str(tmp_path / "relative")))
    assert relative.scan() == len(moves) and not any(relative.seen.values()), relative.seen
    absolute = TrainerCore(dataclasses.replace(dqn_trainer_config(run.run_dir), checkpoint_dir=str(tmp_path / "absolute")))
    assert absolute.scan() == 0 and all("sensory Discrete(n=9) (given: Discrete(n=16))" in why for why in absolute.seen.values())
    for core in (relative, absolute):
        core.close()


def test_a_relative_move_travels_as_a_twist_and_back_to_the_same_option():
    spec, settings = backend("atari"), AtariConfig(sensory_mode="relative")
    for option in range(len(MOVE_NAMES)):
        topic, payload = spec.sensory_command(np.array([option]), settings)
        assert topic == "camera/cmd_vel"
        msg = ros_io.sensory_message("twist", payload)
        assert (msg.linear.x, msg.angular.y, msg.angular.z) == (0.0, 0.0, 0.0)
        assert twist_to_option(msg.linear.y, msg.linear.z) == option

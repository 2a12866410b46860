"""The trainer learns from bags: any tool's bag trains the same, damaged bags are named and skipped,
a killed trainer resumes from its last checkpoint, and a short run from recorded Lift bags learns."""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

from conftest import fill
from launch_run import Launch, decoded_messages
from sugarl_ros.core.agents.drq import CheckpointError, SugarlAgent, load_agent, load_policy_weights
from sugarl_ros.core.bags import DESCRIPTION, RELIABLE_QOS, TOPICS, BagError, typestore
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.ingest import Fit, fill_replay, read_episodes
from sugarl_ros.core.replay import ReplayBuffer
from factories import TINY, trainer_config
from sugarl_ros.core.trainer import TrainerCore
from sugarl_ros.tools import bag as bag_tool
from sugarl_ros.tools.results import training_episodes

REPO = Path(__file__).resolve().parents[1]
SMALL = dict(hidden_dim=64, feature_dim=32, batch_size=32, learning_starts=0, bf16=False)


def rewrite(src: Path, dst: Path, drop=lambda topic, stamp, i: False, retype: str | None = None,
            storage=StoragePlugin.SQLITE3, edit=lambda topic, msg: None) -> None:
    """The messages of `src`, re-serialised by rosbags into a bag of another layout: no namespace,
    sqlite3, log times of a receiving clock (not the stamps), and no command streams; `edit` may
    change a message in place before it is written."""
    store = typestore()
    with AnyReader([src], default_typestore=store) as reader, Writer(dst, version=8, storage_plugin=storage) as writer:
        connections = {}
        for c in reader.connections:
            name = next(t for t in TOPICS if c.topic.endswith(t))
            if name in ("camera/cmd_vel", "motor/command", DESCRIPTION):   # another tool records no description
                continue
            kind = "sensor_msgs/msg/CameraInfo" if retype == name else c.msgtype
            connections[c.topic] = (writer.add_connection("/" + name, kind, typestore=store,
                                                          offered_qos_profiles=[RELIABLE_QOS]), name, kind)
        for i, (c, timestamp, raw) in enumerate(reader.messages()):
            if c.topic not in connections:
                continue
            conn, name, kind = connections[c.topic]
            msg = reader.deserialize(raw, c.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if drop(name, stamp, i):
                continue
            edit(name, msg)
            data = raw if kind != c.msgtype else store.serialize_cdr(msg, kind)   # a wrong type keeps the bytes
            writer.write(conn, 1_700_000_000_000_000_000 + timestamp + 1234, data)


def replay_of(*bags: Path) -> ReplayBuffer:
    episodes = [read_episodes(b) for b in bags]
    replay = ReplayBuffer.for_agent(AgentConfig(replay_size=1000), (84, 84), 7, seed=0)
    for e in episodes:
        fill_replay(replay, e)
    return replay


def test_a_bag_written_by_another_tool_fills_the_replay_exactly_as_the_recorders(recorded, tmp_path):
    other = tmp_path / "other_tool"
    rewrite(recorded, other)
    ours, theirs = replay_of(recorded), replay_of(other)
    assert ours.total == theirs.total == 3 * 16
    for name in ("frames", "motor", "sensory", "reward", "terminated", "truncated", "has_action", "episode", "episode_step"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)
    assert ours.frames[:ours.total].any() and ours.truncated.sum() == 3 and np.abs(ours.motor).max() > 0.5
    # transition t holds the action applied from observation t: the command that answered it, clipped
    with AnyReader([recorded], default_typestore=typestore()) as reader:
        commands = [reader.deserialize(raw, c.msgtype).action for c, _, raw in reader.messages()
                    if c.topic.endswith("motor/command")]
    np.testing.assert_allclose(ours.motor[ours.has_action], np.clip(commands, -1, 1), atol=1e-6)


def test_each_transition_carries_the_reward_end_flags_and_actions_of_the_next_step_info_in_the_bag(recorded, tmp_path):
    """Replay transition t -> t+1 holds step_info t+1's reward, terminated, truncated and applied actions,
    read from the bag by an independent decoder; an episode's last observation holds no action. The bag
    is the recorded one with its second episode ending in a true terminal (Lift never terminates)."""
    bag = tmp_path / "terminal"
    ends = {}
    with AnyReader([recorded], default_typestore=typestore()) as reader:
        for c, _, raw in reader.messages():
            if c.topic.endswith("sim/step_info"):
                info = reader.deserialize(raw, c.msgtype)
                ends[info.episode_id] = max(ends.get(info.episode_id, 0), info.step)
    second, last = sorted(ends)[1], ends[sorted(ends)[1]]

    def terminal(name, msg):
        if name == "sim/step_info" and msg.episode_id == second and msg.step == last:
            msg.terminated, msg.truncated = True, False

    rewrite(recorded, bag, edit=terminal, storage=StoragePlugin.MCAP)
    infos = [m for topic, m in decoded_messages(bag) if topic.endswith("sim/step_info")]
    infos.sort(key=lambda m: (m.header.stamp.sec, m.header.stamp.nanosec))
    replay = replay_of(bag)
    assert replay.total == len(infos) == 48
    expected = {"has_action": [], "reward": [], "terminated": [], "truncated": [], "motor": [], "sensory": []}
    for info, following in zip(infos, infos[1:] + [None]):
        moves = following is not None and following.episode_id == info.episode_id
        expected["has_action"].append(moves)
        expected["reward"].append(following.reward if moves else 0.0)
        expected["terminated"].append(moves and following.terminated)
        expected["truncated"].append(moves and following.truncated)
        expected["motor"].append(following.motor_action if moves else np.zeros(7))
        expected["sensory"].append(following.sensory_action if moves else np.zeros(5))
    for name, values in expected.items():
        np.testing.assert_allclose(getattr(replay, name)[:replay.total], np.array(values, np.float32), atol=1e-6,
                                   err_msg=name)
    assert sum(expected["terminated"]) == 1 and sum(expected["truncated"]) == 2
    assert len(set(expected["reward"])) > 10, "rewards that hardly change would hide a shift by one step"
    assert np.ptp(np.array(expected["motor"]), axis=0).min() > 0.1


def test_sugarl_bag_check_applies_the_agents_sizes_and_streams_as_the_trainer_does(recorded, tmp_path, capsys):
    """Beyond read_episodes: a checkpoint's image size, and the streams a reproject PVM needs."""
    small = tmp_path / "agent48.pt"
    SugarlAgent(7, 48, AgentConfig(**TINY), seed=0).save(small)
    assert bag_tool.main(["check", str(recorded), "--checkpoint", str(small)]) == 1
    said = capsys.readouterr().out
    assert "an image of 84x84 at stamp" in said and "the replay's are 48x48" in said, said
    no_depth = tmp_path / "bags" / "bag_0000"
    rewrite(recorded, no_depth, drop=lambda topic, stamp, i: topic == "camera/depth")
    params = tmp_path / "trainer.yaml"
    params.write_text(yaml.safe_dump({"/trainer": {"ros__parameters": {"pvm_mode": "reproject"}}}))
    out = io.StringIO()
    assert bag_tool.check([no_depth], bag_tool.agent_fit(params, None), out) == 1
    core = TrainerCore(trainer_config(agent=AgentConfig(**SMALL, pvm_mode="reproject"), bag_dirs=(str(tmp_path / "bags"),),
                                     checkpoint_dir=str(tmp_path / "ckpt"), retain_memory=False), log=lambda _: None)
    core.scan()
    core.close()
    reason = core.seen[str(no_depth)]
    assert "the reproject PVM needs camera/depth" in reason
    assert out.getvalue().splitlines()[0] == f"SKIP {no_depth}: {reason.removeprefix(f'bag {no_depth}: ')}"
    assert bag_tool.main(["check", str(no_depth)]) == 0, "the default stack PVM needs no depth"


def test_sugarl_bag_info_prints_ros2_bag_infos_table_and_names_an_unfinished_bag(recorded, tmp_path, capsys):
    assert bag_tool.main(["info", str(recorded)]) == 0
    table = capsys.readouterr().out
    with AnyReader([recorded], default_typestore=typestore()) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        duration = reader.duration
    assert len(counts) == len(TOPICS) and f"Messages:          {sum(n for _, n in counts.values())}" in table
    for topic, (kind, count) in counts.items():
        assert f"Topic: {topic} | Type: {kind} | Count: {count} | Serialization Format: cdr" in table, table
    assert "Storage id:        mcap" in table and "Compression:       none" in table and "ROS Distro:        " in table
    assert f"Duration:          {duration / 1e9:.9f}s" in table and "Bag size:" in table
    partial = tmp_path / "in_progress" / "bag_0009"
    shutil.copytree(recorded, partial)
    (partial / "metadata.yaml").unlink()
    assert bag_tool.main(["info", str(partial)]) == 1
    assert "an unfinished bag" in capsys.readouterr().err


def test_sugarl_export_minari_round_trips_the_episodes_the_trainer_ingests_step_for_step(recorded, tmp_path, monkeypatch):
    import minari

    from sugarl_ros.tools import export

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    bags = tmp_path / "bags"
    with AnyReader([recorded], default_typestore=typestore()) as reader:
        stamps = sorted({s for c, s, _ in reader.messages() if c.topic.endswith("step_info")})
    # the recording stops 3 steps before the last episode's end: that episode is cut, not truncated
    rewrite(recorded, bags / "bag_0000", drop=lambda topic, stamp, i: stamp >= stamps[-3])
    rewrite(recorded, bags / "bag_0001", drop=lambda topic, stamp, i: stamp == stamps[5])   # a gap: the trainer skips it
    assert export.main(["minari", str(bags), "--name", "sugarl/lift-test-v0", "--depth"]) == 0
    dataset = minari.load_dataset("sugarl/lift-test-v0")
    assert dataset.total_episodes == 3 and dataset.total_steps == 42, "the skipped bag is not exported"
    assert dataset.action_space == gym.spaces.Box(-1.0, 1.0, (12,), np.float32)
    assert set(dataset.observation_space.spaces) == {"rgb", "pose", "depth"}
    assert dataset.observation_space["rgb"] == gym.spaces.Box(0, 255, (84, 84, 3), np.uint8)

    # the trainer's ingest of the same bag: replay slot i is observation i of the concatenated episodes
    read = read_episodes(bags / "bag_0000")
    replay = ReplayBuffer.for_agent(AgentConfig(replay_size=1000), (84, 84), 7, seed=0)
    fill_replay(replay, read)
    cut = len(read.episodes[-1]) - 2   # its last step, which Minari marks truncated (the replay does not need to)
    assert not replay.truncated[replay.total - 2] and not replay.terminated[replay.total - 2]
    replay.truncated[replay.total - 2] = True
    slot = 0
    for episode, source in zip(dataset.iterate_episodes(), read.episodes, strict=True):
        n = len(episode.rewards)
        assert n == len(source) - 1
        np.testing.assert_array_equal(episode.observations["rgb"], np.stack([o.rgb for o in source]), err_msg="vs read")
        np.testing.assert_array_equal(episode.observations["rgb"], replay.frames[slot: slot + n + 1].transpose(0, 2, 3, 1))
        np.testing.assert_array_equal(episode.observations["pose"], np.stack([o.pose for o in source]))
        np.testing.assert_array_equal(episode.observations["depth"], np.stack([o.depth for o in source]))
        moved = slice(slot, slot + n)   # the replay keeps the action (reward, end flags) taken from slot t at t
        assert replay.has_action[moved].all() and not replay.has_action[slot + n]
        np.testing.assert_array_equal(episode.actions, np.concatenate([replay.motor[moved], replay.sensory[moved]], axis=1))
        np.testing.assert_allclose(episode.rewards, replay.reward[moved], rtol=1e-6)
        np.testing.assert_array_equal(episode.terminations, replay.terminated[moved])
        np.testing.assert_array_equal(episode.truncations, replay.truncated[moved])
        assert list(episode.infos["stamp_ns"]) == [o.stamp for o in source]
        slot += n + 1
    assert slot == replay.total and bool(episode.truncations[cut])


@pytest.mark.parametrize("damage, reason", [
    ("truncated", "unreadable"),
    ("wrong_type", "has type sensor_msgs/msg/CameraInfo, expected sensor_msgs/msg/Image"),
    ("gap", "jumps from step"),
    ("missing_step_info", "has no sim/step_info"),
])
def test_a_damaged_bag_is_named_with_its_reason_and_training_goes_on_with_the_good_ones(recorded, tmp_path, damage, reason):
    good, bad = tmp_path / "bags" / "bag_0000", tmp_path / "bags" / "bag_0001"
    shutil.copytree(recorded, good)
    if damage == "truncated":
        shutil.copytree(recorded, bad)
        data = next(bad.glob("*.mcap"))
        data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    elif damage == "wrong_type":
        rewrite(recorded, bad, retype="camera/image_raw")
    elif damage == "gap":   # the whole observation set of step 5 of the first episode is missing
        with AnyReader([recorded], default_typestore=typestore()) as reader:
            stamp5 = sorted({s for c, s, _ in reader.messages() if c.topic.endswith("step_info")})[5]
        rewrite(recorded, bad, drop=lambda topic, stamp, i: stamp == stamp5)
    else:
        with AnyReader([recorded], default_typestore=typestore()) as reader:
            stamp7 = sorted({s for c, s, _ in reader.messages() if c.topic.endswith("step_info")})[7]
        rewrite(recorded, bad, drop=lambda topic, stamp, i: topic == "sim/step_info" and stamp == stamp7)
    with pytest.raises(BagError) as err:
        read_episodes(bad)
    assert str(bad) in str(err.value) and reason in str(err.value), str(err.value)
    logged = []
    core = TrainerCore(trainer_config(agent=AgentConfig(**SMALL), bag_dirs=(str(tmp_path / "bags"),),
                                     checkpoint_dir=str(tmp_path / "ckpt"), max_updates=3, retain_memory=False),
                       log=logged.append)   # in-process: the test process keeps its own allocator settings
    core.scan()
    assert core.seen == {str(good): "", str(bad): str(err.value)}
    assert any(str(bad) in line and reason in line for line in logged), logged
    core.train(budget_s=60)
    assert core.agent.updates == 3 and core.transitions == 45 and core.finished

    # `sugarl-bag check` reaches the trainer's verdict on each bag, with its reason, and exits 1
    out = io.StringIO()
    assert bag_tool.check([tmp_path / "bags"], Fit(channels=3), out) == 1
    lines = out.getvalue().splitlines()
    assert lines[0].startswith(f"ok   {good}: 3 episodes, 45 transitions, images 84x84, motor actions of 7"), lines
    assert lines[1] == f"SKIP {bad}: {core.seen[str(bad)].removeprefix(f'bag {bad}: ')}", lines
    assert lines[-1] == "1 of 2 bags would be trained on"
    assert bag_tool.main(["check", str(good), "--config", str(REPO / "configs" / "train.yaml")]) == 0
    assert bag_tool.main(["check", str(bad)]) == 1


def trainer(tmp_path: Path, bag_dir: Path, *params: str) -> subprocess.Popen:
    args = [sys.executable, "-m", "sugarl_ros.nodes.trainer", "--ros-args", "-p", f"bag_dirs:=['{bag_dir}']",
            "-p", f"checkpoint_dir:={tmp_path / 'ckpt'}", "-p", "hidden_dim:=64", "-p", "feature_dim:=32",
            "-p", "batch_size:=32", "-p", "learning_starts:=0", "-p", "bf16:=false"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_a_sigkilled_trainer_resumes_from_its_last_checkpoint_with_its_counters(recorded, tmp_path):
    ckpt = tmp_path / "ckpt" / "agent.pt"
    first = trainer(tmp_path, recorded.parent, "max_updates:=60", "checkpoint_every:=5")
    end = time.monotonic() + 120
    while time.monotonic() < end and not (ckpt.exists() and load_agent(ckpt).updates >= 10):
        time.sleep(0.05)
    first.send_signal(signal.SIGKILL)
    first.wait()
    saved = load_agent(ckpt)                     # loads: a checkpoint is never half-written
    assert saved.updates >= 10 and saved.updates % 5 == 0 and saved.step == 45
    second = trainer(tmp_path, recorded.parent, "max_updates:=60", "checkpoint_every:=5")
    out, _ = second.communicate(timeout=300)
    assert second.returncode == 0, out[-3000:]
    assert f"resuming from {ckpt}: update {saved.updates}, agent step 45" in out, out[-3000:]
    final = load_agent(ckpt)
    assert final.updates == 60 and final.step == 45
    rows = list(csv.DictReader(open(tmp_path / "ckpt" / "metrics" / "updates.csv")))
    assert [int(r["update"]) for r in rows] == list(range(1, 61)), "the metrics go on from the checkpoint, none twice"
    episodes = list(csv.DictReader(open(tmp_path / "ckpt" / "metrics" / "episodes.csv")))
    assert len(episodes) == 3, "the bags read again at the resume are not logged again"
    assert (tmp_path / "ckpt" / "metrics" / "learning_curves.png").stat().st_size > 1000


def test_the_published_due_keeps_the_policies_paced_through_the_last_updates(recorded, tmp_path):
    """/trainer/due is what the schedule owes, not what is left of max_updates: capped, it fell to
    max_due_updates near the end, and the actors ran free and took the trainer's cores."""
    core = TrainerCore(trainer_config(agent=AgentConfig(**SMALL), bag_dirs=(str(recorded.parent),), watch=True,
                                     checkpoint_dir=str(tmp_path / "ckpt"), max_updates=5, retain_memory=False))
    core.scan()
    owed = core.behind()
    assert core.due() == 5 and owed == 45 // 2 + 1, "45 transitions from learning_starts 0: 23 updates owed"
    core.train(budget_s=600)
    assert core.finished and core.due() == 0 and core.behind() == owed - 5


def test_a_short_run_from_recorded_lift_bags_learns_the_inverse_model(recorded, tmp_path):
    core = TrainerCore(trainer_config(agent=AgentConfig(**SMALL), bag_dirs=(str(recorded.parent),),
                                     checkpoint_dir=str(tmp_path / "ckpt"), max_updates=150, retain_memory=False))
    core.scan()
    core.train(budget_s=600)
    rows = list(csv.DictReader(open(tmp_path / "ckpt" / "metrics" / "updates.csv")))
    inverse = np.array([float(r["inverse_loss"]) for r in rows])
    losses = np.array([[float(r[k]) for k in ("critic_loss", "actor_loss", "inverse_loss")] for r in rows])
    assert len(rows) == 150 and np.all(np.isfinite(losses))
    start, end = inverse[:10].mean(), inverse[-10:].mean()
    assert end < 0.5 * start, f"inverse-model error {start:.3f} -> {end:.3f}"


def test_the_trainer_publishes_acting_weights_every_few_updates_apart_from_the_full_checkpoint(recorded, tmp_path):
    import torch

    core = TrainerCore(trainer_config(agent=AgentConfig(**SMALL), bag_dirs=(str(recorded.parent),), checkpoint_dir=str(tmp_path),
                                     max_updates=12, checkpoint_every=10, acting_every=3, retain_memory=False))
    core.scan()
    written = core.train(budget_s=600)
    assert [p.name for p in written] == ["acting.pt"] * 3 + ["agent.pt", "acting.pt"]   # updates 3, 6, 9, 10, 12
    policy = SugarlAgent(7, 84, AgentConfig(**SMALL), seed=5)
    assert load_policy_weights(policy, core.acting) == core.agent.step
    for name in ("encoder", "actor"):
        for mine, theirs in zip(getattr(policy, name).state_dict().values(), getattr(core.agent, name).state_dict().values()):
            assert torch.equal(mine, theirs), f"the acting weights are the current {name}"
    with pytest.raises(CheckpointError, match="acting weights only"):
        load_agent(core.acting)
    assert core.acting.stat().st_size < core.checkpoint.stat().st_size / 2


def test_train_yaml_alternates_collecting_and_training_on_the_papers_schedule_with_hot_reloads(tmp_path, ros_domain):
    sets = ["nodes.sim_bridge.parameters.horizon=40", "nodes.sim_bridge.parameters.image_width=48",
            "nodes.sim_bridge.parameters.image_height=48", "nodes.trainer.parameters.max_updates=80",
            "nodes.trainer.parameters.checkpoint_every=10", "nodes.trainer.parameters.watch_period=0.5",
            "nodes.policy_node.parameters.max_due_updates=0"]
    sets += [f"nodes.{n}.parameters.{k}={v}" for n in ("policy_node", "trainer")
             for k, v in dict(SMALL, learning_starts=40).items()]
    with Launch(tmp_path, *sets, config=Path(__file__).resolve().parents[1] / "configs" / "train.yaml", name="train") as run:
        assert run.wait(400) == 0, run.output()[-3000:]
    log = run.output()
    assert log.count("loaded checkpoint") >= 2, "the policy did not hot-reload the trainer's checkpoints"
    assert "required: stopping the launch" in log and "[trainer]" in log
    state = json.loads((run.run_dir / "checkpoints" / "trainer_state.json").read_text())
    assert state["updates"] == 80 and all(reason == "" for reason in state["bags"].values())
    # alternating: the policy collected no further than the schedule allows (80 updates ~ 40 + 2*80 steps), plus
    # what it collects while a finished bag waits to be ingested (the trainer owes updates for ingested steps
    # only: a few 20-step episodes). 80 updates leave room for several alternations (hot reloads) after the
    # catch-up that this lag causes at the start.
    assert 40 + 2 * 79 <= state["transitions"] <= 40 + 2 * 80 + 3 * 20, state["transitions"]


def test_the_results_curves_take_each_recorded_episode_its_return_and_whether_the_cube_was_in_view(recorded, tmp_path):
    shutil.copytree(recorded, tmp_path / "seed_0" / "bags" / "actor_0" / recorded.name)
    rows = training_episodes(tmp_path / "seed_0")
    episodes = read_episodes(recorded).episodes
    assert [r["agent_step"] for r in rows] == list(np.cumsum([len(e) - 1 for e in episodes])) == [15, 30, 45]
    np.testing.assert_allclose([r["return"] for r in rows], [sum(o.reward for o in e[1:]) for e in episodes])
    # each episode starts at sideview, which sees the cube; the warm-up's random camera then wanders
    assert all(1 / 16 <= r["cube_in_view"] <= 1 for r in rows), rows
    # the camera's turn per step: the angle between consecutive optical axes projected on the floor
    for row, episode in zip(rows, episodes):
        axes = np.array([o.pose[:2, 2] / np.linalg.norm(o.pose[:2, 2]) for o in episode])
        turns = np.degrees(np.arccos(np.clip((axes[:-1] * axes[1:]).sum(1), -1, 1)))
        assert row["turn_deg"] == pytest.approx(turns.mean(), abs=1e-3)
        assert 0.5 < row["turn_deg"] <= 5.0 + 1e-3, "uniform warm-up turns of at most 5 deg a step"


def core_for(bags: Path, ckpt: Path, logged: list, **changes) -> TrainerCore:
    cfg = trainer_config(agent=AgentConfig(**SMALL), bag_dirs=(str(bags),), checkpoint_dir=str(ckpt), retain_memory=False,
                        **changes)
    return TrainerCore(cfg, log=logged.append)   # in-process: the test process keeps its own allocator settings


def test_a_full_checkpoint_disk_keeps_the_last_good_checkpoint_and_a_dir_that_cannot_be_written_is_refused(
        recorded, tmp_path, small_disk):
    bags, disk = tmp_path / "bags", small_disk("160m")
    shutil.copytree(recorded, bags / "bag_0000")
    logged = []
    core = core_for(bags, disk / "ckpt", logged, max_updates=2, checkpoint_every=2)
    core.scan()
    assert [p.name for p in core.train(budget_s=60)] == ["agent.pt"] and core.saved_updates == 2
    fill(disk)
    core.cfg = dataclasses.replace(core.cfg, max_updates=4)
    assert core.train(budget_s=60) == [] and core.agent.updates == 4, logged   # training went on
    failed = [line for line in logged if f"cannot write {core.checkpoint}" in line]
    assert failed and str(core.checkpoint) in failed[0] and "No space left on device" in failed[0], logged
    assert "the last good checkpoint (update 2) stays" in failed[0]
    assert load_agent(core.checkpoint, "cpu").updates == 2
    assert json.loads(core.state_file.read_text())["updates"] == 2
    assert not [p.name for p in core.folder.iterdir() if ".tmp-" in p.name], "a failed write left its temporary file"
    core.close()
    with pytest.raises(ValueError, match=rf"checkpoint_dir {disk / 'ckpt'} cannot be written: .*No space left"):
        core_for(bags, disk / "ckpt", [], max_updates=4)


def test_trainer_state_is_synced_before_it_replaces_the_old_and_a_damaged_one_is_named_while_the_resume_goes_on(
        recorded, tmp_path, monkeypatch):
    bags, ckpt, logged = tmp_path / "bags", tmp_path / "ckpt", []
    shutil.copytree(recorded, bags / "bag_0000")
    core = core_for(bags, ckpt, logged, max_updates=2, checkpoint_every=2)
    core.scan()
    calls, fsync, replace = [], os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(("fsync", os.readlink(f"/proc/self/fd/{fd}"))), fsync(fd)))
    monkeypatch.setattr(os, "replace", lambda a, b: (calls.append(("replace", str(a), str(b))), replace(a, b)))
    core.train(budget_s=60)
    monkeypatch.undo()
    state = str(core.state_file)
    (moved,) = [c for c in calls if c[0] == "replace" and c[2] == state]
    assert ("fsync", moved[1]) in calls[:calls.index(moved)], "trainer_state.json replaced before its data was synced"
    episodes_csv = ckpt / "metrics" / "episodes.csv"
    rows = episodes_csv.read_text()
    core.close()
    for damage in (b'{"updates": 2, "bags": {"', b"\xff\xfe", b"[]"):   # cut mid-write, not UTF-8, not a table
        core.state_file.write_bytes(damage)
        logged.clear()
        resumed = core_for(bags, ckpt, logged)
        assert resumed.agent.updates == 2, logged
        said = [line for line in logged if state in line]
        assert said and "damaged" in said[0], logged
        resumed.scan()
        resumed.close()
        assert episodes_csv.read_text() == rows, "the resume wrote the episodes of the bags again"


def test_a_bag_ingested_after_the_last_checkpoint_has_its_episodes_logged_once_after_a_kill(recorded, tmp_path):
    """trainer_state.json lists the bags of the last checkpoint: the episodes.csv rows of a bag read after
    it (before a kill) were written again by the resumed trainer. They are dropped at the resume, as the
    updates after the checkpoint are, and the bag is logged once."""
    bags, ckpt, logged = tmp_path / "bags", tmp_path / "ckpt", []
    shutil.copytree(recorded, bags / "bag_0000")
    core = core_for(bags, ckpt, logged, max_updates=2, checkpoint_every=2)
    core.scan()
    core.train(budget_s=60)                          # the checkpoint at update 2 lists bag_0000
    shutil.copytree(recorded, bags / "bag_0001")
    core.scan()                                      # bag_0001's episodes logged; then killed: no checkpoint
    core.metrics.close()
    episodes_csv = ckpt / "metrics" / "episodes.csv"
    before = list(csv.DictReader(open(episodes_csv)))
    assert [r["bag"] for r in before] == ["bags/bag_0000"] * 3 + ["bags/bag_0001"] * 3
    resumed = core_for(bags, ckpt, logged, max_updates=2)
    resumed.scan()
    resumed.close()
    after = list(csv.DictReader(open(episodes_csv)))
    assert [(r["bag"], r["episode"], r["agent_step"]) for r in after] == [(r["bag"], r["episode"], r["agent_step"]) for r in before]


def test_two_kills_between_checkpoints_after_a_bag_salvaged_out_of_order_log_each_episode_once(recorded, tmp_path):
    """A killed recorder's bag is salvaged (finished) after the next one: the trainer reads bag_0002 before
    bag_0001, a resumed trainer reads them in name order. Two kills before the next checkpoint must not log
    bag_0001's episodes twice (CI caught it: rows were dropped by agent step, which the new order had
    changed), and a row cut by a kill mid-write is dropped, not glued to the next one."""
    bags, ckpt, logged = tmp_path / "bags", tmp_path / "ckpt", []
    for name in ("bag_0000", "bag_0002"):
        shutil.copytree(recorded, bags / name)
    core = core_for(bags, ckpt, logged, max_updates=2, checkpoint_every=2)
    core.scan()
    core.train(budget_s=60)                          # the checkpoint lists bag_0000 and bag_0002
    shutil.copytree(recorded, bags / "bag_0001")     # salvaged now
    core.scan()
    core.metrics.close()                             # killed: no checkpoint
    episodes_csv = ckpt / "metrics" / "episodes.csv"
    for life in range(2):                            # resumed, and killed again before a checkpoint
        if life == 0:
            with open(episodes_csv, "a") as f:
                f.write("bags/bag_0001,7,")          # cut mid-write
        resumed = core_for(bags, ckpt, logged, max_updates=2)
        resumed.scan()
        resumed.metrics.close()
    rows = list(csv.DictReader(open(episodes_csv)))
    keys = [(r["bag"], r["episode"], r["first_step"]) for r in rows]
    assert len(keys) == len(set(keys)) == 9, keys
    assert {r["bag"] for r in rows} == {"bags/bag_0000", "bags/bag_0001", "bags/bag_0002"}
    assert all(len(r) == len(rows[0]) and None not in r for r in rows), "a cut row was glued to the next one"


def test_sugarl_bag_score_writes_every_steps_held_out_r_sugarl_where_the_foxglove_layout_plots_it(recorded, tmp_path):
    import torch

    from sugarl_ros.core.replay import fold_of

    bags, ckpt, logged = tmp_path / "bags", tmp_path / "ckpt", []
    shutil.copytree(recorded, bags / "bag_0000")
    core = core_for(bags, ckpt, logged, max_updates=2, checkpoint_every=2)
    core.scan()
    core.train(budget_s=60)
    core.close()
    assert bag_tool.main(["score", str(bags), "--checkpoint", str(ckpt / "agent.pt")]) == 0
    out = ckpt / "views" / "bags" / "bag_0000.update_2"
    with AnyReader([out], default_typestore=typestore()) as reader:
        scored = {s: reader.deserialize(raw, c.msgtype).data for c, s, raw in reader.messages()}
        topics = {c.topic for c in reader.connections}
    layout = json.loads((REPO / "docs" / "foxglove_layout.json").read_text())
    assert topics == {f"/actor_0/{bag_tool.SCORE_TOPIC}"}
    assert f"/actor_0/{bag_tool.SCORE_TOPIC}.data" in json.dumps(layout), "the layout plots what score writes"
    read = read_episodes(recorded)
    assert sorted(scored) == [o.stamp for e in read.episodes for o in e[1:]], "each step, at the stamp of step t+1"
    agent = load_agent(ckpt / "agent.pt", "cpu")
    for episode in read.episodes:   # by hand: the other fold's inverse model on the frame pair
        before, after = episode[3], episode[4]
        pair = torch.as_tensor(np.concatenate([before.rgb, after.rgb], axis=-1).transpose(2, 0, 1)[None].copy())
        with torch.no_grad():
            predicted = agent.inverse.models[1 - fold_of(f"bags/{episode[0].episode}")].pairs(pair)
        expected = -float((predicted.float() - torch.as_tensor(after.motor)).pow(2).mean())
        assert scored[after.stamp] == pytest.approx(expected, abs=1e-5)
    assert len({round(v, 6) for v in scored.values()}) > 20, "a score per view, not one number"

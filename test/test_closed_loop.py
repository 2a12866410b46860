"""The closed loop over ROS 2 through `sugarl-launch configs/collect.yaml`: bridge + pvm + policy +
recorder in lockstep, every step in the bag once, the PVM node equal to the PVM module offline."""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from launch_run import REPO, Launch, Listener, alive, decoded_messages, group_bags, read_bag
from sugarl_ros.core.bags import TOPICS
from sugarl_ros.tools.bag import SCORE_TOPIC
from sugarl_ros.core.pvm import PVMBuffer
from sugarl_ros.ros import ros_io

OBSERVATION_TOPICS = ("camera/image_raw", "camera/depth", "camera/camera_info", "camera/pose", "sim/step_info")
SHORT = ("nodes.sim_bridge.parameters.horizon=20",)     # 10 agent steps per episode


def stamps(records) -> list[int]:
    return [stamp for _, stamp, _ in records]


def test_two_lockstep_episodes_are_recorded_once_per_step_and_the_pvm_node_equals_the_module(tmp_path, ros_context):
    listener = ros_context.add(Listener(ros_context.context))
    with Launch(tmp_path, *SHORT, "nodes.recorder.parameters.max_episodes=2",
                "nodes.pvm_node.parameters.pvm_mode=reproject", "nodes.policy_node.parameters.pvm_mode=reproject") as run:
        assert run.wait(180) == 0, run.output()[-3000:]
    bags = group_bags(run.run_dir)
    assert len(bags) == 1, bags
    bag = read_bag(bags[0])
    infos = [msg for _, _, msg in bag["sim/step_info"]]
    assert [(i.episode_id, i.step) for i in infos] == [(e, s) for e in (0, 1) for s in range(11)]
    assert [i.truncated for i in infos].count(True) == 2 and infos[10].truncated and infos[-1].truncated
    obs_stamps = stamps(bag["sim/step_info"])
    assert obs_stamps == sorted(set(obs_stamps)), "stamps repeat or go back"
    for topic in OBSERVATION_TOPICS:      # exactly one of each per observation, same stamps, logged at them
        assert stamps(bag[topic]) == obs_stamps, topic
        assert [t for t, _, _ in bag[topic]] == obs_stamps, topic
    answered = [s for s, i in zip(obs_stamps, infos) if not (i.terminated or i.truncated)]
    assert stamps(bag["motor/command"]) == answered
    assert [t for t, _, _ in bag["camera/cmd_vel"]] == answered, "one Twist per step, logged at the step it answers"
    # the bag lines up: the motor action applied in step t is the command that answered observation t
    for (_, _, command), info in zip(bag["motor/command"], [i for i in infos if i.step > 0]):
        np.testing.assert_allclose(info.motor_action, np.clip(command.action, -1, 1), atol=1e-6)

    # an independent reader (mcap + mcap-ros2-support) reads the same counts and decodes the same images
    counts, images = {}, []
    for topic, decoded in decoded_messages(bags[0]):
        counts[topic] = counts.get(topic, 0) + 1
        if topic.endswith("camera/image_raw"):
            images.append(bytes(decoded.data))
    assert counts == {f"/actor_0/{t}": len(v) for t, v in bag.items()}
    assert images == [bytes(m.data) for _, _, m in bag["camera/image_raw"]]
    foxglove_decodes_every_schema_and_the_layout_plots_real_fields(bags[0], bag)

    # the pvm node's output equals the PVM module applied offline to the bag's frames
    pvm, seen = PVMBuffer(3, "reproject"), 0
    for i, stamp in enumerate(obs_stamps):
        k = np.asarray(bag["camera/camera_info"][i][2].k).reshape(3, 3)
        pvm.add(infos[i].episode_id, ros_io.image_to_numpy(bag["camera/image_raw"][i][2]),
                ros_io.image_to_numpy(bag["camera/depth"][i][2]), ros_io.pose_to_matrix(bag["camera/pose"][i][2].pose), stamp)
        expected = pvm.observation(k)
        online = listener.pvm.get(stamp)
        if online is None:
            continue
        seen += 1
        np.testing.assert_array_equal(ros_io.pvm_observation_to_numpy(online), expected, err_msg=f"stamp {stamp}")
        assert list(online.valid) == pvm.valid and [ros_io.from_time(t) for t in online.stamps] == pvm.stamps
    assert seen >= len(obs_stamps) - 1, f"the listener saw {seen} of {len(obs_stamps)} PVM observations"
    assert expected.any() and not np.array_equal(expected[:3], expected[6:]), "a moving camera's PVM is not trivial"


def same_fields(decoded, ours, where: str) -> None:
    """Every field of a rosbags message equals the one mcap-ros2-support decoded (recursively)."""
    if dataclasses.is_dataclass(ours):
        for f in dataclasses.fields(ours):
            if f.name != "__msgtype__":
                same_fields(getattr(decoded, f.name), getattr(ours, f.name), f"{where}.{f.name}")
    elif isinstance(ours, np.ndarray) or isinstance(decoded, (bytes, list, tuple)):
        np.testing.assert_array_equal(np.asarray(list(decoded) if isinstance(decoded, bytes) else decoded), ours, err_msg=where)
    else:
        assert decoded == ours, where


def foxglove_decodes_every_schema_and_the_layout_plots_real_fields(path: Path, bag: dict) -> None:
    """Foxglove, the common ROS 2 bag viewer, decodes MCAP ros2msg channels from the schema text in the
    file: mcap-ros2-support (Foxglove's decoder library) decodes every message of every schema to the
    same values as rosbags, and each topic and message path docs/foxglove_layout.json shows exists."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    decoded = defaultdict(list)
    with open(next(path.glob("*.mcap")), "rb") as f:
        for schema, channel, _, message in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            decoded[channel.topic, schema.name].append(message)
    assert {name for _, name in decoded} == set(TOPICS.values()), "a stream of DESIGN.md's is not decodable"
    for (topic, _), messages in decoded.items():
        ours = [m for _, _, m in bag[topic.split("/", 2)[-1]]]
        assert len(messages) == len(ours), topic
        for i, (theirs, mine) in enumerate(zip(messages, ours)):
            same_fields(theirs, mine, f"{topic}[{i}]")
    layout = json.loads((REPO / "docs" / "foxglove_layout.json").read_text())
    last = {topic: messages[-1] for (topic, _), messages in decoded.items()}
    shown = []
    for panel in layout["configById"].values():
        shown += [panel["imageMode"]["imageTopic"]] if "imageMode" in panel else []
        shown += [p["value"] for p in panel.get("paths", [])] + ([panel["topicPath"]] if "topicPath" in panel else [])
    assert len(shown) > 10
    for path_text in shown:
        topic, *fields = path_text.split(".")
        if topic.endswith("/" + SCORE_TOPIC):   # in the bag `sugarl-bag score` writes (test_trainer's score test)
            assert fields == ["data"], path_text
            continue
        assert topic in last, f"the layout shows {topic}, which the bag does not have"
        value = last[topic]
        for field in fields:
            name, _, index = field.partition("[")
            value = getattr(value, name)
            value = value[int(index.rstrip("]"))] if index else value
        assert isinstance(value, (int, float)) or not fields, f"{path_text} is not a number to plot"


def steps_of(bag) -> list[tuple[int, int]]:
    return [(m.episode_id, m.step) for _, _, m in bag["sim/step_info"]]


def test_sigkill_of_the_policy_is_waited_out_respawned_mid_episode_and_sigint_stops_every_process(tmp_path, ros_context):
    listener = ros_context.add(Listener(ros_context.context))
    # the respawn waits longer than the bridge's 5 s between "waiting" warnings, so it must warn once
    # the policy in a process of its own (collect.yaml composes it with the bridge and the pvm)
    with Launch(tmp_path, "nodes.sim_bridge.parameters.horizon=60", "nodes.policy_node.respawn_delay=5.5",
                "nodes.policy_node.container=") as run:
        policy = run.wait_pid("actor_0/policy_node")
        listener.wait_for(lambda s: any(i.step >= 5 for i in s.infos), 120, "step 5")
        first_pids = set(run.pids().values())
        os.kill(policy, signal.SIGKILL)
        killed_at = max(i.step for i in listener.infos)
        respawned = run.wait_pid("actor_0/policy_node", 60, other_than=policy)
        listener.wait_for(lambda s: any(i.episode_id == 1 and i.step >= 3 for i in s.infos), 120, "the next episode")
        pids = first_pids | set(run.pids().values()) | {respawned}
        pids.discard(None)
        start = time.monotonic()
        run.proc.send_signal(signal.SIGINT)
        assert run.wait(15) == 0, run.output()[-3000:]
        assert time.monotonic() - start < 15
    assert not [pid for pid in pids if alive(pid)], "a node process outlived the launcher"
    log = run.output()
    assert "waiting" in log and "for the motor/command answering stamp" in log, "the bridge did not say it waits"
    assert "respawning" in log
    bag = read_bag(group_bags(run.run_dir)[0])
    episode0 = [s for e, s in steps_of(bag) if e == 0]
    assert episode0 == list(range(31)), f"episode 0 has a gap or a repeat around step {killed_at}: {episode0}"
    assert len(stamps(bag["motor/command"])) == len(set(stamps(bag["motor/command"])))
    # the count goes on across the respawn (a fresh count would be about half); the recorder stops last, so
    # every command made is in the bag, and the one step more is the killed policy's: counted (and saved)
    # before its command went out, then answered again by the respawned policy
    state = json.loads((run.run_dir / "actor_0" / "policy_state.json").read_text())
    commands = len(stamps(bag["motor/command"]))
    assert commands <= state["agent_step"] <= commands + 1, f"the respawned policy counted {state['agent_step']} of {commands}"


def test_sigkill_of_the_recorder_loses_at_most_about_a_second_and_the_restart_salvages_it(tmp_path, ros_context):
    listener = ros_context.add(Listener(ros_context.context))
    # 32x32 images: rosbags closes an MCAP chunk by itself only every 1 MB (> 100 steps here), so what is
    # salvaged comes from the recorder's own flushes
    small = ("nodes.sim_bridge.parameters.image_width=32", "nodes.sim_bridge.parameters.image_height=32")
    with Launch(tmp_path, "nodes.sim_bridge.parameters.horizon=400", *small) as run:
        recorder = run.wait_pid("actor_0/recorder")
        stepping = lambda s: [t for t, _, step in s.arrivals if step > 0]  # noqa: E731 (step 0 is repeated while waiting)
        listener.wait_for(lambda s: len(stepping(s)) > 1 and stepping(s)[-1] - stepping(s)[0] > 4.0, 120, "4 s of stepping")
        killed = time.monotonic()
        os.kill(recorder, signal.SIGKILL)
        with listener.lock:
            # the newest step the bridge had published 2 s before the kill (flushes come once a second)
            before = max(step for t, episode, step in listener.arrivals if t < killed - 2.0 and episode == 0)
            at_kill = max(step for t, episode, step in listener.arrivals if episode == 0)
        run.wait_pid("actor_0/recorder", 60, other_than=recorder)
        end = time.monotonic() + 60
        new_bag = run.run_dir / "bags" / "actor_0" / "in_progress" / "bag_0001"
        while not ("salvaged unfinished bag" in run.output() and new_bag.exists()) and time.monotonic() < end:
            time.sleep(0.2)
    log = run.output()
    assert "salvaged unfinished bag" in log and "in_progress/bag_0000" in log, log[-3000:]
    bags = group_bags(run.run_dir)
    salvaged = read_bag(bags[0])
    steps = [s for e, s in steps_of(salvaged) if e == 0]
    assert steps == list(range(len(steps))), "the salvaged part has a gap"
    assert before <= steps[-1] <= at_kill, f"salvaged up to step {steps[-1]}; 2 s before the kill at step {at_kill}: {before}"
    assert len(bags) >= 2, "the restarted recorder started a bag of its own"


@pytest.mark.parametrize("gate", [True, False], ids=["recorded_topic", "no_gate"])
def test_a_stalled_recorder_pauses_the_graph_or_with_no_gate_still_records_every_one_of_dozens_of_steps(
        tmp_path, ros_context, gate):
    """On 2 busy cores (the trainer takes both) the recorder can stall. With the policy's `recorded_topic`
    (the configs' default) the graph waits for it: at most a step passes while it is stopped (SIGSTOP),
    and every step is recorded. Without it the lockstep bridge waits only for the policy; reliable delivery
    keeps a step only while it is within the history depth, so the recorded streams' depth must cover the
    stall: the recorder is stopped for 3x the depth the stack's other topics use, and no step may be missing."""
    listener = ros_context.add(Listener(ros_context.context))
    small = ("nodes.sim_bridge.parameters.image_width=32", "nodes.sim_bridge.parameters.image_height=32")
    gating = () if gate else ("nodes.policy_node.parameters.recorded_topic=''",)
    with Launch(tmp_path, "nodes.sim_bridge.parameters.horizon=240", *small, "nodes.recorder.parameters.max_episodes=1",
                "nodes.recorder.parameters.episodes_per_bag=1", *gating) as run:
        recorder = run.wait_pid("actor_0/recorder")
        newest = lambda s: max((step for _, episode, step in s.arrivals if episode == 0), default=0)  # noqa: E731
        listener.wait_for(lambda s: newest(s) >= 10, 120, "10 steps")
        os.kill(recorder, signal.SIGSTOP)
        try:
            with listener.lock:
                stopped_at = newest(listener)
            if gate:
                time.sleep(4.0)
                with listener.lock:
                    assert newest(listener) <= stopped_at + 1, "the graph went on without the recorder"
            else:
                stall = 3 * ros_io.RELIABLE.depth
                listener.wait_for(lambda s: newest(s) >= stopped_at + stall, 60, f"{stall} steps with the recorder stopped")
        finally:
            os.kill(recorder, signal.SIGCONT)
        assert run.wait(120) == 0, run.output()[-3000:]    # the recorder ends the launch after its episode
    (bag,) = group_bags(run.run_dir)
    assert steps_of(read_bag(bag)) == [(0, k) for k in range(121)], "a step recorded during the stall is missing"


def test_two_actor_groups_record_their_own_streams_and_group_k_equals_a_single_group_with_its_seed(tmp_path, ros_domain):
    # each group's recorder ends after its own first episode; neither ends the launch (the groups start seconds
    # apart on a busy machine: group 0's required recorder stopped group 1 one step into its episode)
    solo = ("nodes.recorder.parameters.max_episodes=1", "nodes.recorder.required=false", "nodes.recorder.respawn=false")
    with Launch(tmp_path, *SHORT, "actors=2", *solo, name="two") as two:
        end = time.monotonic() + 240
        while not all(group_bags(two.run_dir, g) for g in ("actor_0", "actor_1")) and time.monotonic() < end:
            time.sleep(0.5)
        assert all(group_bags(two.run_dir, g) for g in ("actor_0", "actor_1")), two.output()[-3000:]
    with Launch(tmp_path, *SHORT, "seed=1", "nodes.recorder.parameters.max_episodes=1", name="one") as one:
        assert one.wait(180) == 0, one.output()[-3000:]
    groups = {g: read_bag(group_bags(two.run_dir, g)[0]) for g in ("actor_0", "actor_1")}
    for group in groups:
        bag_dir = group_bags(two.run_dir, group)[0]
        with AnyReader([bag_dir]) as reader:
            assert {c.topic.split("/")[1] for c in reader.connections} == {group}, "a group's bag holds another's streams"
        obs = stamps(groups[group]["sim/step_info"])
        assert obs == sorted(set(obs)) and obs[0] > 0, f"{group}: stamps not monotonic"
    single = read_bag(group_bags(one.run_dir)[0])
    ours = [bytes(m.data) for _, _, m in groups["actor_1"]["camera/image_raw"]]
    theirs = [bytes(m.data) for _, _, m in single["camera/image_raw"]]
    common = min(len(ours), len(theirs))
    assert common >= 5, f"too few common steps ({len(ours)}, {len(theirs)})"
    assert ours[:common] == theirs[:common], "group 1 differs from a single group run with its seed"
    other = [bytes(m.data) for _, _, m in groups["actor_0"]["camera/image_raw"]]
    assert other[1:common] != ours[1:common], "the groups got the same seed"


def test_a_checkpoint_announced_mid_episode_acts_from_the_next_step_and_no_step_is_lost(tmp_path, ros_context):
    from std_msgs.msg import String

    from sugarl_ros.core.agents.drq import SugarlAgent, load_agent

    paths = {}
    for name, seed in (("a", 1), ("b", 2)):
        paths[name] = tmp_path / f"{name}.pt"
        SugarlAgent(7, 84, seed=seed).save(paths[name])
    listener = ros_context.add(Listener(ros_context.context))
    with Launch(tmp_path, "nodes.sim_bridge.parameters.horizon=40", "nodes.recorder.parameters.max_episodes=1",
                "nodes.policy_node.parameters.mode=eval", f"nodes.policy_node.parameters.checkpoint={paths['a']}") as run:
        listener.wait_for(lambda s: any(i.step >= 4 for i in s.infos), 120, "step 4")
        listener.announce.publish(String(data=str(paths["b"])))
        with listener.lock:
            announced_at = max(i.step for i in listener.infos)
        assert run.wait(120) == 0, run.output()[-3000:]
    bag = read_bag(group_bags(run.run_dir)[0])
    infos = [m for _, _, m in bag["sim/step_info"]]
    assert [i.step for i in infos] == list(range(21)), "a step was lost"
    agents = {name: load_agent(path) for name, path in paths.items()}
    pvm, used = PVMBuffer(3, "stack"), []
    commands = {stamp: np.asarray(m.action) for _, stamp, m in bag["motor/command"]}
    for (_, stamp, image), info in zip(bag["camera/image_raw"], infos):
        pvm.add(info.episode_id, ros_io.image_to_numpy(image), None, np.eye(4), stamp)
        if stamp not in commands:
            continue
        obs = pvm.observation(np.eye(3))
        match = [n for n, agent in agents.items()
                 if np.allclose(agent.act(obs, explore=False, episode_step=info.step)[0], commands[stamp], atol=1e-5)]
        assert len(match) == 1, f"step {info.step}: the command is neither checkpoint's mean action"
        used.append(match[0])
    switch = used.index("b")
    assert used == ["a"] * switch + ["b"] * (len(used) - switch), used
    assert announced_at <= switch <= announced_at + 2, f"announced at step {announced_at}, used from step {switch}"
    assert "loaded checkpoint" in run.output() and str(paths["b"]) in run.output()

"""The closed loop over ROS 2 through `sugarl-launch configs/collect.yaml`: bridge + pvm + policy +
recorder in lockstep, every step in the bag once, the PVM node equal to the PVM module offline."""
from __future__ import annotations

import numpy as np
import pytest

from launch_run import Launch, Listener, group_bags, read_bag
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
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts, images = {}, []
    with open(next(bags[0].glob("*.mcap")), "rb") as f:
        for _, channel, _, decoded in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic.endswith("camera/image_raw"):
                images.append(bytes(decoded.data))
    assert counts == {f"/actor_0/{t}": len(v) for t, v in bag.items()}
    assert images == [bytes(m.data) for _, _, m in bag["camera/image_raw"]]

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

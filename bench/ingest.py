"""Bag -> replay speed, measured side by side in one run: transitions/s of the trainer's ingest
(`read_episodes` + `fill_replay`: read, deserialise, validate, align, convert, copy into the uint8
replay) vs the raw rosbags read + deserialise rate of the same bag (every message). Target >= 0.5.

The bag is written first by the recorder's own code (`EpisodeRecorder`, MCAP) from synthetic 84x84
observation sets with DESIGN.md's seven streams, so the benchmark needs no simulator.

    .venv/bin/python bench/ingest.py [--steps 2000]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from sugarl_msgs.msg import MotorCommand, StepInfo

from sugarl_ros.core.bags import TOPICS, finished_bags, typestore
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.ingest import fill_replay, read_episodes
from sugarl_ros.core.recording import EpisodeRecorder
from sugarl_ros.core.replay import ReplayBuffer
from sugarl_ros.ros import ros_io

STEP_NS = 100_000_000


def write_bag(folder: Path, steps: int, horizon: int = 250, size: int = 84) -> Path:
    rng = np.random.default_rng(0)
    recorder = EpisodeRecorder(folder, {t: f"/actor_0/{t}" for t in TOPICS}, episodes_per_bag=10_000)
    stamp, episode, step = STEP_NS, 0, 0
    k = np.array([[60.0, 0, 41.5], [0, 60.0, 41.5], [0, 0, 1]])
    for _ in range(steps + steps // horizon + 1):
        over = step == horizon
        info = StepInfo(episode_id=episode, step=step, reward=float(rng.normal()), truncated=over,
                        motor_action=rng.uniform(-1, 1, 7).tolist() if step else [])
        info.header.stamp = ros_io.to_time(stamp)
        pose = ros_io.pose_stamped(np.eye(4), stamp)
        caminfo = ros_io.camera_info(k, size, size, stamp)
        pieces = [("camera/image_raw", ros_io.rgb_to_image(rng.integers(0, 255, (size, size, 3), dtype=np.uint8), stamp)),
                  ("camera/depth", ros_io.depth_to_image(rng.uniform(0.5, 3, (size, size)), stamp)),
                  ("camera/camera_info", caminfo), ("camera/pose", pose), ("sim/step_info", info)]
        for topic, msg in pieces:
            recorder.on_message(topic, serialize_message(msg), 0.0, (episode, step, over) if topic == "sim/step_info" else None)
        if not over:
            command = MotorCommand(action=rng.uniform(-1, 1, 7).tolist())
            command.header.stamp = ros_io.to_time(stamp)
            recorder.on_message("camera/cmd_vel", serialize_message(ros_io.twist()), 0.0)
            recorder.on_message("motor/command", serialize_message(command), 0.0)
            step += 1
        else:
            episode, step = episode + 1, 0
            stamp += STEP_NS
        stamp += STEP_NS
    recorder.close()
    return finished_bags(folder)[0]


def raw_rate(bag: Path) -> tuple[float, int]:
    start, messages, steps = time.perf_counter(), 0, 0
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            messages += 1
            steps += connection.topic.endswith("sim/step_info")
    return steps / (time.perf_counter() - start), messages


def ingest_rate(bag: Path, mode: str) -> float:
    """The stack PVM (the default) reads no depth; the reproject modes read and store depth and poses."""
    replay = ReplayBuffer.for_agent(AgentConfig(replay_size=20_000, pvm_mode=mode), (84, 84), 7)
    start = time.perf_counter()
    added = fill_replay(replay, read_episodes(bag, geometry=mode.startswith("reproject")))
    return added / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="agent steps in the bag")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = write_bag(Path(tmp), args.steps)
        raw, messages = raw_rate(bag)
        ours = ingest_rate(bag, "stack")
        ours_geometry = ingest_rate(bag, "reproject")
        raw_again, _ = raw_rate(bag)        # the machine's speed drifts: raw is timed before and after
    raw = (raw + raw_again) / 2
    print(f"bag of {args.steps} agent steps ({messages} messages, 84x84 rgb + depth)")
    print(f"raw rosbags read + deserialise of every message:                    {raw:8.0f} steps/s")
    print(f"ingest into the replay (read, validate, align, copy), stack PVM:     {ours:8.0f} transitions/s   "
          f"ratio {ours / raw:.2f} (target >= 0.5)")
    print(f"ingest into the replay with depth and poses, reproject PVM:         {ours_geometry:8.0f} transitions/s   "
          f"ratio {ours_geometry / raw:.2f}")


if __name__ == "__main__":
    main()

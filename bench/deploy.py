"""A deployed policy's latency: camera image published -> head command published, with the camera adapter, the
pvm node, the policy (deploy mode, a paper-size SUGARL-DrQ checkpoint, 1 torch thread) and the command output
in one process (one executor, as configs/deploy.yaml's container), fed by a replayed image stream from a
process of its own (a driver; no rendering competes for the cores).

Prints, for a 640x480 bgr8 stream at 30 Hz and an 84x84 rgb8 one (rate_hz 10): the sets made a second, and
p50 / p99 / max of image arrival -> command (the command's publication - the image's `received_timestamp`, when
this process's DDS reader received it: its wait for the executor and its take included), and of the whole hop
from the driver (- the image's stamp, the feeder's wall clock at its publication: DDS's transport of the frame
between two processes included), beside the policy's bare `PolicyCore.act` (the median ms, measured in the same
sitting); and the CPU. Target (issue 33): arrival -> command p99 <= 20 ms.

    .venv/bin/python bench/deploy.py [--seconds 30]
"""
from __future__ import annotations

import argparse
import collections
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import measure   # bench/measure.py: this script's folder is on sys.path

ROOT = Path(__file__).resolve().parents[1]


def feed(width: int, height: int, encoding: str, hz: float) -> None:
    """The feeder process: one pre-made frame published at `hz`, stamped with the wall clock at publication."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from sugarl_ros.ros import ros_io

    rclpy.init()
    node = rclpy.create_node("replayed_camera")
    pub = node.create_publisher(Image, "/bench/image_raw", 10)
    channels = {"bgr8": 3, "rgb8": 3}[encoding]
    frames = [np.random.default_rng(i).integers(0, 256, (height, width, channels), dtype=np.uint8).tobytes() for i in range(8)]
    count = [0]

    def tick() -> None:
        msg = Image(height=height, width=width, encoding=encoding, step=width * channels, data=frames[count[0] % len(frames)])
        msg.header.stamp = ros_io.to_time(time.time_ns())
        pub.publish(msg)
        count[0] += 1
    node.create_timer(1.0 / hz, tick)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):   # stopped by the bench (SIGTERM)
        pass


def measure_stream(checkpoint: Path, width: int, height: int, encoding: str, seconds: float) -> dict:
    """Latencies (s) of the deploy nodes in one executor, fed by a feeder subprocess for `seconds`."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from sugarl_ros.nodes.camera_adapter import CameraAdapter
    from sugarl_ros.nodes.command_output import CommandOutput
    from sugarl_ros.nodes.policy_node import PolicyNode
    from sugarl_ros.nodes.pvm_node import PvmNode
    from sugarl_ros.core import checks

    def params(**values):
        return [Parameter(k, value=v) for k, v in values.items()]
    images: dict[int, tuple[int, int]] = {}            # a set's stamp -> its image's (the feeder's clock) and arrival
    answered: collections.deque = collections.deque()  # the sets the policy answered, in order
    latencies: list[tuple[float, float]] = []          # (from arrival, from the driver's stamp) s

    class TimedAdapter(CameraAdapter):
        arrival = 0

        def _on_image(self, msg, info) -> None:   # two parameters: rclpy passes the message info
            self.arrival = info["received_timestamp"]   # the reader's reception, on the system (wall) clock
            super()._on_image(msg, info)

        def _publish(self, rgb, source) -> None:
            super()._publish(rgb, source)
            images[self.last_stamp] = (checks.stamp_ns(source.header.stamp), self.arrival)

    class TimedPolicy(PolicyNode):
        def _answer(self, stamp, obs_msg, info) -> None:
            before = self.actions
            super()._answer(stamp, obs_msg, info)
            if self.actions > before:
                answered.append(stamp)

    class TimedOutput(CommandOutput):
        def _on_twist(self, msg) -> None:   # each Twist is one answer; timed where a command went out
            image = images.pop(answered.popleft(), None) if answered else None
            before = self.commands
            super()._on_twist(msg)
            if image is not None and self.commands > before:
                now = time.time_ns()
                latencies.append(((now - image[1]) / 1e9, (now - image[0]) / 1e9))
    shared = dict(rate_hz=10.0, stale_after_s=0.5)
    rclpy.init()
    nodes = [TimedAdapter(parameter_overrides=params(image_topic="/bench/image_raw", **shared)),
             PvmNode(parameter_overrides=params(pvm_mode="stack", frame_stack=3)),
             TimedPolicy(parameter_overrides=params(mode="deploy", checkpoint=str(checkpoint), min_command_subscribers=0,
                                                   motor_topic="", watch_checkpoint=False, rate_hz=10.0, torch_threads=1)),
             TimedOutput(parameter_overrides=params(armed_at_start=True, initial_position=[0.0, 0.0], **shared))]   # no head
    adapter = nodes[0]
    executor = SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    feeder = subprocess.Popen([sys.executable, __file__, "--feed", f"{width}x{height}", "--encoding", encoding],
                              cwd=ROOT, env=os.environ.copy())
    try:
        warm = time.monotonic() + 3.0   # start-up and torch's first calls: not measured
        while time.monotonic() < warm:
            executor.spin_once(timeout_sec=0.05)
        latencies.clear()
        first, start = adapter.published, time.monotonic()
        while time.monotonic() < start + seconds:
            executor.spin_once(timeout_sec=0.05)
        sets = (adapter.published - first) / (time.monotonic() - start)
    finally:
        feeder.terminate()
        feeder.wait(timeout=10)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return {"latencies": latencies, "sets_per_s": sets}


def bare_act(checkpoint: Path, repeats: int = 200) -> float:
    """Median seconds of one PolicyCore.act (deploy mode) on an 84x84 stack observation."""
    import torch

    from sugarl_ros.core.policy import PolicyConfig, PolicyCore

    torch.set_num_threads(1)
    core = PolicyCore(PolicyConfig(mode="deploy", checkpoint=str(checkpoint), min_command_subscribers=0, motor_topic="",
                                   rate_hz=10.0))
    core.deploy()
    obs = np.random.default_rng(0).integers(0, 256, (9, 84, 84), dtype=np.uint8)
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        core.act(i, obs, 0)
        times.append(time.perf_counter() - t0)
    return statistics.median(times[20:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="measured seconds per stream")
    parser.add_argument("--feed", default="", help=argparse.SUPPRESS)   # the feeder process: WIDTHxHEIGHT
    parser.add_argument("--encoding", default="bgr8", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.feed:
        width, height = (int(v) for v in args.feed.split("x"))
        feed(width, height, args.encoding, 30.0)
        return
    from sugarl_ros.core.agents.drq import SugarlAgent
    from sugarl_ros.core.config import AgentConfig

    with tempfile.TemporaryDirectory() as folder:
        checkpoint = Path(folder) / "agent.pt"
        SugarlAgent(7, 84, AgentConfig(), seed=0).save(checkpoint)   # the paper's sizes (an untrained net acts as fast)
        act = bare_act(checkpoint)
        print(f"{measure.cpu_name()}; 1 torch thread; rate_hz 10; a paper-size SUGARL-DrQ checkpoint")
        print(f"bare PolicyCore.act (84x84, stack of 3): {act * 1000:.2f} ms (median)")
        for width, height, encoding in ((640, 480, "bgr8"), (84, 84, "rgb8")):
            result = measure_stream(checkpoint, width, height, encoding, args.seconds)
            if not result["latencies"]:
                print(f"{width}x{height} {encoding}: no command measured")
                continue
            arrival, driver = (np.array(v) * 1000 for v in zip(*result["latencies"]))
            print(f"{width}x{height} {encoding} at 30 Hz: {result['sets_per_s']:.1f} sets/s over {len(arrival)} commands; "
                  f"image arrival -> command p50 {np.percentile(arrival, 50):.1f} ms, p99 {np.percentile(arrival, 99):.1f} ms, "
                  f"max {arrival.max():.1f} ms ({np.percentile(arrival, 50) / (act * 1000):.1f}x the bare act at p50); "
                  f"from the driver's publication p50 {np.percentile(driver, 50):.1f} ms, p99 {np.percentile(driver, 99):.1f} ms")


if __name__ == "__main__":
    main()

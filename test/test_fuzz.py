"""Every subscribing node under a hostile client (issue 16): a foreign node publishes malformed,
mis-stamped, out-of-order and stray input, unparsable bytes, bad checkpoint announcements and reset
floods into a running `configs/collect.yaml` group, at several times its step rate. Each node stays
up, rejects and counts each kind on /diagnostics (logged once), publishes nothing invalid, the bags
hold only whole, valid steps, and memory stays flat.

`SUGARL_FUZZ_S` sets how long the client runs (default 20 s; e.g. 600 for a long run).
"""
from __future__ import annotations

import math
import os
import re
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from factories import TINY
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from sugarl_msgs.msg import MotorCommand, PvmObservation, StepInfo
from sugarl_msgs.srv import Reset

from launch_run import Launch, alive, group_bags
from sugarl_ros.core import checks
from sugarl_ros.core.agents.drq import SugarlAgent
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.ingest import read_episodes
from sugarl_ros.ros import ros_io

FUZZ_S = float(os.environ.get("SUGARL_FUZZ_S", "20"))
FUZZ = "fuzz"            # frame_id of every hostile message (so the client tells its own from the graph's)
G = "/actor_0"
SIZE = 84
MODE = "reproject"       # the pvm node then takes depth and camera info too


class HostileClient(Node):
    """Publishes one hostile message every `period` s, cycling through `cases`, next to a real graph."""

    def __init__(self, context, checkpoints: Path, elsewhere: Path) -> None:
        super().__init__("hostile_client", context=context)
        self.lock = threading.Lock()
        self.real: dict[int, StepInfo] = {}          # the bridge's step infos by stamp
        self.outputs: list[PvmObservation] = []      # what the pvm node published
        self.commands: list[int] = []                # stamps the policy answered
        self.diagnostics: dict[str, dict[str, str]] = {}
        qos = ros_io.RELIABLE
        self.create_subscription(StepInfo, f"{G}/sim/step_info", self._on_info, qos)
        self.create_subscription(PvmObservation, f"{G}/pvm/observation", self._on_pvm, qos)
        self.create_subscription(MotorCommand, f"{G}/motor/command", self._on_command, ros_io.RECORDED)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos)
        self.pubs = {t: self.create_publisher(k, f"{G}/{t}", qos) for t, k in (
            ("camera/image_raw", Image), ("camera/depth", Image), ("camera/camera_info", CameraInfo),
            ("camera/pose", PoseStamped), ("sim/step_info", StepInfo), ("pvm/observation", PvmObservation))}
        self.pub_checkpoint = self.create_publisher(String, "/trainer/checkpoint", qos)
        self.reset = self.create_client(Reset, f"{G}/sim/reset")
        self.sent = Counter()
        self.hostile_stamps: set[int] = set()
        self.announced = [str(checkpoints / "missing.pt"), str(checkpoints / "truncated.pt"),
                          str(checkpoints / "foreign.pt"), str(checkpoints / "notes.txt"), str(elsewhere / "acting.pt")]

    # --- what the graph does -----------------------------------------------------------------------
    def _on_info(self, msg: StepInfo) -> None:
        if msg.header.frame_id != FUZZ:
            with self.lock:
                self.real[ros_io.from_time(msg.header.stamp)] = msg

    def _on_pvm(self, msg: PvmObservation) -> None:
        if msg.header.frame_id != FUZZ:
            with self.lock:
                self.outputs.append(msg)

    def _on_command(self, msg: MotorCommand) -> None:
        with self.lock:
            self.commands.append(ros_io.from_time(msg.header.stamp))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self.lock:
            for status in msg.status:
                self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

    def newest(self) -> tuple[int, StepInfo] | None:
        with self.lock:
            if not self.real:
                return None
            stamp = max(self.real)
            return stamp, self.real[stamp]

    # --- the hostile messages ------------------------------------------------------------------------
    def cases(self):
        """(name, action) pairs; each action publishes one hostile message given the newest real stamp."""
        def image(stamp, encoding="rgb8", width=SIZE, height=SIZE, step=None, data=None, topic="camera/image_raw"):
            msg = Image(encoding=encoding, width=width, height=height, step=width * 3 if step is None else step)
            msg.header.stamp, msg.header.frame_id = ros_io.to_time(stamp), FUZZ
            msg.data = bytes(height * msg.step) if data is None else data
            return topic, msg

        def depth(stamp, value):
            msg = ros_io.depth_to_image(np.full((SIZE, SIZE), value, np.float32), stamp, FUZZ)
            return "camera/depth", msg

        def info(stamp, k):
            msg = ros_io.camera_info(np.asarray(k, np.float64).reshape(3, 3), SIZE, SIZE, stamp, FUZZ)
            return "camera/camera_info", msg

        def pose(stamp, position=(0.0, 0.0, 1.0), quaternion=(1.0, 0.0, 0.0, 0.0)):
            msg = PoseStamped()
            msg.header.stamp, msg.header.frame_id = ros_io.to_time(stamp), FUZZ
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = position
            o = msg.pose.orientation
            o.w, o.x, o.y, o.z = quaternion
            return "camera/pose", msg

        def step_info(stamp, real: StepInfo):
            msg = StepInfo(episode_id=real.episode_id, step=real.step)   # not after the newest: another episode's
            msg.header.stamp, msg.header.frame_id = ros_io.to_time(stamp), FUZZ
            return "sim/step_info", msg

        def pvm(stamp, num_frames=3, valid=3):
            frames = np.zeros((9, SIZE, SIZE), np.uint8)
            msg = ros_io.pvm_observation(frames, MODE, [True] * valid, [np.eye(4)] * 3, [stamp] * 3, stamp, FUZZ)
            msg.num_frames = num_frames
            return "pvm/observation", msg

        k = [60.0, 0, 42, 0, 60.0, 42, 0, 0, 1]
        return [
            ("image encoding", lambda s, r: image(s + 1, encoding="mono16", step=2 * SIZE)),
            ("image step", lambda s, r: image(s + 1, step=SIZE * 3 + 16)),
            ("image zero size", lambda s, r: image(s + 1, width=0, height=0)),
            ("image data short", lambda s, r: image(s + 1, data=bytes(100))),
            ("image data long", lambda s, r: image(s + 1, data=bytes(SIZE * SIZE * 3 + 7))),
            ("image other size", lambda s, r: image(s + 1, width=32, height=32)),
            ("image stamp zero", lambda s, r: image(0)),
            ("image stamp future", lambda s, r: image(s + 10**6 * 10**9)),
            ("image out of order", lambda s, r: image(s - 10**9 + 3)),
            ("image repeated", lambda s, r: image(s)),
            ("image stray (set never completes)", lambda s, r: image(s + 2)),
            ("image unparsable bytes", lambda s, r: ("camera/image_raw", serialize_message(image(s + 1)[1])[:40])),
            ("depth nan", lambda s, r: depth(s + 3, np.nan)),
            ("depth inf", lambda s, r: depth(s + 3, np.inf)),
            ("depth negative", lambda s, r: depth(s + 3, -1.0)),
            ("camera_info k zero", lambda s, r: info(s + 4, [0.0] * 9)),
            ("camera_info k nan", lambda s, r: info(s + 4, [math.nan] + k[1:])),
            ("pose nan", lambda s, r: pose(s + 5, position=(math.nan, 0.0, 0.0))),
            ("pose not unit", lambda s, r: pose(s + 5, quaternion=(0.5, 0.1, 0.0, 0.0))),
            ("pose stray", lambda s, r: pose(s + 6)),
            ("step_info of another episode", lambda s, r: step_info(s + 7, r)),
            ("pvm arrays do not match", lambda s, r: pvm(s + 8, valid=2)),
            ("pvm wrong frame count", lambda s, r: pvm(s + 8, num_frames=1)),
        ]

    def run(self, seconds: float, period: float) -> None:
        cases, i = self.cases(), 0
        end, resets_at = time.monotonic() + seconds, time.monotonic() + seconds / 2
        while time.monotonic() < end:
            newest = self.newest()
            if newest is None:
                time.sleep(period)
                continue
            stamp, real = newest
            name, make = cases[i % len(cases)]
            topic, msg = make(stamp, real)
            self.pubs[topic].publish(msg)
            if not isinstance(msg, bytes):
                self.hostile_stamps.add(ros_io.from_time(msg.header.stamp))
            self.sent[name] += 1
            if i % 50 == 0:   # every bad checkpoint announcement in turn
                path = self.announced[(i // 50) % len(self.announced)]
                self.pub_checkpoint.publish(String(data=path))
                self.sent[f"checkpoint {Path(path).name}"] += 1
            if resets_at and time.monotonic() > resets_at:   # a flood of resets while steps run
                resets_at = 0
                for _ in range(20):
                    self.reset.call_async(Reset.Request(seed=-1))
                    time.sleep(0.01)
                self.sent["sim/reset"] += 20
            i += 1
            time.sleep(period)


def rss_kb(pid: int) -> int:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(re.search(r"VmRSS:\s+(\d+)", status).group(1))


def bad_checkpoints(folder: Path, elsewhere: Path) -> None:
    """In the run's announce_from folder: a truncated and a foreign (another model's) checkpoint and a
    file that is no checkpoint; and a good one outside it."""
    folder.mkdir(parents=True)
    elsewhere.mkdir(parents=True)
    SugarlAgent(7, SIZE, AgentConfig(**TINY), "Lift").save_acting(folder / "foreign.pt")
    ours = SugarlAgent(7, SIZE, AgentConfig(), "Lift")
    ours.save_acting(elsewhere / "acting.pt")
    data = (elsewhere / "acting.pt").read_bytes()
    (folder / "truncated.pt").write_bytes(data[: len(data) // 2])
    (folder / "notes.txt").write_text("not a checkpoint\n")


def test_every_node_survives_a_hostile_client_rejects_and_counts_each_kind_and_records_only_whole_steps(
        tmp_path, ros_context):
    checkpoints, elsewhere = tmp_path / "announced", tmp_path / "elsewhere"
    bad_checkpoints(checkpoints, elsewhere)
    client = ros_context.add(HostileClient(ros_context.context, checkpoints, elsewhere))
    sets = ("nodes.sim_bridge.parameters.horizon=60", "nodes.recorder.parameters.episodes_per_bag=2",
            f"nodes.policy_node.parameters.announce_from={checkpoints}", f"nodes.pvm_node.parameters.pvm_mode={MODE}",
            f"nodes.policy_node.parameters.pvm_mode={MODE}")
    with Launch(tmp_path / "runs", *sets) as run:
        deadline = time.monotonic() + 180
        while (client.newest() is None or len(client.real) < 20) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(client.real) >= 20, run.output()[-3000:]
        pids = {label: pid for label, pid in run.pids().items() if pid}
        calm, start = len(client.real), time.monotonic()
        time.sleep(6.0)
        rate_before = (len(client.real) - calm) / (time.monotonic() - start)
        steps_before = len(client.real)
        fuzzer = threading.Thread(target=client.run, args=(FUZZ_S, 0.004), daemon=True)
        fuzzer.start()
        time.sleep(FUZZ_S * 0.3)
        rss_early = {label: rss_kb(pid) for label, pid in pids.items()}
        fuzzer.join()
        rss_late = {label: rss_kb(pid) for label, pid in pids.items()}
        time.sleep(2.5)   # the last diagnostics
        assert {label: alive(pid) for label, pid in pids.items()} == {label: True for label in pids}, run.output()[-3000:]
        assert run.pids() == pids, "a node was restarted: it crashed"
        steps_during = len(client.real) - steps_before
        run.proc.send_signal(2)
        assert run.wait(30) == 0, run.output()[-3000:]
    sent = sum(client.sent.values())
    print(f"\nhostile messages: {sent} in {FUZZ_S:.0f} s ({sent / FUZZ_S:.0f}/s) while the graph made "
          f"{steps_during} steps ({steps_during / FUZZ_S:.1f}/s, {rate_before:.1f}/s before); by case: {dict(client.sent)}")
    # the flood costs the graph CPU (the client shares the 2 cores: measured 0.9x the calm rate on an idle
    # machine, 0.47x on a loaded one), never its steps: no stray piece holds a real set back, and no reset or bad checkpoint
    # stops the policy. A stray that held its set for the matcher's timeout leaves 0.06x (measured).
    assert steps_during / FUZZ_S > 0.2 * rate_before, (steps_during / FUZZ_S, rate_before)

    # counted by kind on /diagnostics, each kind logged once by each node
    diag = {name.rsplit("/", 1)[-1]: values for name, values in client.diagnostics.items()}
    rejected = {node: {k[len("rejected."):]: int(v) for k, v in diag[node].items() if k.startswith("rejected.")}
                for node in ("pvm_node", "policy_node", "recorder")}
    print("rejected by kind:", rejected)
    image_kinds = {"image_raw_encoding", "image_raw_step", "image_raw_empty", "image_raw_data_length",
                   "image_raw_size_changed", "image_raw_stamp_zero", "image_raw_stamp_future", "depth_values",
                   "camera_info_k", "pose_not_finite", "pose_quaternion", "step_info_other_episode"}
    assert image_kinds | {"set_incomplete"} <= set(rejected["pvm_node"]), rejected["pvm_node"]
    assert image_kinds | {"image_raw_malformed"} <= set(rejected["recorder"]), rejected["recorder"]
    assert {"pvm_shape", "pvm_mismatch", "step_info_other_episode", "checkpoint_outside_run",
            "checkpoint_unloadable"} <= set(rejected["policy_node"]), rejected["policy_node"]
    assert int(diag["recorder"]["incomplete_sets"]) > 0 and int(diag["pvm_node"]["late"]) > 0
    logged = defaultdict(Counter)
    for line in run.output().splitlines():
        found = re.search(r"\.(pvm_node|policy_node|recorder)\]: rejected: .*further '([a-z_]+)'", line)
        if found:
            logged[found.group(1)][found.group(2)] += 1
    for node, kinds in rejected.items():
        assert dict(logged[node]) == {kind: 1 for kind in kinds}, (node, dict(logged[node]), kinds)

    # nothing invalid published: every fused observation is of a real step, well formed
    real = set(client.real)
    foreign = client.hostile_stamps - real   # (the repeated stamps are real ones)
    assert client.outputs and all(ros_io.from_time(o.header.stamp) in real for o in client.outputs)
    for o in client.outputs:
        checks.check_pvm_observation("pvm/observation", o, MODE, 3)
        assert (o.frames[0].width, o.frames[0].height) == (SIZE, SIZE)
    assert set(client.commands) <= real and not set(client.commands) & foreign

    # the bags: every one readable by the trainer, whole steps of the real episodes only
    bags = group_bags(run.run_dir)
    assert len(bags) >= 2
    recorded = [o for bag in bags for e in read_episodes(bag).episodes for o in e]
    stamps = [o.stamp for o in recorded]
    assert len(stamps) == len(set(stamps)) and set(stamps) <= real and not set(stamps) & foreign
    assert len(recorded) >= 0.9 * len(real), f"{len(recorded)} of {len(real)} real steps recorded"

    # memory flat while the flood goes on
    growth = {label: rss_late[label] / rss_early[label] - 1 for label in pids}
    print("RSS kB early / late:", {label: (rss_early[label], rss_late[label]) for label in pids})
    assert max(growth.values()) < 0.10, growth

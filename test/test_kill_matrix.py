"""SIGKILL of every process of `configs/train.yaml` in turn, several times in one run, respawn on (issue
16): the composed loop container (bridge + pvm), a split-out policy, the recorder and the trainer.
Afterwards no step is duplicated or missing in the bags beyond the recorder's flush window, the
trainer's updates.csv has no duplicate or gap (episodes.csv no duplicate), the policy's agent step and the group's /clock never go
back, and Ctrl-C ends the run with no process left.

`SUGARL_KILL_ROUNDS` sets how many times each process is killed (default 2).
"""
from __future__ import annotations

import csv
import os
import signal
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sugarl_msgs.msg import StepInfo

from launch_run import REPO, Launch, alive, group_bags
from sugarl_ros.core.ingest import read_episodes
from sugarl_ros.ros import ros_io

ROUNDS = int(os.environ.get("SUGARL_KILL_ROUNDS", "2"))
TOY = {"hidden_dim": 64, "feature_dim": 32, "batch_size": 32, "learning_starts": 60, "replay_size": 5000,
       "bf16": "false"}
FLUSH_WINDOW_S = 1.5       # what a SIGKILLed recorder may lose: its last ~1 s flush period, and the kill's own moment
# The watcher times a step by its arrival here, which on a loaded machine can lag its publication (and the
# recorder's acknowledgement) past the kill. A step published after the kill cannot be lost (no recorder
# acknowledges it, so the policy waits, and the respawned recorder takes the republished set), so arrivals
# this soon after the kill count as before it.
DELIVERY_SLACK_S = 0.5


class Watcher(Node):
    """Every step info (with its arrival time), the group's /clock and the policy's agent step, in order."""

    def __init__(self, context) -> None:
        super().__init__("kill_matrix_watcher", context=context)
        self.lock = threading.Lock()
        self.infos: dict[int, float] = {}
        self.clock: list[int] = []
        self.agent_steps: list[int] = []
        self.updates: list[int] = []
        self.create_subscription(StepInfo, "/actor_0/sim/step_info", self._on_info, ros_io.RECORDED)
        self.create_subscription(Clock, "/actor_0/clock", self._on_clock, ros_io.RELIABLE)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, ros_io.RELIABLE)

    def _on_info(self, msg: StepInfo) -> None:
        with self.lock:
            self.infos.setdefault(ros_io.from_time(msg.header.stamp), time.monotonic())

    def _on_clock(self, msg: Clock) -> None:
        with self.lock:
            self.clock.append(ros_io.from_time(msg.clock))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self.lock:
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                if status.name.endswith("/actor_0/policy_node"):
                    self.agent_steps.append(int(values["agent_step"]))
                elif status.name.endswith("trainer"):
                    self.updates.append(int(values["updates"]))

    def newest_update(self) -> int:
        with self.lock:
            return self.updates[-1] if self.updates else 0

    def steps(self) -> int:
        with self.lock:
            return len(self.infos)


def test_sigkill_of_each_process_in_turn_loses_no_step_beyond_the_flush_window_and_nothing_goes_back(tmp_path, ros_context):
    watcher = ros_context.add(Watcher(ros_context.context))
    toy = [f"nodes.{node}.parameters.{k}={v}" for node in ("policy_node", "trainer") for k, v in TOY.items()]
    sets = ["nodes.sim_bridge.parameters.horizon=40", "nodes.policy_node.container=", "nodes.policy_node.respawn_delay=0.5",
            "nodes.trainer.parameters.checkpoint_every=10", "nodes.trainer.parameters.acting_every=5",
            "nodes.trainer.parameters.max_updates=100000", "nodes.trainer.respawn_delay=0.5", *toy]
    kills: list[tuple[str, float]] = []
    seen_pids: set[int] = set()
    with Launch(tmp_path / "runs", *sets, config=REPO / "configs" / "train.yaml", name="train") as run:
        labels = ("actor_0/policy_node", "actor_0/recorder", "trainer", "actor_0/loop")
        for label in labels:
            seen_pids.add(run.wait_pid(label, 180))
        deadline = time.monotonic() + 300
        while watcher.newest_update() < 5 and time.monotonic() < deadline:   # the trainer is training
            time.sleep(0.5)
        assert watcher.newest_update() >= 5, run.output()[-3000:]
        for _ in range(ROUNDS):
            for label in labels:
                pid = run.wait_pid(label, 120)
                steps, updates = watcher.steps(), watcher.newest_update()
                os.kill(pid, signal.SIGKILL)
                kills.append((label, time.monotonic()))
                seen_pids.add(run.wait_pid(label, 120, other_than=pid))
                end = time.monotonic() + 120   # the graph goes on: new steps (and updates, after a trainer kill)
                while (watcher.steps() < steps + 10 or (label == "trainer" and watcher.newest_update() <= updates)) \
                        and time.monotonic() < end:
                    time.sleep(0.2)
                assert watcher.steps() >= steps + 10, f"no steps after killing {label}:\n{run.output()[-3000:]}"
        seen_pids |= {pid for pid in run.pids().values() if pid}
        time.sleep(2.0)
        run.proc.send_signal(signal.SIGINT)
        assert run.wait(60) == 0, run.output()[-3000:]
    stopped = time.monotonic()
    assert not [pid for pid in seen_pids if alive(pid)], "a process outlived the launcher"
    log = run.output()
    assert log.count("respawning") >= len(kills), log[-3000:]

    # the bags: every one readable by the trainer (no gap inside an episode), each step once
    recorded = [o.stamp for bag in group_bags(run.run_dir) for e in read_episodes(bag).episodes for o in e]
    assert len(recorded) == len(set(recorded)), "a step was recorded twice"
    published = dict(watcher.infos)
    recorder_kills = [t for label, t in kills if label == "actor_0/recorder"]
    missing = [s for s in published if s not in set(recorded)]
    unexplained = [s for s in missing if not any(k - FLUSH_WINDOW_S <= published[s] <= k + DELIVERY_SLACK_S for k in recorder_kills)
                   and published[s] < stopped - 5.0]
    print(f"\n{len(kills)} kills, {len(published)} steps published, {len(recorded)} recorded, {len(missing)} missing "
          f"(all within {FLUSH_WINDOW_S} s before a recorder kill or at the end: {not unexplained})")
    t0 = min(published.values())
    print("kills:", [(label, round(t - t0, 1)) for label, t in kills])
    runs = []
    for stamp in sorted(missing):
        if runs and stamp - runs[-1][1] <= 100_000_000:
            runs[-1][1] = stamp
        else:
            runs.append([stamp, stamp])
    print("missing runs (stamp s, arrival s):", [(a / 1e9, b / 1e9, round(published[a] - t0, 1)) for a, b in runs])
    print("rejected/logs:", [line for line in log.splitlines() if "rejected" in line or "salvage" in line or "skipped" in line][:20])
    assert not unexplained, f"steps lost outside the recorder's flush window: {sorted(unexplained)[:10]}"

    # the trainer resumed each time: its updates are 1..N, each once
    with open(run.run_dir / "checkpoints" / "metrics" / "updates.csv") as f:
        updates = [int(row["update"]) for row in csv.DictReader(f)]
    assert updates == list(range(1, len(updates) + 1)), "updates.csv has a duplicate or a gap"
    with open(run.run_dir / "checkpoints" / "metrics" / "episodes.csv") as f:
        logged = [(row["bag"], row["episode"], row["first_step"]) for row in csv.DictReader(f)]
    assert logged and len(logged) == len(set(logged)), "episodes.csv logs an episode twice"
    assert len(updates) >= 10

    # nothing went back: the policy's agent step (across its respawns) and the group's /clock
    assert watcher.agent_steps == sorted(watcher.agent_steps) and watcher.agent_steps[-1] > 0
    assert watcher.clock == sorted(watcher.clock), "/actor_0/clock went back (a respawned bridge restarted it)"

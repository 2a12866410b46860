"""trainer: learns its agent family (`agent_family`, sugarl_ros.core.agents: SUGARL-DrQ, SUGARL-DQN) on
its backend's bags (`backend`) from finished bags and announces its checkpoints.

It needs no graph: `trainer --params-file F` trains on the bags of `bag_dirs` alone. In a graph
(`watch: true`) it picks up bags as recorders finish them, trains on the paper's schedule, and
announces every checkpoint on `/trainer/checkpoint`, from which every policy hot-reloads. The work
is `TrainerCore` (sugarl_ros/core/trainer.py); this shell runs it on a timer in slices of about a
second so announcements and shutdown stay responsive, shows a progress bar on a terminal, and logs
through the ROS logger. It exits by itself once an offline run has done its updates, after the last
checkpoint and `metrics/learning_curves.png` are written (also on Ctrl-C).

Subscribes: nothing.
Publishes: /trainer/checkpoint (std_msgs/String, absolute path of each new checkpoint and of the acting
    weights written every `acting_every` updates), /trainer/due
    (std_msgs/UInt32, the updates it owes on the paper's schedule: policies with max_due_updates wait on it),
    /diagnostics.
Parameters: the fields of sugarl_ros.core.trainer.TrainerConfig (config/trainer.yaml).
"""
from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String, UInt32
from tqdm import tqdm

from sugarl_ros.core.trainer import TrainerConfig, TrainerCore
from sugarl_ros.ros import ros_io
from sugarl_ros.ros.node_main import run_node
from sugarl_ros.ros.parameters import declare_config


class TrainerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("trainer", **kwargs)
        self.config: TrainerConfig = declare_config(self, TrainerConfig)
        self.core = TrainerCore(self.config, log=self.get_logger().info)
        qos = ros_io.RELIABLE
        self.pub = self.create_publisher(String, self.config.checkpoint_topic, qos)
        self.pub_due = self.create_publisher(UInt32, self.config.due_topic, qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos)
        self.progress = tqdm(desc="updates", unit="upd", disable=None, initial=self.core.resumed_updates,
                             total=self.config.max_updates or None, dynamic_ncols=True)
        self._scanned = -1e9
        self._logged_updates = self.core.resumed_updates
        self._closed = False
        self.failures = 0
        ros_io.wall_timer(self, 0.05, self._work)
        ros_io.wall_timer(self, 1.0, self._publish_diagnostics)
        self.get_logger().info(f"training from {list(self.config.bag_dirs)} into {self.config.checkpoint_dir}"
                               f"{' (watching for new bags)' if self.config.watch else ''}")

    def _work(self) -> None:
        try:
            self._step()
        except ExternalShutdownException:
            raise
        except Exception as exc:   # a failing update or bag must not crash-loop a respawning trainer
            self.failures += 1
            self.get_logger().error(f"training step failed ({self.failures} so far): {type(exc).__name__}: {exc}")
            if self.failures >= 3:
                self.get_logger().fatal("three failures in a row: stopping (the last checkpoint stays as it is)")
                self._finish()
                raise ExternalShutdownException() from exc

    def _step(self) -> None:
        now = time.monotonic()
        if now - self._scanned >= self.config.watch_period:
            self._scanned = now
            self.core.scan()
        before = self.core.agent.updates if self.core.agent else 0
        for path in self.core.train(budget_s=1.0):
            self._announce(path)
        done = (self.core.agent.updates if self.core.agent else 0) - before
        # done: owes nothing (a respawned finished trainer must not hold the policies back)
        self.pub_due.publish(UInt32(data=0 if self.core.finished else min(self.core.behind(), 2**32 - 1)))
        self.progress.update(done)
        if self.core.agent and self.core.agent.updates - self._logged_updates >= self.config.checkpoint_every:
            self._logged_updates = self.core.agent.updates
            self.get_logger().info(f"update {self.core.agent.updates}, agent step {self.core.agent.step}, "
                                   f"replay {len(self.core.replay)}")
        self.failures = 0
        if self.core.finished:
            self._finish()
            raise ExternalShutdownException()

    def _announce(self, path) -> None:
        self.pub.publish(String(data=str(path.resolve())))
        log = self.get_logger().debug if path == self.core.acting else self.get_logger().info   # acting: every few s
        log(f"checkpoint {path.resolve()} (update {self.core.agent.updates})")

    def _finish(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.progress.close()
        if self.core.agent is not None and self.core.agent.updates:
            if self.core.saved_updates != self.core.agent.updates and (path := self.core.save()) is not None:
                self._announce(path)
            plot = self.core.plot()
            if plot:
                self.get_logger().info(f"learning curves: {plot}")
        skipped = {p: r for p, r in self.core.seen.items() if r}
        self.get_logger().info(f"{len(self.core.seen) - len(skipped)} bags trained on, {len(skipped)} skipped, "
                               f"{self.core.agent.updates if self.core.agent else 0} updates")
        self.core.close()

    def _publish_diagnostics(self) -> None:
        agent = self.core.agent
        values = {"updates": agent.updates if agent else 0, "agent_step": self.core.transitions,
                  "replay": len(self.core.replay) if self.core.replay else 0,
                  "bags": sum(1 for r in self.core.seen.values() if not r),
                  "bags_skipped": sum(1 for r in self.core.seen.values() if r), "due": self.core.behind(),
                  "metric_rows_lost": self.core.metrics.lost}
        ros_io.publish_diagnostics(self, self.pub_diag, "training", values)

    def destroy_node(self) -> None:
        self._finish()
        super().destroy_node()


NODE = TrainerNode   # what `sugarl_ros.ros.container` composes


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `trainer` executable."""
    return run_node(TrainerNode, "trainer", argv)


if __name__ == "__main__":
    sys.exit(main())

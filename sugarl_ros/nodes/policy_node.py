"""policy_node: the agent answering each observation with a sensory command and a motor command.

For every PVM observation (matched by stamp with its sim/step_info) it acts once (`PolicyCore`) and
publishes the sensory action, then motor/command stamped with the observation's stamp, which makes
the bridge step. The sensory action goes out as the backend's spec says (`BackendSpec.sensory_command`:
a camera Twist on camera/cmd_vel, or a foveal crop's grid cell on camera/cell), the motor action as
motor/command's values (a discrete action: its index as the one value).
It does not answer an episode's last observation (the bridge starts the next episode by itself), an
observation it already answered, or anything while motor/command has fewer than
`min_command_subscribers` subscribers (so a recorder that is not up yet misses no step) or, with
`max_due_updates` >= 0, while the trainer owes more updates than that (collecting and training then
alternate on the paper's schedule of one update per `update_every` agent steps; past `learning_starts`
also until the trainer has been heard, `trainer_hold`).

In `deploy` mode (a real camera behind the camera adapter) the checkpoint is loaded and checked at start
(`PolicyCore.deploy`); one that does not fit (another agent family, image size or PVM) is named on the log
and /diagnostics, and the node stays up answering nothing, so the command output holds its safe command.
Without `motor_topic` the motor action is not published (a camera-only rig).

Checkpoints: `checkpoint` is loaded before the first action; a path announced on `checkpoint_topic`
(or, with `watch_checkpoint`, a rewrite of the file in use) is loaded before the next action, so no
step is lost; a bad checkpoint is reported and the previous weights go on acting. Announcements of a
path outside `announce_from` (by default the directory of `checkpoint`) are refused.

Bad input (`core.checks`: stamps, a PVM observation whose arrays do not match its fields or the agent's
mode and frame count, step infos that go back, checkpoints outside the run or that cannot be loaded)
is rejected and counted by kind on /diagnostics, the first of each kind logged; nothing is answered
from it.

Subscribes: pvm/observation (sugarl_msgs/PvmObservation), sim/step_info, /trainer/checkpoint (std_msgs/String),
    /trainer/due (std_msgs/UInt32), and `recorded_topic` (std_msgs/Header) when set: an observation is then
    answered only once the recorder has taken it (a dead recorder holds the graph instead of losing steps).
Publishes: policy/status (std_msgs/String, latched: why it holds an observation back on purpose, '' while it
    acts), the backend's sensory command topics (camera/cmd_vel: geometry_msgs/Twist; camera/cell:
    std_msgs/UInt16), `motor_topic` (sugarl_msgs/MotorCommand; motor/command, '' : none), /diagnostics.
Parameters: the fields of sugarl_ros.core.policy.PolicyConfig (config/policy_node.yaml).
"""
from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import Header, String, UInt32
from sugarl_msgs.msg import MotorCommand, PvmObservation, StepInfo

from sugarl_ros.core import checks
from sugarl_ros.core.checkpoints import CheckpointError
from sugarl_ros.core.checks import InputRejected, StepOrder
from sugarl_ros.core.policy import PolicyConfig, PolicyCore, trainer_hold
from sugarl_ros.core.stepsync import DROPPED, NEW, StampMatcher
from sugarl_ros.ros import ros_io
from sugarl_ros.ros.node_main import run_node
from sugarl_ros.ros.parameters import declare_config


class PolicyNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("policy_node", **kwargs)
        self.config: PolicyConfig = declare_config(self, PolicyConfig)
        self.core = PolicyCore(self.config)
        self.recorded = self.config.recorded_topic
        topics = ("pvm/observation", "sim/step_info") + ((self.recorded,) if self.recorded else ())
        self.matcher = StampMatcher(topics, timeout=5.0, last_topic="pvm/observation")
        self.waiting: tuple[int, PvmObservation, StepInfo] | None = None   # an observation held back (no subscribers)
        self.actions = 0
        self.skipped_last = 0
        self.errors = 0
        self.order = StepOrder()
        self._wait_logged = 0.0

        qos = ros_io.RELIABLE
        self.sensory_topics = self.config.sensory_topics
        self.pub_sensory = {topic: self.create_publisher(ros_io.SENSORY_MESSAGES[kind], topic, ros_io.RECORDED)
                            for topic, kind in self.sensory_topics.items()}
        self.pub_motor = self.create_publisher(MotorCommand, self.config.motor_topic, ros_io.RECORDED) \
            if self.config.motor_topic else None
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos)
        self.pub_status = self.create_publisher(String, "policy/status", ros_io.LATCHED)   # why it holds back ('' : acting)
        self._status: str | None = None
        inputs = (("pvm/observation", PvmObservation), ("sim/step_info", StepInfo)) + \
            (((self.recorded, Header),) if self.recorded else ())
        self.inputs = {topic: self.create_subscription(kind, topic, lambda m, t=topic: self._on_piece(t, m), qos)
                       for topic, kind in inputs}
        self.create_subscription(String, self.config.checkpoint_topic, self._on_checkpoint, qos)
        self.create_subscription(UInt32, self.config.due_topic, self._on_due, qos)
        self.trainer_due, self._due_at = 0, None   # the trainer's last /trainer/due, and when it came
        ros_io.wall_timer(self, 0.2, self._on_timer)
        ros_io.wall_timer(self, 1.0, self._publish_diagnostics)
        start = f", checkpoint {self.config.checkpoint}" if self.config.checkpoint else ", fresh weights"
        self.get_logger().info(f"{self.config.mode} mode, {self.config.family.title} on {self.config.backend_name}, "
                               f"sensory policy {self.config.agent.sensory_policy}, agent step {self.core.step}{start}")
        self.refused = ""   # deploy mode: why the checkpoint does not fit ('' : it does)
        if self.config.mode == "deploy":
            try:
                self.get_logger().info(self.core.deploy())
            except (CheckpointError, OSError, ValueError) as exc:
                self.refused = str(exc)
                self.get_logger().error(f"refused: {exc}; no observation is answered")

    # --- inputs -----------------------------------------------------------------------------------
    def _on_checkpoint(self, msg: String) -> None:
        try:
            self.core.announce(msg.data)
        except InputRejected as exc:
            ros_io.log_rejection(self, self.core.rejections, exc)
            return
        self.get_logger().debug(f"checkpoint announced: {msg.data}")

    def _on_due(self, msg: UInt32) -> None:
        self.trainer_due, self._due_at = int(msg.data), time.monotonic()
        if self.waiting is not None and not self._held_back():
            self._answer(*self.waiting)

    def _held_back(self) -> str:
        """Why the next observation must wait ('' : it need not)."""
        subscribers = self.pub_motor.get_subscription_count() if self.pub_motor is not None else 0
        if self.refused:
            return f"the checkpoint is refused: {self.refused}"
        if subscribers < self.config.min_command_subscribers:
            return f"motor/command has {subscribers} of {self.config.min_command_subscribers} subscribers (bridge, recorder)"
        return trainer_hold(self.config, self.core.step, self.trainer_due, self._due_at, time.monotonic())

    def _on_piece(self, topic: str, msg) -> None:
        for piece_topic, piece in ros_io.with_rest_of_set(topic, msg, self.inputs):
            try:
                self._check(piece_topic, piece)
            except InputRejected as exc:
                ros_io.log_rejection(self, self.core.rejections, exc)
                continue
            self._add(piece_topic, piece)

    def _check(self, topic: str, msg) -> None:
        stamp = self._stamp(topic, msg)
        checks.check_stamp(topic, stamp, self.get_clock().now().nanoseconds)
        if topic == self.recorded:
            return
        if topic == "pvm/observation":
            checks.check_pvm_observation(topic, msg, self.config.agent.pvm_mode, self.config.agent.frame_stack)
        else:
            self.order.check(topic, msg, stamp)

    def _add(self, topic: str, msg) -> None:
        self._on_events(self.matcher.add(topic, self._stamp(topic, msg), msg, time.monotonic()))

    def _stamp(self, topic: str, msg) -> int:
        return ros_io.from_time(msg.stamp if topic == self.recorded else msg.header.stamp)   # the ack is a Header

    def _on_events(self, events) -> None:
        for kind, stamp, pieces in events:
            if kind == NEW:   # a repeat was answered already (or skipped as an episode's last)
                self._answer(stamp, pieces["pvm/observation"], pieces["sim/step_info"])
            elif kind == DROPPED:
                ros_io.log_rejection(self, self.core.rejections, InputRejected(
                    "observation_incomplete", f"observation {stamp} ns never completed (no {pieces}): not answered"))

    def _on_timer(self) -> None:
        dropped, events = self.matcher.expire(time.monotonic())
        self._on_events([(DROPPED, stamp, missing) for stamp, missing in dropped])
        self._on_events(events)   # complete observations that waited behind the dropped one
        self.core.checkpoint_changed()
        if self.waiting is not None:
            self._answer(*self.waiting)

    # --- acting -------------------------------------------------------------------------------------
    def _answer(self, stamp: int, obs_msg: PvmObservation, info: StepInfo) -> None:
        self.order.taken(info.episode_id, info.step, stamp)
        if info.terminated or info.truncated:
            self.skipped_last += 1     # the bridge resets by itself; a command would be stale
            return
        reason = self._held_back()
        self._say_status(reason)
        if reason:
            self.waiting = (stamp, obs_msg, info)
            now = time.monotonic()
            if now - self._wait_logged > 5.0:
                self._wait_logged = now
                self.get_logger().info(f"waiting: {reason}")
            return
        self.waiting = None
        try:
            obs = ros_io.pvm_observation_to_numpy(obs_msg)
            motor, sensory, log = self.core.act(stamp, obs, int(info.step))
        except Exception as exc:   # a malformed observation or a failing network: reported, the node goes on
            self._error(f"observation {stamp} ns not answered: {type(exc).__name__}: {exc}")
            return
        if not (np.all(np.isfinite(motor)) and np.all(np.isfinite(sensory))):
            self._error(f"observation {stamp} ns not answered: the agent's action is not finite (a diverged checkpoint?)")
            return
        for line in log:
            self.get_logger().info(line)
        self._publish_sensory(sensory)
        if self.pub_motor is not None:
            command = MotorCommand(action=[float(v) for v in motor])
            command.header.stamp = obs_msg.header.stamp
            self.pub_motor.publish(command)
        self.actions += 1

    def _say_status(self, reason: str) -> None:
        """policy/status, when it changes: why the policy holds an observation back on purpose ('' : it acts),
        so a waiting bridge can tell a deliberate pause from a missing policy."""
        if reason != self._status:
            self._status = reason
            self.pub_status.publish(String(data=reason))

    def _publish_sensory(self, sensory: np.ndarray) -> None:
        topic, payload = self.config.sensory_command(sensory)
        self.pub_sensory[topic].publish(ros_io.sensory_message(self.sensory_topics[topic], payload))

    def _error(self, message: str) -> None:
        self.errors += 1
        if self.errors <= 5 or self.errors % 100 == 0:
            self.get_logger().error(f"{message} ({self.errors} errors so far)")

    def _publish_diagnostics(self) -> None:
        values = {"mode": self.config.mode, "agent_step": self.core.step, "actions": self.actions,
                  "checkpoint": self.core.checkpoint or "(fresh weights)", "skipped_last_observations": self.skipped_last,
                  "errors": self.errors, "incomplete": self.matcher.counters.incomplete,
                  "waiting_for_subscribers": self.waiting is not None, "refused": self.refused, **self.core.rejections.values()}
        ros_io.publish_diagnostics(self, self.pub_diag, f"{self.config.mode} policy" + (" (checkpoint refused)" if self.refused else ""),
                                   values, warn=bool(self.errors or self.core.rejections.total), error=bool(self.refused))


NODE = PolicyNode   # what `sugarl_ros.ros.container` composes


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `policy_node` executable."""
    return run_node(PolicyNode, "policy_node", argv)


if __name__ == "__main__":
    sys.exit(main())

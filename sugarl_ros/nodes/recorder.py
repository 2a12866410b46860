"""recorder: writes every raw stream of one actor group into rotating rosbag2 bags.

It subscribes raw (the CDR bytes are written unchanged, as rosbag2 does) to DESIGN.md's streams and
hands them to `EpisodeRecorder` (which bag, once per stamp, log time = sim stamp). Bags rotate every
`episodes_per_bag` episodes into `<bag_dir>/bag_NNNN` (finished: closed, metadata written, renamed out
of `<bag_dir>/in_progress/`); what is written is flushed to disk about once a second, so a SIGKILL
loses at most about the last second. At start, bags a killed recorder left in `in_progress/` are
salvaged (or reported, named, when nothing in them is readable).

It subscribes to motor/command last, once its first complete observation set has arrived: a
policy that waits for the recorder among motor/command's subscribers (`min_command_subscribers`)
thus never steps before the recorder can see the step.

Every message is checked before it is recorded (`core.checks`: it deserialises, its stamp, image
fields and size, depth values, K, quaternion, step info order); a bad one is rejected and counted by
kind on /diagnostics (the first of each kind logged) and never reaches a bag, and only whole
observation sets are written (`EpisodeRecorder`), so a foreign node cannot spoil a bag. A bag that
cannot be written (a full or read-only disk) stops the recording with one error; see
`core/recording.py`.

Subscribes: camera/image_raw, camera/depth, camera/camera_info, camera/pose, sim/step_info,
    camera/cmd_vel, motor/command, sim/description (latched: what made the bags) (all raw).
Publishes: recorder/recorded (std_msgs/Header: the stamp of each observation set taken, again when the
    bridge republishes it; a policy with `recorded_topic` answers a step only once it is here, so a
    killed recorder loses at most its last flush period, never the steps before its death is noticed),
    /diagnostics.
Parameters: the fields of sugarl_ros.core.recording.RecorderConfig (config/recorder.yaml).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header, String
from sugarl_msgs.msg import MotorCommand, StepInfo

from sugarl_ros.core import checks
from sugarl_ros.core.bags import DESCRIPTION, UNSTAMPED, BagError, salvage, unfinished_bags
from sugarl_ros.core.checks import InputRejected, Rejections
from sugarl_ros.core.ingest import parse_description
from sugarl_ros.core.recording import EpisodeRecorder, RecorderConfig
from sugarl_ros.ros import ros_io
from sugarl_ros.ros.node_main import run_node
from sugarl_ros.ros.parameters import declare_config

TYPES = {"camera/image_raw": Image, "camera/depth": Image, "camera/camera_info": CameraInfo,
         "camera/pose": PoseStamped, "sim/step_info": StepInfo, "camera/cmd_vel": Twist, "motor/command": MotorCommand,
         DESCRIPTION: String}


class RecorderNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("recorder", **kwargs)
        self.config: RecorderConfig = declare_config(self, RecorderConfig)
        for partial in unfinished_bags(self.config.bag_dir):
            try:
                report = salvage(partial)
            except BagError as exc:
                self.get_logger().error(f"cannot salvage {partial}: {exc}")
                continue
            (self.get_logger().warning if report.bag is not None else self.get_logger().error)(report.describe())
        topics = self.config.topic_list
        names = {t: self.resolve_topic_name(t) for t in topics}
        self.recorder = EpisodeRecorder(self.config.bag_dir, names, self.config.episodes_per_bag, self.config.max_episodes,
                                        self.config.storage, self.config.compression, topics=topics)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", ros_io.RELIABLE)
        self.pub_recorded = self.create_publisher(Header, "recorder/recorded", ros_io.RELIABLE)
        self._said_error = False
        self.rejections = Rejections()
        self.image_size: tuple[int, int] | None = None   # (w, h) of the first image recorded
        self.subscriptions_by_topic = {}
        for topic in topics:   # in this order: an executor takes ready ones in creation order
            if topic != "motor/command":
                self._subscribe(topic)
        ros_io.wall_timer(self, 1.0, self._on_timer)
        self.get_logger().info(f"recording {len(topics)} streams into {self.config.bag_dir} "
                               f"({self.config.storage}, {self.config.episodes_per_bag} episodes per bag)")

    def _subscribe(self, topic: str) -> None:
        qos = ros_io.LATCHED if topic == DESCRIPTION else ros_io.RECORDED   # published once, before we may have joined
        self.subscriptions_by_topic[topic] = self.create_subscription(
            TYPES[topic], topic, lambda raw, t=topic: self._on_raw(t, raw), qos, raw=True)

    def _on_raw(self, topic: str, raw: bytes) -> None:
        try:
            msg = self._check(topic, raw)
        except InputRejected as exc:
            ros_io.log_rejection(self, self.rejections, exc)
            return
        info = (msg.episode_id, msg.step, msg.terminated or msg.truncated) if topic == "sim/step_info" else None
        try:
            self.recorder.on_message(topic, raw, time.monotonic(), info)
        except (BagError, ValueError) as exc:
            self.get_logger().error(f"{topic}: {exc}")
        for stamp in self.recorder.acks:
            self.pub_recorded.publish(Header(stamp=ros_io.to_time(stamp)))
        self.recorder.acks.clear()
        self._say_state()
        if "motor/command" not in self.subscriptions_by_topic and "motor/command" in self.recorder.topics \
                and self.recorder.ready:
            self._subscribe("motor/command")   # ready: the first observation set is in
        self._finish_if_done()

    def _on_timer(self) -> None:
        try:
            self.recorder.tick(time.monotonic())
        except BagError as exc:
            self.get_logger().error(str(exc))
        self._say_state()
        self._publish_diagnostics()
        self._finish_if_done()

    def _check(self, topic: str, raw: bytes):
        """The message of `raw` if it may be recorded (`core.checks`), else InputRejected."""
        try:
            msg = deserialize_message(raw, TYPES[topic])
        except Exception as exc:   # rclpy raises several types for bytes that are not this message
            raise InputRejected(f"{topic.rsplit('/', 1)[-1]}_malformed", f"{topic}: not a {TYPES[topic].__name__} "
                                                                        f"({type(exc).__name__}: {exc})") from exc
        if topic == DESCRIPTION:
            try:
                parse_description(msg.data, Path(topic))
            except BagError as exc:
                raise InputRejected("description_malformed", str(exc).removeprefix(f"bag {topic}: ")) from None
            return msg
        if topic not in UNSTAMPED:
            checks.check_piece(topic, msg, self.get_clock().now().nanoseconds, self.image_size, self.recorder.order)
        if topic == "camera/image_raw" and self.image_size is None:
            self.image_size = (msg.width, msg.height)
        return msg

    def _say_state(self) -> None:
        """Log once that recording stopped (a bag could not be written) and when it goes on again."""
        if self.recorder.error and not self._said_error:
            self._said_error = True
            self.get_logger().error(f"recording stopped: {self.recorder.error}. The graph keeps stepping; what it "
                                    "publishes is counted as not_recorded until a later episode gets a writable bag")
        if self.recorder.resumed:
            self.get_logger().warning(self.recorder.resumed)
            self.recorder.resumed, self._said_error = "", False

    def _finish_if_done(self) -> None:
        if self.recorder.done:
            for path in self.recorder.finished:
                self.get_logger().info(f"finished bag {path}")
            self.get_logger().info(f"{self.recorder.counters.episodes_ended} episodes recorded (max_episodes): exiting")
            raise ExternalShutdownException()

    def _publish_diagnostics(self) -> None:
        c = self.recorder.counters
        values = {"written": c.written, "repeats_skipped": c.repeats, "bags_finished": c.bags_finished,
                  "episodes_ended": c.episodes_ended, "waiting_for_step_info": c.waiting,
                  "not_recorded": c.not_recorded, "write_errors": c.write_errors, "incomplete_sets": c.incomplete,
                  **self.rejections.values()}
        values.update({f"written.{t}": n for t, n in c.by_topic.items()})
        error = self.recorder.error
        ros_io.publish_diagnostics(self, self.pub_diag, f"stopped: {error}" if error else "recording", values,
                                   error=bool(error))

    def destroy_node(self) -> None:
        try:
            if not self.recorder.done:
                for path in self.recorder.close():
                    self.get_logger().info(f"finished bag {path}")
        except BagError as exc:
            self.get_logger().error(str(exc))
        super().destroy_node()


NODE = RecorderNode   # what `sugarl_ros.ros.container` composes


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `recorder` executable."""
    return run_node(RecorderNode, "recorder", argv)


if __name__ == "__main__":
    sys.exit(main())

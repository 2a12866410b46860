"""camera_adapter: a live camera as the stack's observation contract, in place of the sim bridge.

At `rate_hz` (the first image of each 1/rate_hz slot, at once: `core.camera_input.RateSlots`) it takes an
image of the camera driver (any of `core.camera_input.ENCODINGS`), centre-crops it to the agent's aspect
ratio, resizes it to `image_width` x `image_height` and publishes an observation set with one stamp: the
image (rgb8), the camera's pose, K scaled to the new size (where the driver publishes camera_info), depth
(where a depth topic is given) and a sim/step_info with reward 0 (an episode that never ends unless
`episode_s` is set) whose sensory_action and camera_delta are the camera's motion since the last set as the
pose source measured it (`camera_input.measured_motion`: zeros with a fixed pose, which sees none); the
set that ends an episode (truncated) is followed at once by the next episode's first, of the same image. The
stamp is this node's clock at publication (wall time, or /clock with use_sim_time where the source is a
simulator); the driver's own stamp is kept on /diagnostics as the latency. Images
after the first of their slot (a faster camera) are dropped and counted, never queued; those the driver
published that never came (overwritten in the newest-only reader while the node worked, or lost on the way)
are counted as missed, by the driver's publication sequence numbers; when images stop
for `stale_after_s`, that is said once, and sets resume with them.

The pose: `fixed` (parameters), the newest PoseStamped (`pose`), or a pan-tilt unit's JointState angles on
a fixed mount (`joints`). Bad input (an encoding it does not read, an image whose size changes
mid-stream, fields that do not fit the data, NaN joint states or poses) is rejected and counted by kind on
/diagnostics, the first of each kind logged, and the node goes on with the last good values.

Subscribes: `image_topic` (sensor_msgs/Image), `camera_info_topic`, `depth_topic`, and `pose_topic`
    (geometry_msgs/PoseStamped) or `joint_state_topic` (sensor_msgs/JointState) by `pose_source`.
Publishes: camera/image_raw, camera/pose, camera/camera_info (with a camera_info source), camera/depth (with
    a depth source), sim/step_info, /diagnostics.
Parameters: the fields of sugarl_ros.core.camera_input.AdapterConfig (config/camera_adapter.yaml).
"""
from __future__ import annotations

import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, JointState
from sugarl_msgs.msg import StepInfo

from sugarl_ros.core import camera_input, checks
from sugarl_ros.core.camera_input import AdapterConfig, EpisodeClock, RateSlots
from sugarl_ros.core.checks import InputRejected, Rejections
from sugarl_ros.ros import ros_io
from sugarl_ros.ros.node_main import run_node
from sugarl_ros.ros.parameters import declare_config


class CameraAdapter(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("camera_adapter", **kwargs)
        self.config: AdapterConfig = declare_config(self, AdapterConfig)
        cfg = self.config
        self.slots = RateSlots(cfg.period)
        self.depth: Image | None = None
        self.k_source: np.ndarray | None = None
        self.source_size: tuple[int, int] | None = None   # (w, h) of the first image taken: later ones must match
        self.pose = camera_input.fixed_pose(cfg.fixed_xyz, cfg.fixed_rpy_deg) if cfg.pose_source == "fixed" else None
        self.clock = EpisodeClock(cfg.episode_s)
        self.rejections = Rejections()
        self.published = 0
        self.last_stamp = 0   # of the last set published
        self.last_pose: np.ndarray | None = None   # the pose of the last set published (its step's motion starts there)
        self.latency_ms = float("nan")   # this node's clock at publication minus the driver's stamp of the image
        self.stale_said = False

        out = ros_io.RELIABLE
        self.pub_image = self.create_publisher(Image, "camera/image_raw", out)
        self.pub_pose = self.create_publisher(PoseStamped, "camera/pose", out)
        self.pub_step = self.create_publisher(StepInfo, "sim/step_info", out)
        self.pub_info = self.create_publisher(CameraInfo, "camera/camera_info", out) if cfg.camera_info_topic else None
        self.pub_depth = self.create_publisher(Image, "camera/depth", out) if cfg.depth_topic else None
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", out)
        sensor = ros_io.SENSOR   # best effort, newest only: matches any driver's QoS and never queues
        # the images: newest only, reliable unless the driver sends best effort (a best-effort reader loses every
        # image one of whose many fragments is lost: large frames on a busy machine)
        self.create_subscription(Image, cfg.image_topic, self._on_image, ros_io.NEWEST if cfg.image_qos == "reliable" else sensor)
        if cfg.camera_info_topic:
            self.create_subscription(CameraInfo, cfg.camera_info_topic, self._on_camera_info, sensor)
        if cfg.depth_topic:
            self.create_subscription(Image, cfg.depth_topic, self._on_depth, sensor)
        if cfg.pose_source == "pose":
            self.create_subscription(PoseStamped, cfg.pose_topic, self._on_pose, sensor)
        elif cfg.pose_source == "joints":
            self.create_subscription(JointState, cfg.joint_state_topic, self._on_joints, sensor)
        ros_io.wall_timer(self, min(cfg.stale_after_s, 1.0), self._check_stale)
        ros_io.wall_timer(self, 1.0, self._publish_diagnostics)
        self.get_logger().info(f"{cfg.image_topic} -> camera/image_raw {cfg.image_width}x{cfg.image_height} at "
                               f"{cfg.rate_hz:g} Hz, pose from {cfg.pose_source}")

    # --- inputs: an image makes a set when it is the first of its slot; the rest are kept as they come -----
    def _on_image(self, msg: Image, info) -> None:   # two parameters: rclpy passes the message info
        if self.slots.offer(self._now(), info.get("publication_sequence_number")):
            self._make_set(msg)

    def _now(self) -> float:
        """This node's clock in s (wall time, or /clock with use_sim_time)."""
        return self.get_clock().now().nanoseconds / 1e9

    def _on_camera_info(self, msg: CameraInfo) -> None:
        self._guard(lambda: setattr(self, "k_source", checks.check_camera_info(self.config.camera_info_topic, msg)))

    def _on_depth(self, msg: Image) -> None:
        self.depth = msg

    def _on_pose(self, msg: PoseStamped) -> None:
        def take() -> None:
            checks.check_pose(self.config.pose_topic, msg.pose)
            self.pose = ros_io.pose_to_matrix(msg.pose)
        self._guard(take)

    def _on_joints(self, msg: JointState) -> None:
        cfg = self.config

        def take() -> None:
            pan, tilt = camera_input.joint_angles(msg.name, msg.position, cfg.pan_joint, cfg.tilt_joint)
            self.pose = camera_input.pan_tilt_pose(pan, tilt, cfg.mount_xyz, cfg.mount_rpy_deg)
        self._guard(take)

    def _guard(self, take) -> bool:
        try:
            take()
            return True
        except InputRejected as exc:
            ros_io.log_rejection(self, self.rejections, exc)
            return False

    # --- the fixed-rate output ----------------------------------------------------------------------
    def _make_set(self, msg: Image) -> None:
        if self.pose is None:
            ros_io.log_rejection(self, self.rejections, InputRejected(
                "pose_missing", f"no pose yet from {self.config.pose_source} ({self._pose_topic}): no observation set"))
            return
        try:
            rgb = self._convert(msg)
        except InputRejected as exc:
            ros_io.log_rejection(self, self.rejections, exc)
            return
        self._publish(rgb, msg)

    @property
    def _pose_topic(self) -> str:
        return self.config.pose_topic if self.config.pose_source == "pose" else self.config.joint_state_topic

    def _convert(self, msg: Image) -> np.ndarray:
        size = (msg.width, msg.height)
        if self.source_size not in (None, size):
            raise InputRejected("image_size_changed", f"{self.config.image_topic}: {size[0]}x{size[1]}, the first image was "
                                                      f"{self.source_size[0]}x{self.source_size[1]}")
        try:
            rgb = camera_input.agent_image(msg.data, msg.encoding, msg.width, msg.height, msg.step, self.config.size)
        except InputRejected as exc:
            raise InputRejected(exc.kind, f"{self.config.image_topic}: {exc}") from None
        self.source_size = size
        return rgb

    def _publish(self, rgb: np.ndarray, source: Image) -> None:
        """One observation set of this image; where it ends an episode (truncated), the next episode's first
        set of the same image at once, as a simulator's reset follows its last observation: the policy skips
        the truncated set, and answers the new one without a period's gap."""
        if self._publish_set(rgb, source):
            self._publish_set(rgb, source)

    def _publish_set(self, rgb: np.ndarray, source: Image) -> bool:
        """Publish one set; whether it was truncated."""
        cfg = self.config
        stamp = max(self.get_clock().now().nanoseconds, self.last_stamp + 1)
        episode, step, truncated = self.clock.next(stamp / 1e9)
        if self.pub_info is not None and self.k_source is not None:
            k = camera_input.scale_intrinsics(self.k_source, source.width, source.height, cfg.size)
            self.pub_info.publish(ros_io.camera_info(k, cfg.image_width, cfg.image_height, stamp))
        if self.pub_depth is not None and self.depth is not None:
            try:
                d = self.depth
                depth = camera_input.decode_depth(d.data, d.encoding, d.width, d.height, d.step)
                self.pub_depth.publish(ros_io.depth_to_image(camera_input.crop_resize(depth, cfg.size, nearest=True), stamp))
            except InputRejected as exc:
                ros_io.log_rejection(self, self.rejections, InputRejected(exc.kind, f"{cfg.depth_topic}: {exc}"))
        self.pub_pose.publish(ros_io.pose_stamped(self.pose, stamp))
        self.pub_image.publish(ros_io.rgb_to_image(rgb, stamp))
        info = StepInfo(episode_id=episode, step=step, reward=0.0, terminated=False, truncated=truncated, success=False)
        if step > 0 and self.last_pose is not None:   # an episode's first observation took no step
            action, delta = camera_input.measured_motion(self.last_pose, self.pose, cfg.limits)
            info.sensory_action, info.camera_delta = action.astype(np.float32), delta
        self.last_pose = self.pose.copy()
        info.header.stamp = ros_io.to_time(stamp)
        self.pub_step.publish(info)
        self.published += 1
        self.last_stamp = stamp
        self.latency_ms = (stamp - checks.stamp_ns(source.header.stamp)) / 1e6
        if self.stale_said:
            self.stale_said = False
            self.get_logger().info(f"images again from {cfg.image_topic}: observation sets resume")
        return truncated

    def _check_stale(self) -> None:
        age = self.slots.age(self._now())
        if age > self.config.stale_after_s and not self.stale_said:
            self.stale_said = True
            what = "no image yet" if age == float("inf") else f"the newest image is {age:.2f} s old"
            self.get_logger().warning(f"{self.config.image_topic}: {what} (stale_after_s {self.config.stale_after_s}): "
                                      "no observation sets until images come")

    def _publish_diagnostics(self) -> None:
        f = self.slots
        values = {"published": self.published, "received": f.received, "used": f.used, "dropped": f.dropped,
                  "missed": f.missed,
                  "image_age_s": f"{f.age(self._now()):.3f}", "latency_ms": f"{self.latency_ms:.1f}",
                  "episode_id": self.clock.episode_id, **self.rejections.values()}
        ros_io.publish_diagnostics(self, self.pub_diag, "stale images" if self.stale_said else "publishing", values,
                                   warn=self.stale_said or bool(self.rejections.total))


NODE = CameraAdapter   # what `sugarl_ros.ros.container` composes


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `camera_adapter` executable."""
    return run_node(CameraAdapter, "camera_adapter", argv)


if __name__ == "__main__":
    sys.exit(main())

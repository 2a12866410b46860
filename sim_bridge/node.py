"""sim_bridge ROS 2 node: a backend's simulator (`backend`: the active-camera Robosuite env, a foveal Atari
game, ...) on DESIGN.md's topics.

Thin shell: its callbacks convert messages to plain values, make one call into BridgeCore (which
holds the lockstep and free-run rules) and publish what it returns. What differs between backends
(the sensory command topics, what is published) is declared by the backend (`sim_bridge.backends`).

Subscribes: motor/command (sugarl_msgs/MotorCommand), policy/status (std_msgs/String: why the policy holds a step
    back, which turns the bridge's "is the policy running?" warning into a note); the backend's sensory command topics:
    camera/cmd_vel (geometry_msgs/Twist), or camera/cell (std_msgs/UInt16, a grid cell of a foveal crop).
Publishes: camera/image_raw (rgb8, mono8 for a grey canvas, or 8UC<n> for a crop's frame history), camera/depth
    (32FC1) and camera/camera_info where the backend has them, camera/pose (PoseStamped in the backend's frame: the optical frame in
    `world`, or a crop's top-left pixel in `atari_screen`), the backend's extra images (camera/periphery:
    the whole frame at low resolution), sim/step_info (sugarl_msgs/StepInfo), sim/events (std_msgs/String:
    each episode's end and start, also logged; sugarl-teleop prints them), sim/description (std_msgs/String,
    latched: JSON of the backend, the parameters of its settings and the image encoding; the recorder writes
    it into every bag, so a bag says what made it), /clock, /diagnostics.
Services: sim/reset (sugarl_msgs/srv/Reset).
Parameters: the fields of sim_bridge.bridge.BridgeConfig, flattened (listed with defaults and
    descriptions in config/sim_bridge.yaml; `cmd_timeout` and `republish_period` may change at run time).
"""
from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from sugarl_msgs.msg import MotorCommand, StepInfo
from sugarl_msgs.srv import Reset

from sugarl_ros.core import backends
from sugarl_ros.core.bags import DESCRIPTION
from sim_bridge.bridge import (DEPRECATED_PARAMETERS, RUNTIME_PARAMETERS, BridgeConfig, BridgeCore, InputRejected, Observation,
                               episode_events, make_backend, waiting_note)
from sugarl_ros.ros import ros_io
from sugarl_ros.ros.node_main import run_node
from sugarl_ros.ros.parameters import declare_config

WAIT_WARNING_PERIOD = 5.0   # lockstep: seconds of waiting for a motor/command between warnings


class SimBridgeNode(Node):
    """Publishes camera/*, sim/step_info and /clock; steps on motor/command and camera/cmd_vel."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sim_bridge", **kwargs)
        self.config: BridgeConfig = declare_config(self, BridgeConfig, RUNTIME_PARAMETERS, DEPRECATED_PARAMETERS)
        self.add_on_set_parameters_callback(self._check_runtime_parameters)   # validates, changes nothing
        self.add_post_set_parameters_callback(self._apply_runtime_parameters)  # after the set is committed
        self.mode, self.backend = self.config.mode, self.config.backend
        env = make_backend(self.config)
        notes = env.start_notes(self.mode)
        self.get_logger().info(notes[0])
        self.core = BridgeCore(env, self.mode, self.config.auto_reset, self.config.state_file)
        self._stepping = threading.Lock()   # held while the env steps; destroy_node closes it in between
        self._closed = False

        qos, recorded = ros_io.RELIABLE, ros_io.RECORDED
        self.pub_image = self.create_publisher(Image, "camera/image_raw", recorded)
        self.pub_depth = self.create_publisher(Image, "camera/depth", recorded)
        self.pub_info = self.create_publisher(CameraInfo, "camera/camera_info", recorded)
        self.pub_pose = self.create_publisher(PoseStamped, "camera/pose", recorded)
        self.pub_step = self.create_publisher(StepInfo, "sim/step_info", recorded)
        self.pub_extra = {topic: self.create_publisher(Image, topic, recorded) for topic in env.extra_images}
        self.pub_clock = self.create_publisher(Clock, "/clock", qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos)
        self.pub_events = self.create_publisher(String, "sim/events", qos)
        self.pub_description = self.create_publisher(String, DESCRIPTION, ros_io.LATCHED)
        self.create_subscription(String, "policy/status", self._on_policy_status, ros_io.LATCHED)
        self.policy_status = ""   # why the policy holds back on purpose ('' : it acts, or is not heard)
        self.sub_motor = self.create_subscription(MotorCommand, "motor/command", self._on_motor, qos)
        self.sub_sensory = {topic: self.create_subscription(ros_io.SENSORY_MESSAGES[kind], topic,
                                                            lambda msg, t=topic, k=kind: self._on_sensory(t, k, msg), qos)
                            for topic, kind in env.sensory_topics.items()}
        self.create_service(Reset, "sim/reset", self._on_reset)

        self._steps_at_diag = 0
        self._diag_wall = time.monotonic()
        self._published_wall = 0.0
        self._pending_stamp: int | None = None   # lockstep: the observation waiting for its motor/command
        self._pending_since = 0.0
        self._wait_warnings = 0
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(0.1, self._republish_if_waiting)
        self._camera_info = None
        if self.mode == "free_run":
            self.create_timer(self.core.step_duration, self._free_run_step)
        for note in notes[1:]:
            self.get_logger().info(note)
        first = self.core.reset(seed=self.config.seed if self.config.seed >= 0 else None)
        description = backends.description(self.backend, self.config.backends)
        description["image_encoding"] = ros_io.frame_to_image(first.rgb, 0, encoding=self.core.env.image_encoding).encoding
        self.pub_description.publish(String(data=json.dumps(description)))   # latched: recorders joining later get it
        self._publish(first, "bridge start")

    # --- inputs -------------------------------------------------------------------------------
    def _on_policy_status(self, msg: String) -> None:
        self.policy_status = msg.data

    def _on_sensory(self, topic: str, kind: str, msg) -> None:
        try:
            self.core.on_sensory(topic, ros_io.sensory_payload(kind, msg), time.monotonic())
        except InputRejected as exc:
            self._log_rejection(exc)

    def _on_motor(self, msg: MotorCommand) -> None:
        with self._stepping:
            if not self._closed:
                self._step_on(msg)

    def _step_on(self, msg: MotorCommand) -> None:
        if self.mode == "lockstep":
            self._drain_twists()  # a Twist sent just before this command must count for this step
        observations = []
        try:
            observations = self.core.on_motor(np.array(msg.action, dtype=np.float64), ros_io.from_time(msg.header.stamp),
                                              time.monotonic())
        except InputRejected as exc:
            self._log_rejection(exc)
        if self.core.counters.first("motor_out_of_range") and np.any(np.abs(np.array(msg.action)) > 1):
            self.get_logger().warning("motor/command values outside [-1, 1] are clipped (counted in sim/step_info)")
        self._publish_stepped(observations)

    def _on_reset(self, request: Reset.Request, response: Reset.Response) -> Reset.Response:
        with self._stepping:
            if self._closed:
                response.success, response.message = False, "sim_bridge is shutting down"
                return response
            return self._reset(request, response)

    def _reset(self, request: Reset.Request, response: Reset.Response) -> Reset.Response:
        cut = self.core.last
        obs = self.core.reset(seed=request.seed if request.seed >= 0 else None)
        self._drain_twists(discard=True)
        self._publish(obs, "sim/reset", cut)
        response.success, response.episode_id = True, obs.episode_id
        response.message = f"episode {obs.episode_id} started"
        return response

    def _runtime_config(self, params) -> BridgeConfig:
        config = self.config
        for p in params:
            if p.name in RUNTIME_PARAMETERS:   # read-only ones are refused by rclpy itself; use_sim_time is rclpy's
                config = config.with_value(p.name, p.value)
        return config

    def _check_runtime_parameters(self, params) -> SetParametersResult:
        try:
            self._runtime_config(params)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_runtime_parameters(self, params) -> None:
        self.config = self._runtime_config(params)

    # --- stepping -------------------------------------------------------------------------------
    def _free_run_step(self) -> None:
        with self._stepping:
            if not self._closed:
                self._publish_stepped(self.core.free_run_tick(time.monotonic(), self.config.cmd_timeout))

    def _publish_stepped(self, observations: list[Observation]) -> None:
        if observations and self.mode == "lockstep":
            self._drain_twists(discard=True)  # sent while stepping, before the new observation existed
        for obs in observations:
            self._publish(obs, "auto_reset")

    def _drain_twists(self, discard: bool = False) -> None:
        """Take the sensory commands already delivered to the subscriptions without waiting for the executor."""
        for topic, subscription in self.sub_sensory.items():
            for msg in ros_io.take_ready(subscription):
                if not discard:
                    self._on_sensory(topic, self.core.env.sensory_topics[topic], msg)

    # --- outputs ------------------------------------------------------------------------------
    def _republish_if_waiting(self) -> None:
        """Lockstep: repeat the pending observation set (same stamp) for subscribers that joined late."""
        if self.mode != "lockstep" or self.core.last is None:
            return
        now = time.monotonic()
        waited = now - self._pending_since
        if waited >= WAIT_WARNING_PERIOD * (self._wait_warnings + 1) and not self.core.last.episode_over:
            self._wait_warnings += 1
            last = self.core.last
            status = self.policy_status if self.count_publishers("policy/status") else ""   # a live policy's only
            deliberate, line = waiting_note(waited, last, status)
            (self.get_logger().info if deliberate else self.get_logger().warning)(line)
        if now - self._published_wall > self.config.republish_period:
            self._publish(self.core.last)

    def _publish(self, obs: Observation, cause: str = "", cut: Observation | None = None) -> None:
        """Publish an observation set; `cause`: a new one (not a repeat), and what would have started its
        episode; `cut`: the last observation of an episode a reset cut short."""
        if cause:
            for event in episode_events([obs], self.core.step_duration, cause, cut):
                self.get_logger().info(event)
                self.pub_events.publish(String(data=event))
        self._published_wall = time.monotonic()
        if obs.stamp_ns != self._pending_stamp:
            self._pending_stamp, self._pending_since, self._wait_warnings = obs.stamp_ns, self._published_wall, 0
        stamp = obs.stamp_ns
        self.pub_clock.publish(Clock(clock=ros_io.to_time(stamp)))
        env = self.core.env
        if env.intrinsics is not None:
            if self._camera_info is None:   # K never changes: only the stamp does
                h, w = obs.rgb.shape[:2]
                self._camera_info = ros_io.camera_info(env.intrinsics, w, h, 0)
            self._camera_info.header.stamp = ros_io.to_time(stamp)
            self.pub_info.publish(self._camera_info)
        self.pub_pose.publish(ros_io.pose_stamped(obs.world_from_optical, stamp, env.pose_frame))
        if env.publishes_depth:
            self.pub_depth.publish(ros_io.depth_to_image(obs.depth, stamp))
        self.pub_image.publish(ros_io.frame_to_image(obs.rgb, stamp, encoding=env.image_encoding))
        for topic, image in obs.extras.items():
            self.pub_extra[topic].publish(ros_io.frame_to_image(image, stamp, env.extra_images[topic], env.image_encoding))
        self.pub_step.publish(ros_io.step_info(obs, self.core.counters))

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        rate = (self.core.steps_taken - self._steps_at_diag) / max(now - self._diag_wall, 1e-9)
        self._steps_at_diag, self._diag_wall = self.core.steps_taken, now
        c = self.core.counters
        values = {"mode": self.mode, "step_rate_hz": f"{rate:.2f}", "episode_id": str(self.core.episode_id),
                  "rejected_motor_commands": str(c.rejected_motor_commands),
                  "clipped_motor_commands": str(c.clipped_motor_commands), "rejected_cmd_vel": str(c.rejected_cmd_vel)}
        values.update({f"rejected.{k}": str(v) for k, v in c.reasons.items()})
        ros_io.publish_diagnostics(self, self.pub_diag, "stepping" if rate > 0 else "waiting for motor/command", values,
                                   name="sim_bridge", hardware_id=self.backend)

    def _log_rejection(self, exc: InputRejected) -> None:
        if self.core.counters.first(exc.kind):
            self.get_logger().warning(f"rejected: {exc} (further '{exc.kind}' rejections are only counted)")

    def destroy_node(self) -> None:
        # An executor in another thread may still be running a step: wait for it, then let none start.
        with self._stepping:
            self._closed = True
            for timer in list(self.timers):
                timer.cancel()
            self.core.env.close()
        super().destroy_node()


NODE = SimBridgeNode   # what `sugarl_ros.ros.container` composes


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `sim_bridge` executable."""
    return run_node(SimBridgeNode, "sim_bridge", argv)


if __name__ == "__main__":
    sys.exit(main())

"""command_output: the policy's camera Twist as commands for a real pan-tilt head, smoothed, limited, armed.

Each Twist the policy publishes (pan rate on angular.z, tilt rate on angular.y, scaled for one step of
1/rate_hz) becomes one command of the `output` chosen (`sugarl_ros.ros.outputs`): a Twist for a
velocity-controlled head, a Float64MultiArray of positions or velocities for a ros2_control forward
command controller, or a JointTrajectory with one point 1/rate_hz ahead; after the velocity,
acceleration and soft position limits and the exponential smoothing of `core.pan_tilt.PanTilt`. The
linear components are dropped and counted.

It starts disarmed unless `armed_at_start`; the `enable` service (std_srvs/SetBool) arms and disarms it.
Whenever it is disarmed, a position output does not know where the head is (no JointState yet and no
`initial_position`), the newest camera image is older than `stale_after_s` (the adapter makes no image
from a stale one: its images' arrival here is the clock), or the policy has not answered for 2 periods
(any one of these), it sends the safe command at `rate_hz` instead (velocity
outputs 0; position outputs the held position, never 0 rad of their own), says why once on the log and
on /diagnostics, and resumes when the cause ends. A JointState (where `joint_state_topic` is set) is what
the positions integrate from; a bad one (NaN, a missing joint) is rejected and counted.

Subscribes: `twist_topic` (geometry_msgs/Twist), `frames_topic` (the camera adapter's sensor_msgs/Image, raw: its
    arrival only),
    `joint_state_topic` (sensor_msgs/JointState) where set.
Publishes: `command_topic` (the output's message; '' : its usual topic), /diagnostics.
Services: enable (std_srvs/SetBool).
Parameters: the fields of sugarl_ros.core.pan_tilt.OutputConfig (config/command_output.yaml).
"""
from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import SetBool

from sugarl_ros.core import camera_input
from sugarl_ros.core.checks import InputRejected, Rejections
from sugarl_ros.core.pan_tilt import OutputConfig, PanTilt, Watchdog, twist_rates
from sugarl_ros.ros import outputs, ros_io
from sugarl_ros.ros.node_main import run_node
from sugarl_ros.ros.parameters import declare_config


class CommandOutput(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("command_output", **kwargs)
        self.config: OutputConfig = declare_config(self, OutputConfig)
        cfg = self.config
        self.output = outputs.output(cfg.output)
        self.head = PanTilt(cfg)
        self.watchdog = Watchdog(cfg.period, cfg.stale_after_s, armed=cfg.armed_at_start,
                                 position_known=self.output.velocity(cfg) or bool(cfg.initial_position))
        self.rejections = Rejections()
        self.commands = 0
        self.safe_commands = 0
        self.last_sent: float | None = None   # when the last live command went out (its dt)

        self.topic = cfg.command_topic or self.output.TOPIC
        self.pub = self.create_publisher(self.output.MESSAGE, self.topic, ros_io.RELIABLE)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", ros_io.RELIABLE)
        self.create_subscription(Twist, cfg.twist_topic, self._on_twist, ros_io.RELIABLE)
        self.create_subscription(Image, cfg.frames_topic, self._on_image, ros_io.RELIABLE, raw=True)
        if cfg.joint_state_topic:
            self.create_subscription(JointState, cfg.joint_state_topic, self._on_joints, ros_io.SENSOR)
        self.create_service(SetBool, "enable", self._on_enable)
        ros_io.wall_timer(self, cfg.period, self._on_tick)
        ros_io.wall_timer(self, 1.0, self._publish_diagnostics)
        self.get_logger().info(f"{cfg.twist_topic} -> {self.topic} ({cfg.output}), joints {list(cfg.joint_names)}, "
                               f"{'armed' if cfg.armed_at_start else 'disarmed: call enable to arm'}")

    # --- inputs ---------------------------------------------------------------------------------------
    def _on_image(self, raw: bytes) -> None:
        self.watchdog.last_image = time.monotonic()

    def _on_joints(self, msg: JointState) -> None:
        pan, tilt = self.config.joint_names
        try:
            self.head.measure(camera_input.joint_angles(msg.name, msg.position, pan, tilt))
            self.watchdog.position_known = True
        except InputRejected as exc:
            ros_io.log_rejection(self, self.rejections, InputRejected(exc.kind, f"{self.config.joint_state_topic}: {exc}"))

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self.watchdog.armed = bool(request.data)
        response.success, response.message = True, "armed" if request.data else "disarmed: safe commands only"
        self.get_logger().info(response.message)
        self._on_tick()
        return response

    def _on_twist(self, msg: Twist) -> None:
        now = time.monotonic()
        self.watchdog.last_command = now
        rates, dropped = twist_rates((msg.linear.x, msg.linear.y, msg.linear.z), (msg.angular.x, msg.angular.y, msg.angular.z))
        self.head.linear_dropped += int(dropped)
        if self._say(now):
            return
        dt = self.config.period if self.last_sent is None else min(now - self.last_sent, 2 * self.config.period)
        self.last_sent = now
        self._send(self.head.command(rates, dt))
        self.commands += 1

    # --- outputs --------------------------------------------------------------------------------------
    def _say(self, now: float) -> str:
        """Why commands are safe now ('' : live); said once on the log when it changes."""
        reason, changed = self.watchdog.update(now)
        if changed:
            if reason:
                self.get_logger().warning(f"safe command: {reason}")
            else:
                self.get_logger().info("commands resume")
        return reason

    def _on_tick(self) -> None:
        if self._say(time.monotonic()):
            self.last_sent = None
            command = self.head.safe()
            if command.positions is None and not self.output.velocity(self.config):
                return   # a position output before any position is known: nothing to hold
            self._send(command)
            self.safe_commands += 1

    def _send(self, command) -> None:
        self.pub.publish(self.output.message(command, self.config, self.get_clock().now().nanoseconds))

    def _publish_diagnostics(self) -> None:
        reason = self.watchdog.reason
        values = {"armed": self.watchdog.armed, "commands": self.commands, "safe_commands": self.safe_commands,
                  "linear_dropped": self.head.linear_dropped, "position": [round(float(v), 4) for v in self.head.position],
                  "safe_because": reason, **self.rejections.values()}
        ros_io.publish_diagnostics(self, self.pub_diag, f"safe: {reason}" if reason else "live", values,
                                   warn=bool(reason and self.watchdog.armed))


NODE = CommandOutput   # what `sugarl_ros.ros.container` composes


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `command_output` executable."""
    return run_node(CommandOutput, "command_output", argv)


if __name__ == "__main__":
    sys.exit(main())

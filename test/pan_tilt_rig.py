"""A stand-in for a real pan-tilt camera that the stack did not make (its own kinematics and pinhole renderer, no
code of the stack): a head on a tripod 1.2 m up, driven only by ros2_control-style Float64MultiArray position
commands, looking at a ball that moves like an arm's gripper in front of it.

- `/forward_position_controller/commands` (std_msgs/Float64MultiArray [pan, tilt]) sets the joints' targets; the
  joints follow at up to `SERVO_SPEED` rad/s (a position servo), inside the unit's hard limits;
- `/rig/image_raw`: 640x480 bgr8 at 30 Hz with up to 8 ms of jitter, every 20th frame dropped: a world-fixed
  checker of azimuth and elevation (so the scene moves when the head turns) and the red ball;
- `/rig/joint_states`: the joints' positions with every frame (dropped ones too); no step_info, no /clock.

`centre_distance` keeps the ball's pixel distance from the image centre at each frame (inf: behind the camera), and
`on_screen` whether the ball's centre fell inside the image.
"""
from __future__ import annotations

import math
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray

WIDTH, HEIGHT, FOCAL = 640, 480, 500.0   # pixels: about 65 deg across
MOUNT_Z = 1.2
SERVO_SPEED = 1.5                        # rad/s
HARD_LIMITS = ((-2.0, 2.0), (-1.0, 1.0))


class PanTiltRig(Node):
    def __init__(self, context, rate: float = 30.0, seed: int = 0) -> None:
        super().__init__("pan_tilt_rig", context=context)
        self.rng = np.random.default_rng(seed)
        self.joints = np.zeros(2)            # pan (about z, positive left), tilt (about the panned y, positive down)
        self.target = np.zeros(2)
        self.on, self.encoding, self.size, self.spoil_joints = True, "bgr8", (WIDTH, HEIGHT), False
        self.frames = 0
        self.commands = 0
        self.centre_distance: list[float] = []
        self.on_screen: list[bool] = []
        self.started = time.monotonic()
        self.last = self.started
        self.pub_image = self.create_publisher(Image, "/rig/image_raw", 10)
        self.pub_joints = self.create_publisher(JointState, "/rig/joint_states", 10)
        self.create_subscription(Float64MultiArray, "/forward_position_controller/commands", self._on_command, 10)
        self.create_timer(1.0 / rate, self._tick)

    def _on_command(self, msg: Float64MultiArray) -> None:
        values = np.asarray(msg.data, float)
        if values.shape == (2,) and np.all(np.isfinite(values)):
            self.target = np.array([np.clip(values[i], *HARD_LIMITS[i]) for i in range(2)])
            self.commands += 1

    def ball(self, t: float) -> np.ndarray:
        """The ball's world position: sweeping across in front of the head, up and down, 2 m away."""
        return np.array([2.0, 0.9 * math.sin(0.5 * t), MOUNT_Z - 0.3 + 0.25 * math.sin(0.8 * t)])

    def _camera(self) -> np.ndarray:
        """The head's rotation: columns forward, left, up (world frame)."""
        pan, tilt = self.joints
        rz = np.array([[math.cos(pan), -math.sin(pan), 0], [math.sin(pan), math.cos(pan), 0], [0, 0, 1]])
        ry = np.array([[math.cos(tilt), 0, math.sin(tilt)], [0, 1, 0], [-math.sin(tilt), 0, math.cos(tilt)]])
        return rz @ ry

    def _render(self, t: float) -> np.ndarray:
        w, h = self.size
        rot = self._camera()
        # a world-fixed checker of azimuth and elevation, separable (each column's azimuth, each row's elevation:
        # exact at zero tilt, close enough to move with the head as a scene does)
        azimuth = self.joints[0] + np.arctan(-(np.arange(w) - (w - 1) / 2) / FOCAL)
        elevation = -self.joints[1] + np.arctan(-(np.arange(h) - (h - 1) / 2) / FOCAL)
        checker = ((np.floor(elevation / 0.15)[:, None] + np.floor(azimuth / 0.15)[None, :]) % 2).astype(bool)
        image = np.empty((h, w, 3), np.uint8)
        image[...] = (60, 90, 60)
        image[checker] = (140, 160, 150)
        local = rot.T @ (self.ball(t) - np.array([0.0, 0.0, MOUNT_Z]))
        if local[0] > 0.05:
            cx, cy = (w - 1) / 2 - FOCAL * local[1] / local[0], (h - 1) / 2 - FOCAL * local[2] / local[0]
            radius = FOCAL * 0.08 / local[0]
            ys, xs = np.ogrid[:h, :w]
            image[(xs - cx) ** 2 + (ys - cy) ** 2 <= radius ** 2] = (0, 0, 220)   # BGR: red
            self.centre_distance.append(math.hypot(cx - (w - 1) / 2, cy - (h - 1) / 2))
            self.on_screen.append(0 <= cx < w and 0 <= cy < h)
        else:
            self.centre_distance.append(math.inf)
            self.on_screen.append(False)
        return image

    def _tick(self) -> None:
        now = time.monotonic()
        step = SERVO_SPEED * (now - self.last)
        self.last = now
        self.joints = self.joints + np.clip(self.target - self.joints, -step, step)
        if not self.on:
            return
        time.sleep(float(self.rng.uniform(0.0, 0.008)))   # the driver's jitter
        stamp = self.get_clock().now().to_msg()
        joints = JointState(name=["pan", "tilt"], position=[float("nan"), 0.0] if self.spoil_joints else list(self.joints))
        joints.header.stamp = stamp
        self.pub_joints.publish(joints)
        self.frames += 1
        if self.frames % 20 == 0:
            return   # a dropped frame
        image = self._render(now - self.started)
        w, h = self.size
        msg = Image(height=h, width=w, encoding=self.encoding, step=w * 3, data=image.tobytes())
        msg.header.stamp = stamp
        self.pub_image.publish(msg)

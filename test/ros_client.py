"""A test-side node that records everything the bridge publishes and sends commands like a policy would."""
from __future__ import annotations

import threading

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from sugarl_msgs.msg import MotorCommand, StepInfo
from sugarl_msgs.srv import Reset

from conftest import wait_until
from sugarl_ros import ros_io

TOPICS = {"camera/image_raw": Image, "camera/depth": Image, "camera/camera_info": CameraInfo,
          "camera/pose": PoseStamped, "sim/step_info": StepInfo}


class GraphClient(Node):
    def __init__(self, context, namespace: str = "") -> None:
        super().__init__("test_client", context=context, namespace=namespace)
        self.lock = threading.Lock()
        self.by_topic: dict[str, dict[int, object]] = {t: {} for t in TOPICS}
        self.step_infos: list[StepInfo] = []
        for topic, kind in TOPICS.items():
            self.create_subscription(kind, topic, lambda m, t=topic: self._store(t, m), ros_io.RELIABLE)
        self.motor = self.create_publisher(MotorCommand, "motor/command", ros_io.RELIABLE)
        self.twist = self.create_publisher(Twist, "camera/cmd_vel", ros_io.RELIABLE)
        self.reset_client = self.create_client(Reset, "sim/reset")

    def _store(self, topic, msg) -> None:
        with self.lock:
            self.by_topic[topic][ros_io.from_time(msg.header.stamp)] = msg
            if topic == "sim/step_info":
                self.step_infos.append(msg)

    def complete(self, stamp: int) -> bool:
        with self.lock:
            return all(stamp in msgs for msgs in self.by_topic.values())

    def latest_stamp(self) -> int | None:
        with self.lock:
            return self.step_infos[-1].header.stamp.sec * 10**9 + self.step_infos[-1].header.stamp.nanosec if self.step_infos else None

    def wait_first(self, timeout: float = 60.0) -> int:
        wait_until(lambda: self.motor.get_subscription_count() > 0 and self.twist.get_subscription_count() > 0
                   and self.reset_client.service_is_ready(), timeout, "the bridge's subscriptions to match")
        wait_until(lambda: self.latest_stamp() is not None and self.complete(self.latest_stamp()), timeout,
                   "the bridge's first observation set")
        return self.latest_stamp()

    def rgb(self, stamp: int) -> np.ndarray:
        return ros_io.image_to_numpy(self.by_topic["camera/image_raw"][stamp])

    def pose(self, stamp: int) -> np.ndarray:
        return ros_io.pose_to_matrix(self.by_topic["camera/pose"][stamp].pose)

    def info(self, stamp: int) -> StepInfo:
        return self.by_topic["sim/step_info"][stamp]

    def send(self, stamp: int, motor, twist: Twist | None = None) -> None:
        if twist is not None:
            self.twist.publish(twist)
        msg = MotorCommand(action=[float(v) for v in motor])
        msg.header.stamp = ros_io.to_time(stamp)
        self.motor.publish(msg)

    def step(self, stamp: int, motor, twist: Twist | None = None, timeout: float = 20.0) -> int:
        """Answer the observation `stamp` and wait for the complete next observation set."""
        self.send(stamp, motor, twist)
        wait_until(lambda: self.latest_stamp() > stamp and self.complete(self.latest_stamp()), timeout,
                   f"the observation after {stamp}")
        return self.latest_stamp()

"""A node that talks to sim_bridge the way a policy does: collects observation sets and answers them.

Used by the demo, the benchmarks and the tests; the policy node will build on it.
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Callable

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from sugarl_msgs.msg import MotorCommand, StepInfo
from sugarl_msgs.srv import Reset

from sugarl_ros.ros import ros_io

OBSERVATION_TOPICS = {"camera/image_raw": Image, "camera/depth": Image, "camera/camera_info": CameraInfo,
                      "camera/pose": PoseStamped, "sim/step_info": StepInfo}


def wait_until(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll until predicate() holds; TimeoutError names what did not happen."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.001)
    raise TimeoutError(f"timed out after {timeout} s waiting for {what}")


class SimClient(Node):
    """Keeps the last `history` observation sets by stamp and sends motor/camera commands."""

    def __init__(self, name: str = "sim_client", history: int = 1000, topics: dict | None = None, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.lock = threading.RLock()
        self.arrived = threading.Condition(self.lock)  # notified on every stored message
        self.history = history
        self.topics = dict(OBSERVATION_TOPICS if topics is None else topics)
        self.by_topic: dict[str, OrderedDict[int, object]] = {t: OrderedDict() for t in self.topics}
        self.step_infos: list[StepInfo] = []
        for topic, kind in self.topics.items():
            self.create_subscription(kind, topic, lambda m, t=topic: self._store(t, m), ros_io.RELIABLE)
        self.motor = self.create_publisher(MotorCommand, "motor/command", ros_io.RELIABLE)
        self.twist = self.create_publisher(Twist, "camera/cmd_vel", ros_io.RELIABLE)
        self.reset_client = self.create_client(Reset, "sim/reset")

    def _store(self, topic: str, msg) -> None:
        with self.lock:
            store = self.by_topic[topic]
            store[ros_io.from_time(msg.header.stamp)] = msg
            while len(store) > self.history:
                store.popitem(last=False)
            if topic == "sim/step_info":
                self.step_infos.append(msg)
                del self.step_infos[:-self.history]
            self.arrived.notify_all()

    def wait(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Block until predicate() holds after some message arrives; TimeoutError names what did not happen."""
        with self.arrived:
            if not self.arrived.wait_for(predicate, timeout):
                raise TimeoutError(f"timed out after {timeout} s waiting for {what}")

    def complete(self, stamp: int | None) -> bool:
        """All observation topics of this stamp have arrived."""
        with self.lock:
            return stamp is not None and all(stamp in msgs for msgs in self.by_topic.values())

    def latest_stamp(self) -> int | None:
        with self.lock:
            return ros_io.from_time(self.step_infos[-1].header.stamp) if self.step_infos else None

    def wait_for_bridge(self, timeout: float = 60.0) -> int:
        """Wait until the bridge is matched and its pending observation set is here; returns its stamp."""
        wait_until(lambda: self.motor.get_subscription_count() > 0 and self.twist.get_subscription_count() > 0
                   and self.reset_client.service_is_ready(), timeout, "sim_bridge's subscriptions to match")
        self.wait(lambda: self.complete(self.latest_stamp()), timeout, "sim_bridge's first observation set")
        return self.latest_stamp()

    def rgb(self, stamp: int) -> np.ndarray:
        return ros_io.image_to_numpy(self.by_topic["camera/image_raw"][stamp])

    def pose(self, stamp: int) -> np.ndarray:
        return ros_io.pose_to_matrix(self.by_topic["camera/pose"][stamp].pose)

    def info(self, stamp: int) -> StepInfo:
        return self.by_topic["sim/step_info"][stamp]

    def send(self, stamp: int, motor, twist: Twist | None = None) -> None:
        """Answer observation `stamp`: the Twist first, then the motor command that triggers the step."""
        if twist is not None:
            self.twist.publish(twist)
        msg = MotorCommand(action=[float(v) for v in motor])
        msg.header.stamp = ros_io.to_time(stamp)
        self.motor.publish(msg)

    def step(self, stamp: int, motor, twist: Twist | None = None, timeout: float = 20.0) -> int:
        """Answer observation `stamp` and wait for the complete next observation set; returns its stamp."""
        self.send(stamp, motor, twist)
        self.wait(lambda: (self.latest_stamp() or 0) > stamp and self.complete(self.latest_stamp()), timeout,
                  f"the observation after stamp {stamp}")
        return self.latest_stamp()

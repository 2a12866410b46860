"""Conversions between numpy values and ROS messages, QoS profiles and argv handling shared by the nodes."""
from __future__ import annotations

import array
import sys

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, PoseStamped, Twist
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import UInt16
from sugarl_msgs.msg import PvmObservation, StepInfo

from sugarl_ros.core import checks
from sugarl_ros.core.camera import CameraLimits, matrix_to_quat_wxyz, quat_wxyz_to_matrix, sensory_action_to_twist

OPTICAL_FRAME = "active_camera_optical_frame"
WORLD_FRAME = "world"
NS_PER_S = 1_000_000_000

# REP 2003: drivers publish reliable; lockstep loses no step, so the stack's subscribers are reliable too.
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# The recorded streams (the bridge's observation topics, the policy's commands; the recorder's
# subscriptions): the lockstep bridge waits for the policy, not for the recorder, and a reliable writer
# keeps a step only while it is within the depth. On 2 busy cores a recorder stalled for 11 steps lost
# one (test_closed_loop: stopped for 30 steps at depth 10 it lost 20). 500 steps is 10 s at the
# fastest lockstep rate measured (~50 steps/s at 32x32); the histories fill only while a reader lags
# (at 84x84 ~50 kB a step, ~25 MB at the depth).
RECORDED = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# a live camera's streams (camera adapter, command output): best effort matches a driver of any reliability,
# and a depth of 1 keeps only the newest (a fixed rate never queues frames)
SENSOR = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
NEWEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)   # a reliable driver's
# a value published once and kept for whoever subscribes later (sim/description: what made the bags)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def wall_timer(node, period: float, callback):
    """A timer on the steady clock: it fires while sim time stands still (a lockstep graph waiting on a
    node is exactly when timers must still run, and every node but the bridge uses sim time)."""
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def publish_diagnostics(node, publisher, message: str, values: dict, warn: bool = False, name: str | None = None,
                        hardware_id: str = "", error: bool = False) -> None:
    """One DiagnosticArray with this node's status (named by its fully qualified name unless given),
    its values as strings, stamped with the node's clock; level ERROR, WARN or OK."""
    level = DiagnosticStatus.ERROR if error else DiagnosticStatus.WARN if warn else DiagnosticStatus.OK
    status = DiagnosticStatus(level=level,
                              name=name or node.get_fully_qualified_name(), hardware_id=hardware_id, message=message,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(msg)


def log_rejection(node, rejections: checks.Rejections, exc: checks.InputRejected) -> None:
    """Count input a node refused; only the first of each kind is logged (the counts go to /diagnostics)."""
    line = rejections.said(exc)
    if line:
        node.get_logger().warning(line)


def to_time(stamp_ns: int) -> Time:
    return Time(sec=int(stamp_ns // NS_PER_S), nanosec=int(stamp_ns % NS_PER_S))


def from_time(stamp: Time) -> int:
    return checks.stamp_ns(stamp)


def _byte_array(values: np.ndarray) -> array.array:
    buf = array.array("B")
    buf.frombytes(np.ascontiguousarray(values).tobytes())
    return buf


def _image(values: np.ndarray, encoding: str, stamp_ns: int, frame_id: str) -> Image:
    h, w = values.shape[:2]
    msg = Image(height=h, width=w, encoding=encoding, is_bigendian=0, step=w * values[0, 0].nbytes)
    msg.header.stamp = to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.data = _byte_array(values)
    return msg


def rgb_to_image(rgb: np.ndarray, stamp_ns: int, frame_id: str = OPTICAL_FRAME) -> Image:
    """rgb8 Image of an HxWx3 uint8 array (top row first)."""
    return _image(rgb.astype(np.uint8, copy=False), "rgb8", stamp_ns, frame_id)


def frame_to_image(frame: np.ndarray, stamp_ns: int, frame_id: str = OPTICAL_FRAME, encoding: str | None = None) -> Image:
    """Image of an HxWxC uint8 array: by its channels rgb8 (3), mono8 (1, or an HxW array: an Atari canvas)
    or 8UC<C> (a crop's frame history), unless `encoding` (one of those with C channels) says which."""
    channels = frame.shape[2] if frame.ndim == 3 else 1
    encoding = encoding or checks.frame_encoding(channels)
    if checks.PIXEL_BYTES.get(encoding) != channels or encoding == "32FC1":
        raise ValueError(f"an image of {channels} channels cannot be {encoding}")
    return _image(frame.reshape(frame.shape[:2] + ((channels,) if channels > 1 else ())).astype(np.uint8, copy=False),
                  encoding, stamp_ns, frame_id)


def depth_to_image(depth: np.ndarray, stamp_ns: int, frame_id: str = OPTICAL_FRAME) -> Image:
    """32FC1 Image (little-endian metres) of an HxW float array."""
    return _image(depth.astype("<f4", copy=False), "32FC1", stamp_ns, frame_id)


def image_to_numpy(msg: Image, topic: str = "image") -> np.ndarray:
    """HxWx3 uint8 for rgb8/bgr8 (as RGB), HxWx1 uint8 for mono8, HxWxn for 8UC<n> or HxW float32 for 32FC1;
    `checks.InputRejected` (a ValueError) for anything else or fields that do not match the data."""
    checks.check_image(topic, msg, checks.COLOUR + checks.DEPTH)
    if msg.encoding in checks.COLOUR:
        out = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width, checks.PIXEL_BYTES[msg.encoding])
        return out[..., ::-1].copy() if msg.encoding == "bgr8" else out
    dtype = ">f4" if msg.is_bigendian else "<f4"
    return np.frombuffer(bytes(msg.data), dtype).astype(np.float32).reshape(msg.height, msg.width)


def camera_info(k: np.ndarray, width: int, height: int, stamp_ns: int, frame_id: str = OPTICAL_FRAME) -> CameraInfo:
    """Distortion-free pinhole CameraInfo of intrinsics K."""
    msg = CameraInfo(width=width, height=height, distortion_model="plumb_bob")
    msg.header.stamp = to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.d = [0.0] * 5
    msg.k = [float(v) for v in k.reshape(-1)]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    p = np.zeros((3, 4))
    p[:, :3] = k
    msg.p = [float(v) for v in p.reshape(-1)]
    return msg


def matrix_to_pose(t: np.ndarray) -> Pose:
    q = matrix_to_quat_wxyz(t[:3, :3])
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in t[:3, 3])
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = (float(v) for v in q)
    return pose


def pose_to_matrix(pose: Pose) -> np.ndarray:
    t = np.eye(4)
    o = pose.orientation
    t[:3, :3] = quat_wxyz_to_matrix(np.array([o.w, o.x, o.y, o.z]))
    t[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    return t


def pose_stamped(t: np.ndarray, stamp_ns: int, frame_id: str = WORLD_FRAME) -> PoseStamped:
    msg = PoseStamped(pose=matrix_to_pose(t))
    msg.header.stamp = to_time(stamp_ns)
    msg.header.frame_id = frame_id
    return msg


def twist(linear=(0.0, 0.0, 0.0), yaw_rate: float = 0.0, pitch_rate: float = 0.0) -> Twist:
    """Camera Twist (REP-103 body frame): linear m/s, yaw (angular.z) and pitch (angular.y) rates in rad/s."""
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.linear.z = (float(v) for v in linear)
    msg.angular.z, msg.angular.y = float(yaw_rate), float(pitch_rate)
    return msg


# the message types of the sensory command kinds a backend's spec names (sugarl_ros.core.backends.spec)
SENSORY_MESSAGES = {"twist": Twist, "cell": UInt16}


def sensory_payload(kind: str, msg):
    """The plain payload of a sensory command message: a Twist's ((linear), (angular)), a cell's int."""
    if kind == "twist":
        return (msg.linear.x, msg.linear.y, msg.linear.z), (msg.angular.x, msg.angular.y, msg.angular.z)
    return int(msg.data)


def sensory_message(kind: str, payload):
    """The message of a sensory command payload (`sensory_payload`'s inverse)."""
    if kind == "twist":
        (lx, ly, lz), (ax, ay, az) = payload
        msg = Twist()
        msg.linear.x, msg.linear.y, msg.linear.z = float(lx), float(ly), float(lz)
        msg.angular.x, msg.angular.y, msg.angular.z = float(ax), float(ay), float(az)
        return msg
    return UInt16(data=int(payload))


def sensory_action_twist(action: np.ndarray, dt: float, limits: CameraLimits) -> Twist:
    """The Twist that asks for a normalised sensory action over one agent step of dt seconds."""
    return twist(*sensory_action_to_twist(action, dt, limits))


def step_info(obs, counters) -> StepInfo:
    """sim/step_info of a bridge observation (`sim_bridge.bridge.Observation`) with the bridge's rejection
    counters: the episode and step, the reward and end flags of the step just taken, the actions as applied."""
    info = StepInfo(episode_id=obs.episode_id, step=obs.step, reward=obs.reward, terminated=obs.terminated,
                    truncated=obs.truncated, success=obs.success,
                    motor_action=[float(v) for v in obs.motor_action] if obs.step > 0 else [],
                    rejected_motor_commands=counters.rejected_motor_commands,
                    clipped_motor_commands=counters.clipped_motor_commands, rejected_cmd_vel=counters.rejected_cmd_vel)
    info.sensory_action = fixed_length(obs.sensory_action, np.float32, "sensory_action")
    info.camera_delta = fixed_length(obs.camera_delta, np.float64, "camera_delta")
    info.header.stamp = to_time(obs.stamp_ns)
    return info


STEP_INFO_SLOTS = 5   # StepInfo's sensory_action and camera_delta: float32[5] / float64[5]


def fixed_length(values, dtype, field: str) -> np.ndarray:
    """A backend's sensory values in one of StepInfo's fixed-size fields: zero-padded to its 5 slots (rclpy
    takes a shorter array and serialises memory past its end; a learner reads the first `sensory_dim`);
    ValueError for more than 5."""
    values = np.asarray(values, dtype).ravel()
    if values.size > STEP_INFO_SLOTS:
        raise ValueError(f"sim/step_info {field} has {STEP_INFO_SLOTS} slots, the backend gave {values.size} values")
    out = np.zeros(STEP_INFO_SLOTS, dtype)
    out[: values.size] = values
    return out


def pvm_observation(fused: np.ndarray, mode: str, valid: list[bool], poses: list[np.ndarray], stamps: list[int],
                    stamp_ns: int, frame_id: str = OPTICAL_FRAME, channels: int = 3) -> PvmObservation:
    """pvm/observation of a fused PVM observation (C,H,W) or (B,c,H,W) uint8 of frames with `channels` (3 RGB,
    1 grey: mono8 frames), with its B source slots."""
    from sugarl_ros.core.pvm import to_frames   # core.pvm imports torch: the recorder and bridge start without it

    msg = PvmObservation(mode=mode, num_frames=len(valid), valid=[bool(v) for v in valid])
    msg.header.stamp = to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.frames = [frame_to_image(frame, stamp_ns, frame_id) for frame in to_frames(fused, mode, channels)]
    msg.poses = [matrix_to_pose(t) for t in poses]
    msg.stamps = [to_time(s) for s in stamps]
    return msg


def pvm_observation_to_numpy(msg: PvmObservation) -> np.ndarray:
    """The observation the agent acts on, from pvm/observation; ValueError for malformed frames."""
    from sugarl_ros.core.pvm import from_frames

    if not msg.frames:
        raise ValueError("pvm/observation has no frames")
    frames = [image_to_numpy(f) for f in msg.frames]
    if any(f.ndim != 3 or f.shape != frames[0].shape for f in frames):
        raise ValueError(f"pvm/observation frames differ in size or are not colour images: {[f.shape for f in frames]}")
    return from_frames(np.stack(frames), msg.mode)


def take_ready(subscription) -> list:
    """The messages already delivered to `subscription`, taken now without waiting for the executor.

    A callback that handles one piece of an observation set takes the rest this way: one executor wake
    for the whole set instead of one per message (an executor that had them ready finds nothing left
    and calls nothing)."""
    taken = []
    while True:
        with subscription.handle:
            message = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if message is None:
            return taken
        taken.append(message[0])


def with_rest_of_set(topic: str, msg, subscriptions: dict) -> list:
    """(topic, message) of the piece a callback got, then of every piece already delivered to
    `subscriptions` (topic -> subscription), taken now (`take_ready`): one wake for the whole set."""
    return [(topic, msg)] + [(other, piece) for other, sub in subscriptions.items() for piece in take_ready(sub)]


def ros_argv(argv: list[str] | None = None) -> list[str]:
    """argv with a bare `--params-file F` moved behind `--ros-args`, as `ros2 run ... --ros-args --params-file F` would pass it."""
    argv = list(sys.argv if argv is None else argv)
    if "--ros-args" in argv or "--params-file" not in argv:
        return argv
    i = argv.index("--params-file")
    if i + 1 >= len(argv):
        raise SystemExit("--params-file needs a YAML file path")
    path = argv[i + 1]
    return argv[:i] + argv[i + 2:] + ["--ros-args", "--params-file", path]


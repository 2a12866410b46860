"""What the camera adapter makes of a live camera (pure: numpy; cv2 is imported when an image is first
resized): any common image encoding decoded to RGB, centre-cropped to the agent's aspect ratio and resized
to its input, the intrinsics K scaled with it, the camera's pose from a pan-tilt unit's joint angles and a
fixed mount, and the newest-frame slot that drops (and counts) the frames a fixed rate does not use.

Encodings (sensor_msgs/image_encodings): rgb8, bgr8, mono8 (grey, repeated into 3 channels), rgba8 and
bgra8 (alpha dropped), yuv422 (UYVY byte order, as ROS names it) and yuv422_yuy2 (YUYV), converted with
the BT.601 full-range equations. Any other encoding is refused by name (`InputRejected`).

A pan-tilt camera's pose (REP-103 frames, as `core.camera`): the mount's world pose (`mount_xyz`,
`mount_rpy_deg`: roll, pitch, yaw applied as Rz(yaw) Ry(pitch) Rx(roll)) then the pan joint about the
mount's z axis and the tilt joint about the panned y axis (positive tilt looks down), then the body-to-optical
rotation: world_from_optical = [R_mount Rz(pan) Ry(tilt) BODY_FROM_OPTICAL | mount_xyz].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sugarl_ros.core import params
from sugarl_ros.core.camera import BODY_FROM_OPTICAL, CameraLimits, CameraPose, rot_y, rot_z, wrap_angle
from sugarl_ros.core.checks import InputRejected

# encoding -> bytes per pixel
ENCODINGS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4, "yuv422": 2, "yuv422_yuy2": 2}
POSE_SOURCES = ("fixed", "pose", "joints")
IMAGE_QOS = ("reliable", "best_effort")


@dataclass(frozen=True)
class AdapterConfig:
    """The camera adapter's parameters (config/camera_adapter.yaml)."""

    image_topic: str = "image"              # the camera driver's sensor_msgs/Image (e.g. /my_camera/image_raw)
    image_qos: str = "reliable"             # the driver's QoS: reliable (REP 2003's default) | best_effort (sensor data)
    camera_info_topic: str = ""             # its sensor_msgs/CameraInfo ('' : none; then no camera/camera_info is published)
    depth_topic: str = ""                   # a depth image (32FC1 m or 16UC1 mm) registered to the image ('' : none)
    pose_source: str = "fixed"              # fixed: fixed_xyz/fixed_rpy_deg | pose: a PoseStamped topic | joints: JointState + mount
    pose_topic: str = "pose"                # geometry_msgs/PoseStamped of the optical frame in the world (pose_source pose)
    joint_state_topic: str = "joint_states"  # sensor_msgs/JointState of the pan-tilt unit (pose_source joints)
    pan_joint: str = "pan"                  # its pan joint's name (about the mount's z axis)
    tilt_joint: str = "tilt"                # its tilt joint's name (about the panned y axis; positive looks down)
    mount_xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])     # the pan-tilt centre in the world (m)
    mount_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # the mount's roll, pitch, yaw (deg)
    fixed_xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])     # the camera's position (pose_source fixed)
    fixed_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # its roll, pitch, yaw (deg; fixed)
    image_width: int = 84                   # the agent's input width (the shared value the policy is built with)
    image_height: int = 84                  # the agent's input height
    rate_hz: float = 10.0                   # observation sets a second (each from the newest image)
    stale_after_s: float = 0.5              # no image for this long is said once (sets resume with the images)
    episode_s: float = 0.0                  # an episode's length (s); 0: one episode that never ends
    pvm_mode: str = "stack"                 # the PVM the pvm node runs (reproject needs depth, K and a pose source)
    camera_max_translation: float = 0.01    # the checkpoint's per-step limits (the policy's): a step_info's sensory_action
    camera_max_rotation_deg: float = 5.0    # is the camera's measured motion over the step, normalised by them

    def __post_init__(self) -> None:
        if self.image_qos not in IMAGE_QOS:
            raise ValueError(f"parameter image_qos must be one of {IMAGE_QOS}, got {self.image_qos!r}")
        if self.pose_source not in POSE_SOURCES:
            raise ValueError(f"parameter pose_source must be one of {POSE_SOURCES}, got {self.pose_source!r}")
        for name in ("mount_xyz", "mount_rpy_deg", "fixed_xyz", "fixed_rpy_deg"):
            values = getattr(self, name)
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise ValueError(f"parameter {name} must be 3 finite numbers, got {list(values)}")
        if self.image_width < 1 or self.image_height < 1:
            raise ValueError(f"parameters image_width and image_height must be >= 1, got {self.image_width}x{self.image_height}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"parameter rate_hz must be a positive number, got {self.rate_hz}")
        if not (self.stale_after_s > 0 and self.episode_s >= 0):
            raise ValueError(f"parameters stale_after_s must be > 0 and episode_s >= 0, got {self.stale_after_s}, {self.episode_s}")
        try:
            self.limits
        except ValueError as exc:
            raise ValueError(f"parameters camera_max_translation and camera_max_rotation_deg: {exc}") from None
        if self.pvm_mode == "reproject" and (self.pose_source == "fixed" or not self.depth_topic or not self.camera_info_topic):
            raise ValueError("pvm_mode reproject needs a pose source (pose_source pose or joints), depth_topic and "
                             f"camera_info_topic; got pose_source {self.pose_source!r}, depth_topic {self.depth_topic!r}, "
                             f"camera_info_topic {self.camera_info_topic!r}")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the published images."""
        return self.image_width, self.image_height

    @property
    def limits(self) -> CameraLimits:
        """The checkpoint's per-step camera limits (the policy's `camera_max_*`)."""
        return CameraLimits(max_translation=self.camera_max_translation, max_rotation_deg=self.camera_max_rotation_deg)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


def measured_motion(before: np.ndarray, after: np.ndarray, limits: CameraLimits) -> tuple[np.ndarray, np.ndarray]:
    """The camera's motion between two world_from_optical poses as a step_info reports it (the bridge's
    "as actually applied", here as measured by the pose source): (the normalised sensory action (5,) in [-1,
    1], the motion (5,): metres along the earlier body frame's x, y, z, then radians of yaw and pitch)."""
    a, b = CameraPose.from_optical(before), CameraPose.from_optical(after)
    delta = np.concatenate([a.world_from_body.T @ (b.position - a.position), [wrap_angle(b.yaw - a.yaw), b.pitch - a.pitch]])
    return np.clip(delta / limits.step_limits, -1.0, 1.0), delta


def _rows(data, width: int, height: int, step: int, pixel_bytes: int, encoding: str) -> np.ndarray:
    """The (height, width * pixel_bytes) bytes of an image, its row padding removed; InputRejected where the
    fields do not describe the data."""
    if width <= 0 or height <= 0:
        raise InputRejected("image_empty", f"image of {width}x{height} ({encoding})")
    if step < width * pixel_bytes:
        raise InputRejected("image_step", f"step {step} for {width} {encoding} pixels a row ({pixel_bytes} bytes each)")
    buffer = np.frombuffer(data, np.uint8)
    if buffer.size != height * step:
        raise InputRejected("image_data_length", f"{buffer.size} bytes of {encoding} data, {height}x{step} expected")
    return buffer.reshape(height, step)[:, : width * pixel_bytes]


def _yuv422_to_rgb(rows: np.ndarray, width: int, yuyv: bool) -> np.ndarray:
    pairs = rows.reshape(rows.shape[0], width // 2, 4).astype(np.float32)
    if yuyv:   # Y0 U Y1 V
        y0, u, y1, v = (pairs[..., i] for i in range(4))
    else:      # U Y0 V Y1 (UYVY: ROS's yuv422)
        u, y0, v, y1 = (pairs[..., i] for i in range(4))
    y = np.stack([y0, y1], axis=-1).reshape(rows.shape[0], width)
    u, v = np.repeat(u, 2, axis=1) - 128.0, np.repeat(v, 2, axis=1) - 128.0
    rgb = np.stack([y + 1.402 * v, y - 0.344136 * u - 0.714136 * v, y + 1.772 * u], axis=-1)
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def decode(data, encoding: str, width: int, height: int, step: int) -> np.ndarray:
    """An image message's pixels as (height, width, 3) uint8 RGB; InputRejected names an encoding this
    adapter does not read, or fields that do not fit the data."""
    if encoding not in ENCODINGS:
        raise InputRejected("image_encoding", f"encoding {encoding!r} is not one the camera adapter reads "
                                              f"({', '.join(ENCODINGS)})")
    if encoding.startswith("yuv422") and width % 2:
        raise InputRejected("image_width_odd", f"a {encoding} image has pixel pairs: width {width} is odd")
    rows = _rows(data, width, height, step, ENCODINGS[encoding], encoding)
    if encoding.startswith("yuv422"):
        return _yuv422_to_rgb(rows, width, yuyv=encoding == "yuv422_yuy2")
    pixels = rows.reshape(height, width, ENCODINGS[encoding])
    if encoding == "mono8":
        return np.repeat(pixels, 3, axis=2)
    if encoding.startswith("bgr"):
        return np.ascontiguousarray(pixels[..., 2::-1])
    return np.ascontiguousarray(pixels[..., :3])


def agent_image(data, encoding: str, width: int, height: int, step: int, size: tuple[int, int]) -> np.ndarray:
    """`crop_resize(decode(...), size)`, byte for byte, made in the cheap order: the source's pixels are cut and
    resized where they lie, and only the small image gets its channels put in RGB order (area averaging
    treats each channel alike, so the order changes no value): no full-size copy is made. yuv422, whose
    colours come from pixel pairs, is converted first."""
    if encoding not in ENCODINGS or encoding.startswith("yuv422"):
        return crop_resize(decode(data, encoding, width, height, step), size)
    pixels = _rows(data, width, height, step, ENCODINGS[encoding], encoding).reshape(height, width, ENCODINGS[encoding])
    small = crop_resize(pixels, size).reshape(size[1], size[0], ENCODINGS[encoding])
    if encoding == "mono8":
        return np.repeat(small, 3, axis=2)
    return np.ascontiguousarray(small[..., 2::-1] if encoding.startswith("bgr") else small[..., :3])


def decode_depth(data, encoding: str, width: int, height: int, step: int) -> np.ndarray:
    """A depth image as (height, width) float32 metres: 32FC1 (m) or 16UC1 (mm; 0, no reading, stays 0)."""
    kinds = {"32FC1": (4, np.float32, 1.0), "16UC1": (2, np.uint16, 1e-3)}
    if encoding not in kinds:
        raise InputRejected("depth_encoding", f"depth encoding {encoding!r}: 32FC1 (m) or 16UC1 (mm) expected")
    size, dtype, scale = kinds[encoding]
    rows = _rows(data, width, height, step, size, encoding)
    depth = np.ascontiguousarray(rows).view(dtype).reshape(height, width).astype(np.float32) * np.float32(scale)
    return np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0)


def crop_box(width: int, height: int, out_width: int, out_height: int) -> tuple[int, int, int, int]:
    """(x0, y0, w, h) of the centred crop of a width x height image with the output's aspect ratio."""
    if width * out_height > height * out_width:   # wider than the output: cut the sides
        w = max(1, round(height * out_width / out_height))
        return (width - w) // 2, 0, w, height
    h = max(1, round(width * out_height / out_width))
    return 0, (height - h) // 2, width, h


def crop_resize(image: np.ndarray, size: tuple[int, int], nearest: bool = False) -> np.ndarray:
    """The centred crop of `image` (H, W[, C]) with the aspect ratio of `size` (w, h), resized to it (area
    averaging; `nearest` for depth, whose averages across an edge are no distance at all)."""
    import cv2

    x0, y0, w, h = crop_box(image.shape[1], image.shape[0], *size)
    crop = image[y0:y0 + h, x0:x0 + w]
    if crop.shape[1::-1] == tuple(size):
        return np.ascontiguousarray(crop)
    return cv2.resize(crop, tuple(size), interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def scale_intrinsics(k: np.ndarray, width: int, height: int, size: tuple[int, int]) -> np.ndarray:
    """K of the crop-and-resize `crop_resize` makes of a width x height image (pixel-centre convention)."""
    x0, y0, w, h = crop_box(width, height, *size)
    sx, sy = size[0] / w, size[1] / h
    out = np.array(k, np.float64).reshape(3, 3).copy()
    out[0, 0], out[1, 1] = out[0, 0] * sx, out[1, 1] * sy
    out[0, 1] *= sx
    out[0, 2] = (out[0, 2] - x0 + 0.5) * sx - 0.5
    out[1, 2] = (out[1, 2] - y0 + 0.5) * sy - 0.5
    return out


def rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rpy_matrix(rpy_deg) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) of (roll, pitch, yaw) in degrees (REP-103's fixed-axis rpy)."""
    roll, pitch, yaw = (math.radians(v) for v in rpy_deg)
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def fixed_pose(xyz, rpy_deg) -> np.ndarray:
    """4x4 world_from_optical of a camera body at `xyz` turned by `rpy_deg` (x forward, z up)."""
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(rpy_deg) @ BODY_FROM_OPTICAL
    t[:3, 3] = xyz
    return t


def pan_tilt_pose(pan: float, tilt: float, mount_xyz, mount_rpy_deg) -> np.ndarray:
    """4x4 world_from_optical of a pan-tilt camera at joint angles (rad) on its mount (module docstring)."""
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(mount_rpy_deg) @ rot_z(pan) @ rot_y(tilt) @ BODY_FROM_OPTICAL
    t[:3, 3] = mount_xyz
    return t


def joint_angles(names, positions, pan_joint: str, tilt_joint: str) -> tuple[float, float]:
    """(pan, tilt) in rad from a JointState's names and positions; InputRejected names a missing joint or
    a value that is not finite."""
    names, positions = list(names), list(positions)
    if len(names) != len(positions):
        raise InputRejected("joint_state_lengths", f"JointState with {len(names)} names and {len(positions)} positions")
    angles = []
    for joint in (pan_joint, tilt_joint):
        if joint not in names:
            raise InputRejected("joint_state_missing", f"JointState has no joint {joint!r} (it has {names})")
        value = float(positions[names.index(joint)])
        if not math.isfinite(value):
            raise InputRejected("joint_state_values", f"JointState position of {joint!r} is {value}")
        angles.append(value)
    return angles[0], angles[1]


@dataclass
class RateSlots:
    """Which camera frames make sets at a fixed rate that waits for no tick: time is cut into slots of `period` s
    and the first frame of each slot makes that slot's set at once (latency: the processing alone); the frames
    after it in the slot are dropped and counted, never queued (and those that never reached the node, by the
    driver's sequence numbers, counted as missed). A slot with no frame is skipped, never made up with a
    burst."""

    period: float
    next_due: float | None = None
    arrived: float = -math.inf   # when the newest frame came (s of the node's clock)
    received: int = 0
    used: int = 0
    dropped: int = 0
    missed: int = 0                # frames the driver published that never came: gaps in its sequence numbers
    sequence: int | None = None    # the driver's publication sequence number of the newest frame

    def offer(self, now: float, sequence: int | None = None) -> bool:
        """A frame came at `now`: whether it makes a set (the first of its slot; the next is then due at the next
        slot's start). `sequence`, the driver's publication sequence number where the middleware gives it,
        counts the frames in between that never came as missed: a newest-only reader overwrites the frames
        that arrive while the node works (they were dropped unseen), and transport loses some. A number that
        does not rise (a restarted driver) starts the count afresh."""
        if sequence is not None:
            if self.sequence is not None and sequence > self.sequence + 1:
                self.missed += sequence - self.sequence - 1
            self.sequence = sequence
        self.arrived, self.received = now, self.received + 1
        if self.next_due is not None and now < self.next_due:
            self.dropped += 1
            return False
        following = (now if self.next_due is None else self.next_due) + self.period
        self.next_due = following if following > now else now + self.period
        self.used += 1
        return True

    def age(self, now: float) -> float:
        """Seconds since the newest frame came (inf before the first)."""
        return now - self.arrived


@dataclass
class EpisodeClock:
    """The adapter's episodes: step 0, 1, ... of episode 0, and with `episode_s` > 0 a new episode (step 0)
    after each `episode_s`, its last set truncated."""

    episode_s: float = 0.0
    episode_id: int = 0
    step: int = -1
    started: float | None = None
    _over: bool = False

    def next(self, now: float) -> tuple[int, int, bool]:
        """(episode_id, step, truncated) of the next set published at `now` (s)."""
        if self.started is None:
            self.started = now
        elif self.step >= 0 and self._over:
            self.episode_id, self.step, self.started = self.episode_id + 1, -1, now
        self.step += 1
        self._over = self.episode_s > 0 and now - self.started >= self.episode_s
        return self.episode_id, self.step, self._over


def params_yaml() -> str:
    return params.ros_params_yaml(AdapterConfig, "camera_adapter", "python -m sugarl_ros.core.camera_input > config/camera_adapter.yaml")


if __name__ == "__main__":
    from sugarl_ros.core import camera_input   # the importable module (not __main__), so the header names it

    print(camera_input.params_yaml(), end="")

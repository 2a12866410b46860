"""Pure 5-DoF camera kinematics: pose state, per-step clamped motion, workspace.

Frames follow ROS conventions:
- body frame (REP-103): x forward, y left, z up; the camera has no roll.
- optical frame (REP-103 camera): z forward, x right, y down.
- MuJoCo camera frame: x right, y up, looking along -z.

Yaw (pan) turns about the world vertical and pitch (tilt) about the body y
axis, so the orientation is R_world_body = Rz(yaw) @ Ry(pitch) and roll stays
zero. Positive pitch turns the optical axis down (right-hand rule about +y).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Columns: optical x, y, z expressed in the body frame.
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# MuJoCo camera axes from optical axes: y and z flip.
OPTICAL_FROM_MUJOCO = np.diag([1.0, -1.0, -1.0])
SENSORY_DIM = 5  # x, y, z translation; yaw; pitch


@dataclass(frozen=True)
class CameraLimits:
    """Per-step motion limits, workspace box and pitch range of the camera.

    Defaults are the paper's Robosuite setting: 0.01 m along each body axis and
    5 degrees in yaw and in pitch per agent step.
    """

    max_translation: float = 0.01                                  # m per agent step along each body axis
    max_rotation_deg: float = 5.0                                  # deg per agent step in yaw and in pitch
    workspace_min: tuple[float, float, float] = (-0.8, -1.6, 0.9)  # lower corner of the camera's box (world, m)
    workspace_max: tuple[float, float, float] = (0.8, 1.6, 1.9)    # upper corner of the camera's box (world, m)
    pitch_min_deg: float = -45.0                                   # lowest pitch; positive pitch looks down
    pitch_max_deg: float = 85.0                                    # highest pitch

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_translation) and self.max_translation > 0):
            raise ValueError(f"camera max_translation must be a positive finite number, got {self.max_translation}")
        if not (math.isfinite(self.max_rotation_deg) and 0 < self.max_rotation_deg <= 90):
            raise ValueError(f"camera max_rotation_deg must be in (0, 90], got {self.max_rotation_deg}")
        lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)):
            raise ValueError(f"camera workspace_min/max must be 3 finite numbers, got {self.workspace_min}, {self.workspace_max}")
        if np.any(lo >= hi):
            raise ValueError(f"camera workspace_min {self.workspace_min} must be below workspace_max {self.workspace_max} on every axis")
        if not (-90 <= self.pitch_min_deg < self.pitch_max_deg <= 90):
            raise ValueError(f"camera pitch range must satisfy -90 <= min < max <= 90, got [{self.pitch_min_deg}, {self.pitch_max_deg}]")

    @property
    def max_rotation(self) -> float:
        """Per-step yaw/pitch limit in radians."""
        return math.radians(self.max_rotation_deg)

    @property
    def step_limits(self) -> np.ndarray:
        """Per-step limit of each sensory dimension: metres x3, radians x2."""
        return np.array([self.max_translation] * 3 + [self.max_rotation] * 2)


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (MuJoCo's order)."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat_wxyz(m: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternion with w >= 0 of a rotation matrix."""
    m = np.asarray(m, float)
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


@dataclass
class CameraPose:
    """Roll-free camera pose: position of the optical centre, yaw and pitch (rad)."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    pitch: float = 0.0

    def copy(self) -> "CameraPose":
        return CameraPose(self.position.copy(), self.yaw, self.pitch)

    @property
    def world_from_body(self) -> np.ndarray:
        return rot_z(self.yaw) @ rot_y(self.pitch)

    @property
    def world_from_optical(self) -> np.ndarray:
        """4x4 homogeneous pose of the optical frame in the world."""
        t = np.eye(4)
        t[:3, :3] = self.world_from_body @ BODY_FROM_OPTICAL
        t[:3, 3] = self.position
        return t

    @property
    def mujoco_quat(self) -> np.ndarray:
        """(w, x, y, z) orientation of the MuJoCo camera frame in the world."""
        return matrix_to_quat_wxyz(self.world_from_body @ BODY_FROM_OPTICAL @ OPTICAL_FROM_MUJOCO)

    @classmethod
    def looking_along(cls, position: np.ndarray, forward: np.ndarray) -> "CameraPose":
        """Roll-free pose at `position` whose optical axis points along the unit vector `forward`."""
        yaw = math.atan2(forward[1], forward[0])
        pitch = -math.asin(float(np.clip(forward[2], -1.0, 1.0)))
        return cls(np.asarray(position, float).copy(), yaw, pitch)

    @classmethod
    def from_mujoco(cls, position: np.ndarray, quat_wxyz: np.ndarray) -> "CameraPose":
        """Roll-free pose looking where a MuJoCo camera looks (its roll is dropped)."""
        return cls.looking_along(position, -quat_wxyz_to_matrix(quat_wxyz)[:, 2])

    @classmethod
    def from_optical(cls, world_from_optical: np.ndarray) -> "CameraPose":
        """Roll-free pose of a 4x4 optical-frame pose (`world_from_optical`'s inverse; a roll is dropped)."""
        return cls.looking_along(world_from_optical[:3, 3], world_from_optical[:3, 2])


def wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def apply_sensory_action(pose: CameraPose, action: np.ndarray, limits: CameraLimits) -> tuple[CameraPose, np.ndarray]:
    """Move the camera by a normalised 5-DoF action in [-1, 1] (scaled by the per-step limits).

    Translation is along the body axes at the start of the step. The result is
    clamped to the workspace box and pitch range. Returns the new pose and the
    motion actually applied, in physical units [dx, dy, dz (body, m), dyaw, dpitch (rad)].
    """
    action = np.clip(np.asarray(action, float), -1.0, 1.0)
    delta = action * limits.step_limits
    rotation = pose.world_from_body
    position = np.clip(pose.position + rotation @ delta[:3], limits.workspace_min, limits.workspace_max)
    pitch = float(np.clip(pose.pitch + delta[4], math.radians(limits.pitch_min_deg), math.radians(limits.pitch_max_deg)))
    yaw = wrap_angle(pose.yaw + delta[3])
    applied = np.concatenate([rotation.T @ (position - pose.position), [wrap_angle(yaw - pose.yaw), pitch - pose.pitch]])
    return CameraPose(position, yaw, pitch), applied


def twist_to_sensory_action(linear: np.ndarray, yaw_rate: float, pitch_rate: float, dt: float, limits: CameraLimits) -> np.ndarray:
    """Integrate a body-frame velocity over one step and normalise by the limits (clamped to [-1, 1])."""
    delta = np.array([*np.asarray(linear, float), yaw_rate, pitch_rate]) * dt
    return np.clip(delta / limits.step_limits, -1.0, 1.0)


def sensory_action_to_twist(action: np.ndarray, dt: float, limits: CameraLimits) -> tuple[np.ndarray, float, float]:
    """The body-frame velocity (linear m/s (3,), yaw rate, pitch rate in rad/s) that asks for a normalised
    sensory action (clamped to [-1, 1]) over one step of dt seconds: the inverse of twist_to_sensory_action."""
    velocity = np.clip(np.asarray(action, float), -1.0, 1.0) * limits.step_limits / dt
    return velocity[:3], float(velocity[3]), float(velocity[4])


def intrinsics(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """3x3 pinhole K of a MuJoCo camera (square pixels, OpenCV pixel-centre convention)."""
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def in_view(world_from_optical: np.ndarray, k: np.ndarray, width: int, height: int, point: np.ndarray) -> bool:
    """Whether a world point lies in front of the camera and projects inside its image (pinhole K,
    OpenCV pixel centres; occlusion not considered)."""
    c = world_from_optical[:3, :3].T @ (np.asarray(point, float) - world_from_optical[:3, 3])
    if c[2] <= 0:
        return False
    u, v = k[0, 0] * c[0] / c[2] + k[0, 2], k[1, 1] * c[1] / c[2] + k[1, 2]
    return bool(-0.5 <= u < width - 0.5 and -0.5 <= v < height - 0.5)


def gaze_point(world_from_optical: np.ndarray, table_z: float) -> np.ndarray | None:
    """Where the optical axis (+z of the optical frame) meets the plane z = table_z; None if it points away."""
    origin, axis = world_from_optical[:3, 3], world_from_optical[:3, 2]
    if axis[2] >= -1e-6:
        return None
    t = (table_z - origin[2]) / axis[2]
    return origin + t * axis

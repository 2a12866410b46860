"""What a node accepts from a topic (pure: the messages are read by their fields, no rclpy imported).

Every node that subscribes holds input to one standard (DESIGN.md "Bad input"): a message that
breaks a rule below raises `InputRejected` with a `kind` (a short name, the same for every message
broken the same way) and a message naming the topic and the reason. The node counts it in its
`Rejections` (on /diagnostics as `rejected.<kind>`), logs the first of each kind only, drops the
message, and goes on: a hostile or broken publisher cannot crash a node, flood its log or make it
publish or record anything invalid.

- stamps: not zero, not more than `FUTURE_S` ahead of the node's clock (a set far in the future would
  make every real one look late);
- images: rgb8/bgr8 colour, mono8 grey, 8UC<n> (a frame history) or 32FC1 depth as expected, width and height > 0, step = width x pixel
  size, data = height x step bytes, the same size as the first image the node took; depth finite
  and not negative;
- camera info: K finite, with positive focal lengths (all zero is "no calibration");
- poses: finite, with a unit quaternion (within `UNIT_TOLERANCE`);
- step info: finite reward, step and episode id not negative, and never going back: an episode
  older than the newest one taken, or a step not after the newest taken in that episode;
- PVM observations: the mode and frame count the agent takes, and every array its fields promise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

NS_PER_S = 1_000_000_000
FUTURE_S = 60.0            # how far (s of the node's clock) a stamp may be ahead: a few resets and steps of slack
UNIT_TOLERANCE = 1e-3      # |1 - |q|| allowed for a quaternion (float32 poses are ~1e-7 off)
# mono8: grey frames (the Atari canvas); 8UC<n>: n 8-bit channels (a crop's frame history: 4 grey frames, 8UC4)
STACKED = {f"8UC{n}": n for n in range(1, 17)}
COLOUR, DEPTH = ("rgb8", "bgr8", "mono8", *STACKED), ("32FC1",)
PIXEL_BYTES = {"rgb8": 3, "bgr8": 3, "mono8": 1, "32FC1": 4, **STACKED}


def frame_encoding(channels: int) -> str:
    """The encoding of a uint8 frame of `channels` channels: rgb8 (3), mono8 (1) or 8UC<channels>."""
    return {3: "rgb8", 1: "mono8"}.get(channels, f"8UC{channels}")


class InputRejected(ValueError):
    """Input that must not be used; `kind` names the reason for the counters and the log."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass
class Rejections:
    """Counts of rejected input by kind; `first(kind)` is true right after the first (the one to log)."""

    reasons: dict[str, int] = field(default_factory=dict)

    def count(self, kind: str) -> None:
        self.reasons[kind] = self.reasons.get(kind, 0) + 1

    def first(self, kind: str) -> bool:
        """True right after the first event of a kind (the one to log)."""
        return self.reasons.get(kind) == 1

    def reject(self, exc: InputRejected) -> bool:
        """Count a rejection; True when it is the first of its kind."""
        self.count(exc.kind)
        return self.first(exc.kind)

    def said(self, exc: InputRejected) -> str | None:
        """Count a rejection; the line to log when it is the first of its kind, else None."""
        if self.reject(exc):
            return f"rejected: {exc} (further '{exc.kind}' rejections are only counted, on /diagnostics)"
        return None

    @property
    def total(self) -> int:
        return sum(self.reasons.values())

    def values(self) -> dict[str, int]:
        """The counts as /diagnostics values."""
        return {"rejected": self.total, **{f"rejected.{k}": n for k, n in sorted(self.reasons.items())}}


def _stem(topic: str) -> str:
    return topic.rsplit("/", 1)[-1] or topic


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def check_stamp(topic: str, stamp: int, clock_ns: int) -> None:
    """A stamp that is not zero and not far ahead of the node's clock (`clock_ns` 0: no clock yet)."""
    if stamp <= 0:
        raise InputRejected(f"{_stem(topic)}_stamp_zero", f"{topic}: stamp {stamp} ns (zero or before the epoch)")
    if clock_ns > 0 and stamp > clock_ns + FUTURE_S * NS_PER_S:
        raise InputRejected(f"{_stem(topic)}_stamp_future",
                            f"{topic}: stamp {stamp} ns is {(stamp - clock_ns) / NS_PER_S:.0f} s ahead of the clock")


def check_image(topic: str, msg, encodings: tuple[str, ...] = COLOUR, size: tuple[int, int] | None = None) -> None:
    """An Image of one of `encodings` whose fields agree with its data (and of `size` (w, h), if given)."""
    kind = _stem(topic)
    if msg.encoding not in encodings:
        raise InputRejected(f"{kind}_encoding", f"{topic}: encoding {msg.encoding!r}, expected one of {list(encodings)}")
    if msg.width <= 0 or msg.height <= 0:
        raise InputRejected(f"{kind}_empty", f"{topic}: image of {msg.width}x{msg.height}")
    if msg.step != msg.width * PIXEL_BYTES[msg.encoding]:
        raise InputRejected(f"{kind}_step", f"{topic}: step {msg.step} for {msg.width} {msg.encoding} pixels a row")
    if len(msg.data) != msg.height * msg.step:
        raise InputRejected(f"{kind}_data_length", f"{topic}: {len(msg.data)} bytes of data, {msg.height}x{msg.step} expected")
    if size is not None and (msg.width, msg.height) != tuple(size):
        raise InputRejected(f"{kind}_size_changed", f"{topic}: {msg.width}x{msg.height}, the first image was {size[0]}x{size[1]}")


def check_depth(topic: str, depth: np.ndarray) -> None:
    """Depth in metres: finite and not negative."""
    if not np.all(np.isfinite(depth)) or np.any(depth < 0):
        raise InputRejected(f"{_stem(topic)}_values", f"{topic}: depth with NaN, inf or negative values")


def check_camera_info(topic: str, msg) -> np.ndarray:
    """The intrinsics K (3x3) of a CameraInfo: finite, positive focal lengths."""
    k = np.asarray(msg.k, np.float64)
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0:
        raise InputRejected(f"{_stem(topic)}_k", f"{topic}: K {list(k)} is not a calibration (non-finite or fx, fy <= 0)")
    return k.reshape(3, 3)


def check_pose(topic: str, pose) -> None:
    """A Pose with a finite position and a unit quaternion."""
    p, o = pose.position, pose.orientation
    values = (p.x, p.y, p.z, o.w, o.x, o.y, o.z)
    if not all(math.isfinite(v) for v in values):
        raise InputRejected(f"{_stem(topic)}_not_finite", f"{topic}: pose with NaN or inf")
    norm = math.sqrt(o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z)
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise InputRejected(f"{_stem(topic)}_quaternion", f"{topic}: orientation quaternion of norm {norm:.6g}, not 1")


def depth_values(msg) -> np.ndarray:
    """The metres of a 32FC1 Image whose fields `check_image` accepted."""
    return np.frombuffer(bytes(msg.data), ">f4" if msg.is_bigendian else "<f4").reshape(msg.height, msg.width)


def check_piece(topic: str, msg, clock_ns: int, image_size: tuple[int, int] | None = None,
                order: "StepOrder | None" = None) -> None:
    """One piece of an observation set, or a command, on a DESIGN.md stream (`topic` ends with its name)."""
    check_stamp(topic, stamp_ns(msg.header.stamp), clock_ns)
    if topic.endswith("camera/image_raw"):
        check_image(topic, msg, COLOUR, image_size)
    elif topic.endswith("camera/depth"):
        check_image(topic, msg, DEPTH, image_size)
        check_depth(topic, depth_values(msg))
    elif topic.endswith("camera/camera_info"):
        check_camera_info(topic, msg)
    elif topic.endswith("camera/pose"):
        check_pose(topic, msg.pose)
    elif topic.endswith("sim/step_info") and order is not None:
        order.check(topic, msg, stamp_ns(msg.header.stamp))


class StepOrder:
    """The newest (episode, step) a node took from sim/step_info: the bridge's episodes and steps never go
    back, so a step info that does is of another episode (or a replayed one) and rejected."""

    def __init__(self) -> None:
        self.newest: tuple[int, int, int] | None = None   # (episode, step, stamp)

    def check(self, topic: str, msg, stamp: int) -> None:
        if not math.isfinite(msg.reward) or msg.step < 0 or msg.episode_id < 0:
            raise InputRejected("step_info_values", f"{topic}: reward {msg.reward}, step {msg.step}, episode {msg.episode_id}")
        if self.newest is None or stamp == self.newest[2]:
            return          # the first, or a repeat of the newest set (the bridge republishes)
        episode, step, newest_stamp = self.newest
        if stamp > newest_stamp and (msg.episode_id < episode or (msg.episode_id == episode and msg.step <= step)):
            raise InputRejected("step_info_other_episode",
                                f"{topic}: episode {msg.episode_id} step {msg.step} at stamp {stamp} ns comes after "
                                f"episode {episode} step {step}: episodes and steps never go back")

    def taken(self, episode: int, step: int, stamp: int) -> None:
        """The step info of a set the node used (a complete one: a lone piece must not move the order)."""
        if self.newest is None or stamp >= self.newest[2]:
            self.newest = (int(episode), int(step), stamp)


def fused_frames(mode: str, frames: int) -> int:
    """The frames a pvm/observation of `frames` memory slots carries (max fuses them into one)."""
    return 1 if mode == "max" else frames


def check_pvm_observation(topic: str, msg, mode: str, frames: int) -> None:
    """A PvmObservation of the agent's mode and frame count whose arrays all match its fields."""
    if msg.mode != mode or msg.num_frames != frames:
        raise InputRejected("pvm_mismatch", f"{topic}: {msg.mode!r} of {msg.num_frames} frames, the agent takes "
                                            f"{mode!r} of {frames} (pvm_mode, frame_stack)")
    wrong = {name: len(values) for name, values in (("valid", msg.valid), ("poses", msg.poses), ("stamps", msg.stamps))
             if len(values) != frames}
    if len(msg.frames) != fused_frames(mode, frames):
        wrong["frames"] = len(msg.frames)
    if wrong:
        raise InputRejected("pvm_shape", f"{topic}: num_frames {frames} but {wrong} "
                                         f"({fused_frames(mode, frames)} frames expected in {mode})")
    first = msg.frames[0]
    for frame in msg.frames:
        check_image(topic, frame, COLOUR, (first.width, first.height))

"""Peripheral visual memory (PVM): fuse the last B frames into the policy's observation.

One implementation, used by the pvm node (one step at a time, `PVMBuffer`) and by the trainer
(batched, `fuse`). Frames are uint8 RGB, oldest first; slots before an episode start are zeros.
Modes: `stack` (channel concatenation), `max` (pixel-wise max), `reproject` (each past frame warped
into the newest camera with its depth, the intrinsics and both camera poses; unseen pixels zero)
and `lstm` (frames kept as a sequence for the per-frame encoder + LSTM).
"""
from __future__ import annotations

from collections import deque

import numpy as np
import torch


def reproject(rgb: torch.Tensor, depth: torch.Tensor, src_pose: torch.Tensor, dst_pose: torch.Tensor,
              k: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward-warp source frames into destination cameras with a z-buffer.

    rgb (N,3,H,W), depth (N,H,W) metres along the source optical axis, poses (N,4,4) world_from_optical,
    k (3,3). Returns the warped frames (N,3,H,W, same dtype; zero where nothing lands) and the valid
    mask (N,H,W) bool. Each source pixel is lifted to 3D with its depth, moved into the destination
    optical frame and splatted to its nearest pixel; the nearest point wins.
    """
    n, _, h, w = rgb.shape
    dev = rgb.device
    k = k.to(dev, torch.float64)
    v, u = torch.meshgrid(torch.arange(h, device=dev, dtype=torch.float64),
                          torch.arange(w, device=dev, dtype=torch.float64), indexing="ij")
    z = depth.to(torch.float64).reshape(n, -1)
    x = (u.reshape(-1) - k[0, 2]) / k[0, 0] * z
    y = (v.reshape(-1) - k[1, 2]) / k[1, 1] * z
    points = torch.stack([x, y, z, torch.ones_like(z)], dim=1)                      # (N,4,HW) source optical
    dst_from_src = torch.linalg.inv(dst_pose.to(dev, torch.float64)) @ src_pose.to(dev, torch.float64)
    p = dst_from_src @ points                                                       # (N,4,HW) destination optical
    zd = p[:, 2]
    ud = torch.round(k[0, 0] * p[:, 0] / zd.clamp_min(1e-9) + k[0, 2])
    vd = torch.round(k[1, 1] * p[:, 1] / zd.clamp_min(1e-9) + k[1, 2])
    ok = (z > 0) & (zd > 1e-6) & (ud >= 0) & (ud < w) & (vd >= 0) & (vd < h) & torch.isfinite(zd)
    target = (vd * w + ud).long().clamp(0, h * w - 1) + torch.arange(n, device=dev)[:, None] * (h * w)
    zbuf = torch.full((n * h * w,), float("inf"), dtype=torch.float64, device=dev)
    zbuf.scatter_reduce_(0, target[ok], zd[ok], reduce="amin")
    winner = ok & (zd <= zbuf[target])
    out = torch.zeros((n * h * w, 3), dtype=rgb.dtype, device=dev)
    out[target[winner]] = rgb.permute(0, 2, 3, 1).reshape(n, h * w, 3)[winner]
    mask = torch.zeros(n * h * w, dtype=torch.bool, device=dev)
    mask[target[winner]] = True
    return out.reshape(n, h, w, 3).permute(0, 3, 1, 2).contiguous(), mask.reshape(n, h, w)


def fuse(frames: torch.Tensor, mode: str, depths: torch.Tensor | None = None, poses: torch.Tensor | None = None,
         k: torch.Tensor | None = None) -> torch.Tensor:
    """Fuse frames (N,B,3,H,W), oldest first, zero-filled slots allowed.

    Returns (N,3B,H,W) for stack/reproject, (N,3,H,W) for max, (N,B,3,H,W) for lstm and
    reproject_lstm (reprojected frames as the LSTM's sequence). The reproject modes need depths
    (N,B,H,W), poses (N,B,4,4) and k (3,3).
    """
    n, b, c, h, w = frames.shape
    if mode == "stack":
        return frames.reshape(n, b * c, h, w)
    if mode == "max":
        return frames.max(dim=1).values
    if mode == "lstm":
        return frames
    if mode in ("reproject", "reproject_lstm"):
        if depths is None or poses is None or k is None:
            raise ValueError(f"{mode} PVM needs depths, poses and intrinsics k")
        newest = poses[:, -1]
        warped = [frames[:, i] if i == b - 1 else
                  reproject(frames[:, i], depths[:, i], poses[:, i], newest, k)[0] for i in range(b)]
        return torch.stack(warped, dim=1) if mode == "reproject_lstm" else torch.cat(warped, dim=1)
    raise ValueError(f"unknown PVM mode {mode!r}")


class PVMBuffer:
    """The last B frames of the current episode (with depth and pose), for the pvm node."""

    def __init__(self, frames: int, mode: str) -> None:
        if frames < 1:
            raise ValueError(f"PVM memory length must be >= 1, got {frames}")
        self.frames, self.mode = frames, mode
        self._rgb: deque = deque(maxlen=frames)
        self._depth: deque = deque(maxlen=frames)
        self._pose: deque = deque(maxlen=frames)

    def reset(self) -> None:
        """Forget everything: the next frame starts a new episode."""
        self._rgb.clear()
        self._depth.clear()
        self._pose.clear()

    def push(self, rgb: np.ndarray, depth: np.ndarray | None, pose: np.ndarray) -> None:
        self._rgb.append(np.asarray(rgb, np.uint8))
        self._depth.append(np.zeros(rgb.shape[:2], np.float32) if depth is None else np.asarray(depth, np.float32))
        self._pose.append(np.asarray(pose, np.float64))

    @property
    def valid(self) -> list[bool]:
        """Which of the B slots (oldest first) hold a real frame."""
        missing = self.frames - len(self._rgb)
        return [False] * missing + [True] * len(self._rgb)

    def observation(self, k: np.ndarray) -> np.ndarray:
        """The fused observation of the frames so far: HxWx3 slices as (C,H,W) uint8 (see `fuse`)."""
        if not self._rgb:
            raise RuntimeError("PVM has no frame yet")
        h, w, _ = self._rgb[-1].shape
        missing = self.frames - len(self._rgb)
        rgb = [np.zeros((h, w, 3), np.uint8)] * missing + list(self._rgb)
        depth = [np.zeros((h, w), np.float32)] * missing + list(self._depth)
        pose = [self._pose[0]] * missing + list(self._pose)
        frames = torch.from_numpy(np.stack(rgb)).permute(0, 3, 1, 2)[None]
        fused = fuse(frames, self.mode, torch.from_numpy(np.stack(depth))[None],
                     torch.from_numpy(np.stack(pose))[None], torch.from_numpy(np.asarray(k, np.float64)))
        return fused[0].numpy()

"""PVM: stack/max fusion with zero fill, and reprojection that really warps (checked on sim renders)."""
import math

import numpy as np
import pytest
import torch

from sugarl_ros.core.pvm import PVMBuffer, fuse, reproject


def tensor(x):
    return torch.from_numpy(np.asarray(x))[None]


@pytest.fixture(scope="module")
def renders(lift_env):
    """The same scene rendered from pose A, from A translated (left and up) and from A yawed by 10 degrees."""
    lift_env.reset(seed=0)
    a = lift_env.camera_pose.copy()
    moved = a.copy()
    moved.position = a.position + a.world_from_body @ np.array([0.0, 0.06, 0.03])
    turned = a.copy()
    turned.yaw = a.yaw + math.radians(10)
    return {name: lift_env.render_camera(pose) for name, pose in (("a", a), ("moved", moved), ("turned", turned))}, \
        lift_env.intrinsics


@pytest.mark.parametrize("target", ["moved", "turned"])
def test_reprojected_frame_matches_the_render_at_the_new_pose_better_than_the_unwarped_one(renders, target):
    views, k = renders
    a, b = views["a"], views[target]
    warped, mask = reproject(tensor(a["rgb"]).permute(0, 3, 1, 2), tensor(a["depth"]), tensor(a["pose"]),
                             tensor(b["pose"]), torch.from_numpy(k))
    warped, mask = warped[0].permute(1, 2, 0).numpy().astype(float), mask[0].numpy()
    assert mask.mean() > 0.5, "most of the new view was seen from A"
    warped_error = np.abs(warped - b["rgb"])[mask].mean()
    unwarped_error = np.abs(a["rgb"].astype(float) - b["rgb"])[mask].mean()
    assert warped_error < 0.5 * unwarped_error, (warped_error, unwarped_error)
    assert np.all(warped[~mask] == 0), "pixels nothing lands on are masked to zero"


def test_reprojection_to_the_same_pose_is_the_identity(renders):
    views, k = renders
    a = views["a"]
    warped, mask = reproject(tensor(a["rgb"]).permute(0, 3, 1, 2), tensor(a["depth"]), tensor(a["pose"]),
                             tensor(a["pose"]), torch.from_numpy(k))
    assert mask.all()
    np.testing.assert_array_equal(warped[0].permute(1, 2, 0).numpy(), a["rgb"])


def test_stack_and_max_fuse_the_last_frames_with_zero_fill():
    buf = PVMBuffer(3, "stack")
    k = np.eye(3)
    buf.push(np.full((4, 4, 3), 7, np.uint8), None, np.eye(4))
    obs = buf.observation(k)
    assert obs.shape == (9, 4, 4) and buf.valid == [False, False, True]
    assert np.all(obs[:6] == 0) and np.all(obs[6:] == 7)
    for v in (9, 3, 5):
        buf.push(np.full((4, 4, 3), v, np.uint8), None, np.eye(4))
    np.testing.assert_array_equal(buf.observation(k)[::3, 0, 0], [9, 3, 5])
    buf.reset()
    assert buf.valid == [False, False, False]


def test_max_fusion_takes_the_pixelwise_max_over_the_frames_per_channel():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (2, 3, 3, 5, 6), dtype=np.uint8)    # (N, B frames, RGB, H, W)
    fused = fuse(torch.from_numpy(frames), "max").numpy()
    assert fused.shape == (2, 3, 5, 6)
    np.testing.assert_array_equal(fused, frames.max(axis=1))
    buf = PVMBuffer(3, "max")
    for f in frames[0]:
        buf.push(f.transpose(1, 2, 0), None, np.eye(4))
    np.testing.assert_array_equal(buf.observation(np.eye(3)), frames[0].max(axis=0))

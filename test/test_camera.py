"""Camera kinematics: clamped 5-DoF motion in the body frame, workspace and pitch limits, pose conversions."""
import math

import numpy as np
import pytest

from sugarl_ros.core.camera import (CameraLimits, CameraPose, apply_sensory_action, in_view, intrinsics, matrix_to_quat_wxyz,
                               quat_wxyz_to_matrix, sensory_action_to_twist, twist_to_sensory_action)

LIMITS = CameraLimits()
START = CameraPose(np.array([0.0, 1.0, 1.4]), yaw=-math.pi / 2, pitch=math.radians(20))


def test_full_forward_action_moves_exactly_the_limit_along_the_optical_axis():
    pose, applied = apply_sensory_action(START, np.array([1.0, 0, 0, 0, 0]), LIMITS)
    optical_z = START.world_from_optical[:3, 2]
    np.testing.assert_allclose(pose.position - START.position, 0.01 * optical_z, atol=1e-12)
    np.testing.assert_allclose(applied, [0.01, 0, 0, 0, 0], atol=1e-12)


def test_left_and_up_follow_rep103_body_axes():
    left, _ = apply_sensory_action(START, np.array([0, 1.0, 0, 0, 0]), LIMITS)
    optical_x = START.world_from_optical[:3, 0]  # right
    np.testing.assert_allclose(left.position - START.position, -0.01 * optical_x, atol=1e-12)
    up, _ = apply_sensory_action(START, np.array([0, 0, 1.0, 0, 0]), LIMITS)
    optical_y = START.world_from_optical[:3, 1]  # down
    assert np.dot(up.position - START.position, -optical_y) > 0.0099 * math.cos(START.pitch) - 1e-9


def test_rotation_is_clamped_to_five_degrees_and_positive_pitch_looks_down():
    pose, applied = apply_sensory_action(START, np.array([0, 0, 0, 3.0, 1.0]), LIMITS)
    assert pose.yaw - START.yaw == pytest.approx(math.radians(5))
    assert pose.pitch - START.pitch == pytest.approx(math.radians(5))
    assert pose.world_from_optical[2, 2] < START.world_from_optical[2, 2]  # optical axis tilted further down
    np.testing.assert_allclose(applied[3:], [math.radians(5)] * 2)


def test_twist_is_integrated_over_the_step_and_clamped():
    a = twist_to_sensory_action(np.array([0.05, -0.5, 0.0]), yaw_rate=0.2, pitch_rate=-10.0, dt=0.1, limits=LIMITS)
    np.testing.assert_allclose(a, [0.5, -1.0, 0.0, 0.2 * 0.1 / math.radians(5), -1.0])


def test_workspace_and_pitch_range_are_never_left():
    pose = START.copy()
    for _ in range(1000):
        pose, _ = apply_sensory_action(pose, np.array([1.0, 1.0, 1.0, 0.3, 1.0]), LIMITS)
        assert np.all(pose.position >= np.array(LIMITS.workspace_min) - 1e-12)
        assert np.all(pose.position <= np.array(LIMITS.workspace_max) + 1e-12)
        assert pose.pitch <= math.radians(LIMITS.pitch_max_deg) + 1e-12
    assert pose.pitch == pytest.approx(math.radians(LIMITS.pitch_max_deg))
    _, applied = apply_sensory_action(pose, np.array([0, 0, 0, 0, 1.0]), LIMITS)
    assert applied[4] == 0.0  # the applied motion reports the clamp


def test_pose_conversions_round_trip_without_roll():
    q = START.mujoco_quat
    np.testing.assert_allclose(quat_wxyz_to_matrix(q), START.world_from_body @ np.array(
        [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]), atol=1e-12)
    back = CameraPose.from_mujoco(START.position, q)
    assert back.yaw == pytest.approx(START.yaw) and back.pitch == pytest.approx(START.pitch)
    r = START.world_from_optical[:3, :3]
    np.testing.assert_allclose(quat_wxyz_to_matrix(matrix_to_quat_wxyz(r)), r, atol=1e-12)
    assert abs(r[2, 0]) < 1e-12  # optical x (right) stays horizontal: no roll
    pose = CameraPose(np.array([0.3, -1.2, 1.4]), yaw=2.9, pitch=-0.4)
    back = CameraPose.from_optical(pose.world_from_optical)
    assert (back.yaw, back.pitch) == (pytest.approx(2.9), pytest.approx(-0.4))
    np.testing.assert_allclose(back.position, pose.position)


@pytest.mark.parametrize("kwargs", [dict(max_translation=0), dict(max_rotation_deg=float("nan")),
                                    dict(workspace_min=(0, 0, 2), workspace_max=(1, 1, 1)),
                                    dict(pitch_min_deg=10, pitch_max_deg=-10), dict(workspace_min=(0, 0))])
def test_bad_limits_are_refused_with_the_field_named(kwargs):
    with pytest.raises(ValueError) as err:
        CameraLimits(**kwargs)
    assert any(word in str(err.value) for word in ("max_translation", "max_rotation", "workspace", "pitch"))


def test_sensory_action_to_twist_and_back_is_the_identity():
    rng = np.random.default_rng(0)
    for action in [*rng.uniform(-1, 1, (50, 5)), np.ones(5), -np.ones(5), np.zeros(5)]:
        linear, yaw_rate, pitch_rate = sensory_action_to_twist(action, 0.1, LIMITS)
        np.testing.assert_allclose(twist_to_sensory_action(linear, yaw_rate, pitch_rate, 0.1, LIMITS), action, atol=1e-12)
    linear, yaw_rate, _ = sensory_action_to_twist(np.array([1.0, 0, 0, 1.0, 0]), 0.1, LIMITS)
    assert linear[0] == pytest.approx(0.1) and yaw_rate == pytest.approx(np.radians(5) / 0.1)   # 0.01 m, 5 deg per step


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_per_step_clamp_bounds_every_axis(sign):
    _, applied = apply_sensory_action(START, sign * np.array([3.0, 4.0, 5.0, 6.0, 2.0]), LIMITS)
    np.testing.assert_allclose(applied, sign * np.array([0.01, 0.01, 0.01, math.radians(5), math.radians(5)]), atol=1e-12)


def test_pitch_never_goes_below_its_lower_bound():
    pose = START.copy()
    for _ in range(100):
        pose, _ = apply_sensory_action(pose, np.array([0, 0, 0, 0, -1.0]), LIMITS)
        assert pose.pitch >= math.radians(LIMITS.pitch_min_deg) - 1e-12
    assert pose.pitch == pytest.approx(math.radians(LIMITS.pitch_min_deg))


def test_intrinsics_of_a_non_square_image_use_fovy_on_the_height_and_pixel_centres():
    k = intrinsics(45.0, 64, 48)
    f = 0.5 * 48 / math.tan(math.radians(45.0) / 2)
    np.testing.assert_allclose(k, [[f, 0, 31.5], [0, f, 23.5], [0, 0, 1]])


def test_in_view_means_in_front_of_the_camera_and_inside_the_image():
    k = intrinsics(45.0, 64, 48)
    pose = np.eye(4)                                   # optical z forward from the origin
    assert in_view(pose, k, 64, 48, [0.0, 0.0, 1.0])
    assert not in_view(pose, k, 64, 48, [0.0, 0.0, -1.0]), "behind the camera"
    half = math.tan(math.radians(22.5)) * 32 / 24      # the image's half width at 1 m (square pixels)
    assert in_view(pose, k, 64, 48, [0.97 * half, 0.0, 1.0]) and not in_view(pose, k, 64, 48, [1.03 * half, 0.0, 1.0])
    pose[:3, 3] = [5.0, 0.0, 0.0]
    assert not in_view(pose, k, 64, 48, [0.0, 0.0, 1.0]), "the camera's position counts"

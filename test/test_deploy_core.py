"""A real camera's pure halves (no ROS): the camera adapter's decoding, crop, intrinsics, pan-tilt pose, the
rate's slots and episodes (`core.camera_input`), and the command output's limits, smoothing, safe command and
watchdog (`core.pan_tilt`), with the outputs' messages (`ros.outputs`)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sugarl_ros.core import camera_input as ci
from sugarl_ros.core.checks import InputRejected
from sugarl_ros.core.pan_tilt import OutputConfig, PanTilt, Watchdog, twist_rates


def encoded(rgb: np.ndarray, encoding: str, pad: int = 0) -> tuple[bytes, int]:
    """An RGB image as a message's data in `encoding` with `pad` bytes of padding a row, and its step."""
    if encoding in ("rgb8", "bgr8", "rgba8", "bgra8"):
        px = rgb[..., ::-1] if encoding.startswith("bgr") else rgb
        if encoding.endswith("a8"):
            px = np.concatenate([px, np.full(rgb.shape[:2] + (1,), 7, np.uint8)], axis=2)
    elif encoding == "mono8":
        px = rgb[..., :1]
    rows = px.reshape(rgb.shape[0], -1)
    rows = np.concatenate([rows, np.zeros((rows.shape[0], pad), np.uint8)], axis=1)
    return rows.tobytes(), rows.shape[1]


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8"])
def test_colour_encodings_decode_to_the_same_rgb_with_row_padding(encoding):
    rgb = np.random.default_rng(0).integers(0, 256, (6, 10, 3), dtype=np.uint8)
    data, step = encoded(rgb, encoding, pad=4)
    np.testing.assert_array_equal(ci.decode(data, encoding, 10, 6, step), rgb)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"])
def test_the_agents_image_is_the_decoded_frame_cut_and_resized_byte_for_byte_in_whichever_order_it_is_made(encoding):
    """The adapter cuts and resizes a frame before it orders the channels (`agent_image`): the same bytes as
    decoding the whole frame first, for a 4:3 frame with row padding to a square and to a smaller 4:3 size."""
    rgb = np.random.default_rng(1).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    if encoding == "mono8":
        rgb[..., 1:] = rgb[..., :1]
    data, step = encoded(rgb, encoding, pad=4)
    for size in ((21, 21), (32, 24)):
        np.testing.assert_array_equal(ci.agent_image(data, encoding, 64, 48, step, size),
                                      ci.crop_resize(ci.decode(data, encoding, 64, 48, step), size))


def test_mono8_is_grey_in_three_channels_and_yuv422_decodes_both_byte_orders():
    grey = np.arange(24, dtype=np.uint8).reshape(4, 6, 1).repeat(3, axis=2)
    data, step = encoded(grey, "mono8")
    np.testing.assert_array_equal(ci.decode(data, "mono8", 6, 4, step), grey)
    # one pixel pair of (almost) pure red (Y 76, U 85, V 255) and one of mid grey (Y 128, U = V = 128), by hand
    uyvy = bytes([85, 76, 255, 76, 128, 128, 128, 128])
    yuyv = bytes([76, 85, 76, 255, 128, 128, 128, 128])
    for data, encoding in ((uyvy, "yuv422"), (yuyv, "yuv422_yuy2")):
        rgb = ci.decode(data, encoding, 4, 1, 8)
        assert rgb.shape == (1, 4, 3)
        assert np.all(np.abs(rgb[0, :2].astype(int) - [254, 0, 0]) <= 1), rgb[0, :2]
        np.testing.assert_array_equal(rgb[0, 2:], [[128, 128, 128]] * 2)


def test_an_encoding_the_adapter_does_not_read_or_fields_that_do_not_fit_are_named():
    with pytest.raises(InputRejected, match="encoding 'nv12'.*rgb8, bgr8") as exc:
        ci.decode(b"\0" * 12, "nv12", 2, 2, 6)
    assert exc.value.kind == "image_encoding"
    with pytest.raises(InputRejected, match="step 5 for 2 rgb8 pixels"):
        ci.decode(b"\0" * 10, "rgb8", 2, 2, 5)
    with pytest.raises(InputRejected, match="11 bytes of rgb8 data, 2x6 expected"):
        ci.decode(b"\0" * 11, "rgb8", 2, 2, 6)
    with pytest.raises(InputRejected, match="width 3 is odd"):
        ci.decode(b"\0" * 6, "yuv422", 3, 1, 6)
    depth = np.array([[1000, 0], [2500, 65535]], np.uint16)
    np.testing.assert_allclose(ci.decode_depth(depth.tobytes(), "16UC1", 2, 2, 4), [[1.0, 0.0], [2.5, 65.535]], rtol=1e-6)
    with pytest.raises(InputRejected, match="depth encoding 'mono8'"):
        ci.decode_depth(b"\0" * 4, "mono8", 2, 2, 2)


def test_a_wide_frame_is_centre_cropped_to_the_agents_aspect_then_resized_and_k_follows():
    frame = np.zeros((480, 640, 3), np.uint8)
    frame[:, :80] = (255, 0, 0)     # the sides the square crop cuts away
    frame[:, 560:] = (255, 0, 0)
    frame[:, 80:560] = (0, 0, 255)
    assert ci.crop_box(640, 480, 84, 84) == (80, 0, 480, 480)
    assert ci.crop_box(480, 640, 84, 42) == (0, 200, 480, 240)
    out = ci.crop_resize(frame, (84, 84))
    assert out.shape == (84, 84, 3) and np.all(out == (0, 0, 255))
    # a point's pixel in the source maps to its pixel in the output through the scaled K
    k = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    small = ci.scale_intrinsics(k, 640, 480, (84, 84))
    point = np.array([0.1, -0.05, 1.0])
    u, v = (k @ point)[:2] / point[2]
    us, vs = (small @ point)[:2] / point[2]
    scale = 84 / 480
    assert us == pytest.approx((u - 80 + 0.5) * scale - 0.5) and vs == pytest.approx((v + 0.5) * scale - 0.5)
    assert small[0, 2] == pytest.approx(41.5) and small[1, 2] == pytest.approx(41.5)   # still the image centre
    depth = np.zeros((480, 640), np.float32)
    depth[:, 320:] = 2.0
    assert set(np.unique(ci.crop_resize(depth, (84, 84), nearest=True))) == {0.0, 2.0}   # no averaged edge


def test_a_steps_camera_action_is_the_pan_and_tilt_the_pose_source_measured_normalised_by_the_step_limits():
    """step_info's sensory_action of a deployed step: [x, y, z, yaw, pitch] of the camera's measured motion over
    it, each over its per-step limit and clamped: panning left is +yaw, tilting down +pitch, a head that
    only turns moves nothing along x, y, z."""
    from sugarl_ros.core.camera import CameraLimits

    limits = CameraLimits(max_translation=0.01, max_rotation_deg=5.0)
    before = ci.pan_tilt_pose(0.2, 0.1, [0.5, 0.0, 1.2], (0, 0, 0))
    action, delta = ci.measured_motion(before, ci.pan_tilt_pose(0.2 + math.radians(2.5), 0.1 - math.radians(1.0),
                                                                 [0.5, 0.0, 1.2], (0, 0, 0)), limits)
    np.testing.assert_allclose(action, [0, 0, 0, 0.5, -0.2], atol=1e-9)
    np.testing.assert_allclose(delta, [0, 0, 0, math.radians(2.5), -math.radians(1.0)], atol=1e-9)
    action, _ = ci.measured_motion(before, ci.pan_tilt_pose(-0.4, 0.1, [0.5, 0.0, 1.2], (0, 0, 0)), limits)
    np.testing.assert_allclose(action, [0, 0, 0, -1.0, 0], atol=1e-9)   # beyond the limit: clamped
    moved = ci.fixed_pose([0.52, 0.0, 1.2], (0, 0, 0))
    np.testing.assert_allclose(ci.measured_motion(ci.fixed_pose([0.5, 0.0, 1.2], (0, 0, 0)), moved, limits)[0],
                               [1.0, 0, 0, 0, 0], atol=1e-9)   # 2 cm forward: x, clamped at its 1 cm limit


def test_a_pan_tilt_pose_turns_the_optical_axis_as_rep_103_says():
    def axis(pan, tilt, rpy=(0.0, 0.0, 0.0)):
        return ci.pan_tilt_pose(pan, tilt, [0.5, 0.0, 1.2], rpy)[:3, 2]
    np.testing.assert_allclose(axis(0, 0), [1, 0, 0], atol=1e-12)                 # forward: world x
    np.testing.assert_allclose(axis(math.pi / 2, 0), [0, 1, 0], atol=1e-12)       # pan left
    np.testing.assert_allclose(axis(0, math.radians(30)), [math.cos(math.radians(30)), 0, -0.5], atol=1e-12)   # tilt down
    np.testing.assert_allclose(axis(0, 0, (0.0, 0.0, 90.0)), [0, 1, 0], atol=1e-12)   # a mount turned left
    pose = ci.pan_tilt_pose(0.3, 0.2, [0.5, 0.0, 1.2], (0, 0, 0))
    np.testing.assert_allclose(pose[:3, 3], [0.5, 0.0, 1.2])
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(ci.fixed_pose([0, 0, 1], (0, 0, 0))[:3, 0], [0, -1, 0], atol=1e-12)   # optical x: right
    assert ci.joint_angles(["tilt", "pan"], [0.1, -0.2], "pan", "tilt") == (-0.2, 0.1)
    with pytest.raises(InputRejected, match="no joint 'pan'"):
        ci.joint_angles(["tilt"], [0.1], "pan", "tilt")
    with pytest.raises(InputRejected, match="position of 'tilt' is nan") as exc:
        ci.joint_angles(["pan", "tilt"], [0.0, float("nan")], "pan", "tilt")
    assert exc.value.kind == "joint_state_values"


def test_episodes_never_end_unless_episode_s_is_set():
    endless = ci.EpisodeClock()
    assert [endless.next(t) for t in (0.0, 100.0, 1e6)] == [(0, 0, False), (0, 1, False), (0, 2, False)]
    timed = ci.EpisodeClock(episode_s=1.0)
    assert [timed.next(t) for t in (0.0, 0.5, 1.0, 1.1, 1.6, 2.2)] == [
        (0, 0, False), (0, 1, False), (0, 2, True), (1, 0, False), (1, 1, False), (1, 2, True)]


def test_adapter_settings_that_cannot_work_are_refused_by_name():
    with pytest.raises(ValueError, match="pose_source must be one of"):
        ci.AdapterConfig(pose_source="gps")
    with pytest.raises(ValueError, match="reproject needs a pose source"):
        ci.AdapterConfig(pvm_mode="reproject", depth_topic="depth", camera_info_topic="info")
    assert ci.AdapterConfig(pvm_mode="reproject", pose_source="joints", depth_topic="d", camera_info_topic="i").period == 0.1


def test_commands_keep_to_the_velocity_acceleration_and_soft_position_limits():
    cfg = OutputConfig(max_velocity=[1.0, 0.5], max_acceleration=[2.0, 2.0], smoothing=1.0, position_max=[0.3, 0.8])
    head = PanTilt(cfg)
    velocities, positions = [], []
    for _ in range(12):
        c = head.command(np.array([5.0, -5.0]), 0.1)
        velocities.append(c.velocities.copy())
        positions.append(c.positions.copy())
    v = np.array(velocities)
    assert np.all(np.abs(np.diff(v, axis=0, prepend=0)) <= 0.2 + 1e-12), "acceleration: 2 rad/s^2 x 0.1 s a step"
    assert np.abs(v[:, 0]).max() <= 1.0 and np.abs(v[:, 1]).max() <= 0.5
    p = np.array(positions)
    assert p[:, 0].max() == pytest.approx(0.3) and p[-1, 0] == pytest.approx(0.3), "pan stops at its soft limit"
    assert v[-1, 0] == 0.0, "and its velocity is cut to what reaches the limit"
    assert np.all(p[:, 1] >= -0.5)
    np.testing.assert_allclose(np.diff(p[:6, 0]), v[1:6, 0] * 0.1)   # positions integrate the velocities


def test_a_head_found_outside_its_soft_limits_comes_back_within_its_limits_and_the_safe_command_leaves_it_there():
    head = PanTilt(OutputConfig(max_velocity=[1.0, 0.5], max_acceleration=[4.0, 4.0], position_max=[0.3, 0.8], smoothing=1.0))
    head.measure([1.0, -0.7])   # pan 0.7 rad past its soft limit, tilt 0.2 rad below -0.5
    np.testing.assert_allclose(head.safe().positions, [1.0, -0.7], err_msg="a safe command never moves the head")
    positions, velocities = [], []
    for _ in range(12):
        c = head.command(np.array([0.0, 0.0]), 0.1)
        head.measure(c.positions)   # a head that follows its commands
        positions.append(c.positions)
        velocities.append(c.velocities)
    p, v = np.array(positions), np.array(velocities)
    np.testing.assert_allclose(p[0], [1.0 - 0.04, -0.7 + 0.04], err_msg="from rest: 4 rad/s^2 x 0.1 s, not a jump")
    assert np.abs(v[:, 0]).max() == pytest.approx(1.0) and np.abs(v[:, 1]).max() == pytest.approx(0.5), "up to max_velocity"
    assert np.all(np.abs(np.diff(v, axis=0)) <= 0.4 + 1e-9), "its acceleration limit holds on the way back"
    lo, hi = np.array(head.cfg.position_min), np.array(head.cfg.position_max)
    inside = np.all((p >= lo - 1e-9) & (p <= hi + 1e-9), axis=1)
    assert inside[-1] and np.all(inside[np.argmax(inside):]), "back inside the soft limits, and it stays there"
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-9, err_msg="at rest: the policy asked for nothing")


def test_smoothing_is_exponential_and_a_measured_position_is_where_integration_starts():
    head = PanTilt(OutputConfig(smoothing=0.25, max_acceleration=[100.0, 100.0]))
    first = head.command(np.array([0.8, 0.0]), 0.1)
    second = head.command(np.array([0.8, 0.0]), 0.1)
    assert first.velocities[0] == pytest.approx(0.2) and second.velocities[0] == pytest.approx(0.2 + 0.25 * (0.8 - 0.2))
    head.measure([0.5, -0.1])
    c = head.command(np.array([0.0, 0.0]), 0.1)
    np.testing.assert_allclose(c.positions, [0.5, -0.1] + c.velocities * 0.1)


def test_the_safe_command_is_zero_velocity_and_the_held_position_never_zero_radians_of_its_own():
    head = PanTilt(OutputConfig())
    before = head.safe()
    assert before.positions is None and np.all(before.velocities == 0) and before.safe, "nothing to hold yet"
    head.measure([0.4, 0.2])
    np.testing.assert_allclose(head.safe().positions, [0.4, 0.2])
    moving = head.command(np.array([1.0, 1.0]), 0.1)
    held = head.safe()
    np.testing.assert_allclose(held.positions, moving.positions)
    assert np.all(held.velocities == 0) and np.all(head.velocity == 0), "and it starts from rest when live again"


def test_pan_comes_from_angular_z_tilt_from_angular_y_and_linear_motion_is_flagged():
    rates, dropped = twist_rates((0.0, 0.0, 0.0), (0.0, -0.2, 0.7))
    np.testing.assert_allclose(rates, [0.7, -0.2])
    assert not dropped
    assert twist_rates((0.01, 0.0, 0.0), (0.0, 0.0, 0.0))[1]


def test_the_watchdog_says_why_commands_are_safe_and_when_that_changes():
    dog = Watchdog(period=0.1, stale_after=0.5)
    assert dog.check(1.0)[1].startswith("disarmed")
    dog.armed = True
    assert dog.check(1.0) == ("stale", "no image yet")
    dog.last_image = 1.0
    assert dog.check(1.1) == ("silent", "no policy command yet")
    dog.last_command = 1.1
    assert dog.check(1.25) == ("", "")
    assert "has not answered for 0.21 s" in dog.check(1.31)[1], "silent for 2 periods"
    dog.last_command = 1.6
    assert "the newest image is 0.61 s old" in dog.check(1.61)[1]
    assert dog.update(1.61)[1] and not dog.update(1.65)[1], "said once, though its words change with the age"
    dog.last_image = 1.6
    assert dog.update(1.65) == ("", True) and dog.update(1.66) == ("", False)
    dog.position_known = False   # a position output that has neither a JointState nor an initial_position
    assert dog.check(1.66)[0] == "unknown" and "position is unknown" in dog.check(1.66)[1]


def test_output_settings_that_cannot_work_are_refused_by_name():
    with pytest.raises(ValueError, match="position_min"):
        OutputConfig(position_min=[0.5, 0.0], position_max=[0.4, 1.0])
    with pytest.raises(ValueError, match="smoothing"):
        OutputConfig(smoothing=0.0)
    with pytest.raises(ValueError, match="joint_names must have 2"):
        OutputConfig(joint_names=["pan"])
    with pytest.raises(ValueError, match="initial_position"):
        OutputConfig(initial_position=[3.0, 0.0])


def test_each_output_writes_its_message_and_knows_its_safe_command():
    from sugarl_ros.core.pan_tilt import JointCommand
    from sugarl_ros.ros import outputs

    command = JointCommand(np.array([0.2, -0.1]), np.array([0.5, -0.3]))
    twist = outputs.output("twist")
    msg = twist.message(command, OutputConfig(), 0)
    assert (msg.angular.z, msg.angular.y, msg.linear.x) == (0.5, -0.3, 0.0) and twist.velocity(OutputConfig())
    array = outputs.output("float64_array")
    assert list(array.message(command, OutputConfig(), 0).data) == [0.2, -0.1]
    assert list(array.message(command, OutputConfig(command_mode="velocity"), 0).data) == [0.5, -0.3]
    assert array.velocity(OutputConfig(command_mode="velocity")) and not array.velocity(OutputConfig())
    trajectory = outputs.output("joint_trajectory")
    msg = trajectory.message(command, OutputConfig(rate_hz=20.0, joint_names=["head_pan", "head_tilt"]), 3 * 10**9 + 5)
    point = msg.points[0]
    assert list(msg.joint_names) == ["head_pan", "head_tilt"] and list(point.positions) == [0.2, -0.1]
    assert (point.time_from_start.sec, point.time_from_start.nanosec) == (0, 50_000_000), "1/rate_hz ahead"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 5) and not trajectory.velocity(OutputConfig())
    with pytest.raises(ValueError, match="output must be one of"):
        outputs.output("serial")


def test_the_rate_takes_the_first_frame_of_each_slot_at_once_and_makes_up_no_missed_slot():
    slots, made = ci.RateSlots(0.1), []
    assert slots.age(0.0) == math.inf
    for k in range(90):                       # 3 s of a 30 Hz camera with a 1 s gap in the middle
        now = k / 30 + 0.001
        if 1.0 <= now < 2.0:
            continue
        if slots.offer(now):
            made.append(now)
    assert len(made) == 20, "10 a second while frames come, none for the gap"
    assert (slots.received, slots.used, slots.dropped) == (60, 20, 40), "the rest dropped and counted"
    assert slots.age(3.5) == pytest.approx(3.5 - (89 / 30 + 0.001))
    gaps = np.diff(made)
    steady = gaps[gaps < 0.5]   # within a frame interval of the period, and on average the period
    assert np.all(np.abs(steady - 0.1) <= 1 / 30 + 1e-9) and abs(steady.mean() - 0.1) < 0.005
    assert sum(gaps > 0.5) == 1 and np.all(np.diff(made[made.index(min(t for t in made if t >= 2.0)):]) > 0.09), "no burst"


def test_frames_the_driver_published_that_never_came_are_counted_from_its_sequence_numbers():
    slots = ci.RateSlots(0.1)
    for now, sequence in ((0.0, 1), (0.03, 2), (0.2, 6), (0.23, 7), (0.3, 3), (0.33, 5)):   # 3 to 5 lost; a restart at 3
        slots.offer(now, sequence)
    assert (slots.received, slots.missed) == (6, 4), "6 - 2 - 1 never came, then 5 - 3 - 1 after the restart"
    slots.offer(0.4)   # a middleware without sequence numbers: nothing counted
    assert slots.missed == 4 and slots.sequence == 5

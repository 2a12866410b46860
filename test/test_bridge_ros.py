"""sim_bridge through a real ROS graph: motion, stamps, lockstep determinism, reset, free-run, bad input."""
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sugarl_msgs.srv import Reset

from ros_client import GraphClient
from sugarl_ros.core.camera import CameraLimits
from sim_bridge.env import make_env
from sim_bridge.node import SimBridgeNode
from sugarl_ros.ros.sim_client import wait_until
from teleop_twist import twist

ZERO = np.zeros(7)


def start(ros_context, **params):
    params.setdefault("republish_period", 0.2)
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    bridge = ros_context.add(SimBridgeNode(context=ros_context.context, parameter_overrides=overrides))
    client = ros_context.add(GraphClient(ros_context.context))
    return bridge, client


def test_twist_moves_camera_by_the_clamped_amount_in_the_body_frame(ros_context):
    bridge, client = start(ros_context, seed=1)
    s0 = client.wait_first()
    s1 = client.step(s0, ZERO, twist(linear_x=1.0))  # 1 m/s for 0.1 s is clamped to 0.01 m
    p0, p1 = client.pose(s0), client.pose(s1)
    np.testing.assert_allclose(p1[:3, 3] - p0[:3, 3], 0.01 * p0[:3, 2], atol=1e-6)  # along the optical axis
    np.testing.assert_allclose(client.info(s1).sensory_action, [1, 0, 0, 0, 0], atol=1e-6)
    s2 = client.step(s1, ZERO, twist(linear_y=0.05, yaw_rate=5.0))  # 5 mm left, yaw clamped to 5 deg
    p2 = client.pose(s2)
    np.testing.assert_allclose(p2[:3, 3] - p1[:3, 3], -0.005 * p1[:3, 0], atol=1e-6)  # left = -optical x
    yaw = lambda p: math.atan2(p[1, 2], p[0, 2])  # noqa: E731
    assert yaw(p2) - yaw(p1) == pytest.approx(math.radians(5), abs=1e-6)
    np.testing.assert_allclose(client.info(s2).camera_delta, [0, 0.005, 0, math.radians(5), 0], atol=1e-9)
    s3 = client.step(s2, ZERO)  # no Twist since the observation: the camera holds still
    np.testing.assert_allclose(client.pose(s3), p2, atol=1e-9)


def test_one_stamp_per_observation_set_and_clock_never_goes_back(ros_context):
    bridge, client = start(ros_context, seed=2)
    stamp = client.wait_first()
    stamps = [stamp]
    for _ in range(3):
        stamps.append(client.step(stamps[-1], ZERO))
    for s in stamps:
        assert client.complete(s), "image, depth, camera_info, pose and step_info must share each stamp"
        assert client.by_topic["camera/image_raw"][s].header.frame_id == "active_camera_optical_frame"
        assert client.by_topic["camera/pose"][s].header.frame_id == "world"
    assert stamps == sorted(set(stamps))
    np.testing.assert_allclose(np.diff(stamps), 100_000_000)  # action_repeat 2 / 20 Hz
    k = client.by_topic["camera/camera_info"][stamps[0]].k
    assert k[0] == pytest.approx(0.5 * 84 / math.tan(math.radians(45) / 2)) and k[2] == pytest.approx(41.5)


def test_lockstep_through_ros_is_bit_identical_to_the_env(ros_context):
    rng = np.random.default_rng(5)
    motors = rng.uniform(-1, 1, (6, 7))
    twists = [dict(linear_x=rng.uniform(-0.1, 0.1), linear_z=rng.uniform(-0.1, 0.1), yaw_rate=rng.uniform(-0.8, 0.8),
                   pitch_rate=rng.uniform(-0.8, 0.8)) for _ in motors]
    bridge, client = start(ros_context, seed=9)
    stamps = [client.wait_first()]
    for m, t in zip(motors, twists):
        stamps.append(client.step(stamps[-1], m, twist(**t)))
    through_ros = [client.rgb(s) for s in stamps]

    env = make_env()
    try:
        obs, _ = env.reset(seed=9)
        direct = [obs["rgb"]]
        limits, dt = CameraLimits(), 0.1
        for m, t in zip(motors, twists):
            delta = np.array([t["linear_x"], 0, t["linear_z"], t["yaw_rate"], t["pitch_rate"]]) * dt
            motor = m.astype(np.float32)  # MotorCommand.action is float32[]
            obs, *_ = env.step(np.concatenate([motor, np.clip(delta / limits.step_limits, -1, 1)]))
            direct.append(obs["rgb"])
    finally:
        env.close()
    for i, (a, b) in enumerate(zip(through_ros, direct)):
        assert np.array_equal(a, b), f"step {i}: image through ROS differs from the env"


def test_reset_service_starts_a_reproducible_episode(ros_context):
    bridge, client = start(ros_context, seed=4)
    s0 = client.wait_first()
    first = client.rgb(s0)
    s1 = client.step(s0, np.ones(7), twist(linear_x=0.1))
    assert client.reset_client.wait_for_service(timeout_sec=10)
    count = len(client.step_infos)
    future = client.reset_client.call_async(Reset.Request(seed=4))
    wait_until(lambda: future.done() and len(client.step_infos) > count, 20, "the reset response and observation")
    assert future.result().success and future.result().episode_id == 1
    s2 = client.latest_stamp()
    wait_until(lambda: client.complete(s2), 10, "the full first observation set")
    info = client.info(s2)
    assert (info.episode_id, info.step, info.reward) == (1, 0, 0.0)
    assert s2 > s1, "sim time never goes back at a reset"
    assert np.array_equal(client.rgb(s2), first), "the same seed gives the same first image"
    client.step(s2, ZERO)  # the new episode accepts commands answering its observation


def test_clock_is_published_at_every_step_and_never_goes_back_also_at_a_reset(ros_context):
    from rosgraph_msgs.msg import Clock

    from sugarl_ros.ros.ros_io import from_time

    bridge, client = start(ros_context, seed=0, horizon=4)     # 2 agent steps an episode, then auto-reset
    clock = []
    client.create_subscription(Clock, "/clock", lambda m: clock.append(from_time(m.clock)), 10)
    client.wait_first()
    for _ in range(20):                                        # until two episode boundaries are crossed
        if any(i.episode_id >= 2 for i in client.step_infos):
            break
        # answer the newest complete observation that is not an episode's end (the bridge resets on its own)
        client.wait(lambda: client.complete(client.latest_stamp()) and not client.info(client.latest_stamp()).truncated,
                    20, "the pending observation")
        s = client.latest_stamp()
        client.send(s, ZERO)
        client.wait(lambda: (client.latest_stamp() or 0) > s, 20, f"the observation after {s}")
    with client.lock:
        stamps = sorted({from_time(i.header.stamp) for i in client.step_infos})
    wait_until(lambda: clock and clock[-1] >= stamps[-1], 10, "/clock to reach the last observation")
    assert {i.episode_id for i in client.step_infos} >= {0, 1, 2}
    assert all(b >= a for a, b in zip(clock, clock[1:])), "/clock never goes back"
    assert min(clock) > 0 and set(stamps) <= set(clock), "every observation's sim time is published on /clock"


def test_episode_end_auto_resets(ros_context):
    bridge, client = start(ros_context, seed=0, horizon=4)
    s = client.wait_first()
    s = client.step(s, ZERO)
    client.send(s, ZERO)
    wait_until(lambda: any(i.episode_id == 1 for i in client.step_infos), 20, "the next episode's first observation")
    with client.lock:
        last = [i for i in client.step_infos if i.episode_id == 0][-1]
        first = [i for i in client.step_infos if i.episode_id == 1][0]
    assert last.truncated and not last.terminated and last.step == 2
    assert (first.step, first.truncated) == (0, False)
    assert client.info(s).truncated is False


def test_bad_input_is_rejected_counted_and_the_node_keeps_stepping(ros_context):
    from diagnostic_msgs.msg import DiagnosticArray

    bridge, client = start(ros_context, seed=3)
    diagnostics = []
    client.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    previous = client.wait_first()
    s = client.step(previous, ZERO)
    pose = client.pose(s)
    client.send(s, np.zeros(3))                   # wrong length
    client.send(s, [np.nan] + [0.0] * 6)           # NaN
    client.send(s + 1, ZERO)                       # stale stamp: not an observation
    client.send(previous, ZERO)                    # stale stamp: the observation before the pending one
    client.twist.publish(twist(linear_x=float("inf")))
    client.twist.publish(twist(yaw_rate=float("nan")))
    bad_roll = twist(linear_x=0.1)
    bad_roll.angular.x = 0.3
    client.twist.publish(bad_roll)
    wait_until(lambda: bridge.core.counters.rejected_motor_commands == 4 and bridge.core.counters.rejected_cmd_vel == 3,
               10, "the bridge to count the rejections")
    assert client.latest_stamp() == s, "no rejected command may step the env"
    s2 = client.step(s, np.full(7, 3.0))           # out of range: clipped and applied
    info = client.info(s2)
    np.testing.assert_allclose(info.motor_action, np.ones(7))
    assert (info.rejected_motor_commands, info.clipped_motor_commands, info.rejected_cmd_vel) == (4, 1, 3)
    np.testing.assert_allclose(client.pose(s2), pose, atol=1e-9, err_msg="rejected Twists never move the camera")
    counters = lambda: {kv.key: kv.value for d in diagnostics[-1:] for st in d.status for kv in st.values}  # noqa: E731
    wait_until(lambda: counters().get("rejected_motor_commands") == "4", 5, "/diagnostics to report the counters")
    c = counters()
    assert c["rejected.motor_stale_stamp"] == "2" and c["rejected.cmd_vel_roll"] == "1" and c["clipped_motor_commands"] == "1"
    assert c["rejected.cmd_vel_not_finite"] == "2", "NaN and inf Twists are both rejected"


def test_free_run_steps_on_its_own_and_honours_cmd_timeout(ros_context):
    bridge, client = start(ros_context, mode="free_run", cmd_timeout=0.3, seed=0)
    client.wait_first()
    client.twist.publish(twist(linear_x=0.1))

    def moving():
        with client.lock:
            return [i.sensory_action[0] for i in client.step_infos if i.step > 0]

    # Steps come as fast as this machine renders (a loaded 2-core CI box may manage only a few per second),
    # so wait for the behaviour instead of a fixed time: the Twist moves the camera, then, once cmd_timeout
    # has passed, counts as zero. Without the timeout the last steps would stay at 1.0 until the deadline.
    wait_until(lambda: len(moving()) >= 5 and max(moving()) == pytest.approx(1.0) and moving()[-3:] == [0.0] * 3,
               30, "free-run steps that move the camera and then stop after cmd_timeout")


@pytest.mark.parametrize("params, word", [(dict(mode="bogus"), "mode"), (dict(task="NoSuchTask"), "NoSuchTask"),
                                          (dict(image_width=-5), "image_width"), (dict(workspace_min=[0.0, 0.0]), "workspace")])
def test_bad_parameters_fail_with_a_clear_error(ros_context, params, word):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    with pytest.raises(ValueError, match=word):
        SimBridgeNode(context=ros_context.context, parameter_overrides=overrides)


def test_params_file_is_read_and_a_bad_value_exits_with_its_name(tmp_path, ros_domain):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim_bridge:\n  ros__parameters:\n    mode: sideways\n")
    proc = subprocess.run([sys.executable, "-m", "sim_bridge.node", "--params-file", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "mode" in proc.stderr + proc.stdout and "sideways" in proc.stderr + proc.stdout


def test_parameters_are_declared_from_the_config_old_camera_names_still_work_and_runtime_ones_are_checked(ros_context):
    from sim_bridge.bridge import BridgeConfig
    from sugarl_ros.core.params import parameters

    bridge, _ = start(ros_context, workspace_max=[0.7, 1.5, 1.8], camera_pitch_max_deg=60.0)
    declared = set(bridge.get_parameters_by_prefix("")) - {"use_sim_time"}
    assert {p.name for p in parameters(BridgeConfig)} <= declared
    assert bridge.describe_parameter("camera_max_translation").description == "m per agent step along each body axis"
    assert bridge.config.backends.robosuite.camera.workspace_max == (0.7, 1.5, 1.8), "the deprecated name still works"
    assert bridge.config.backends.robosuite.camera.pitch_max_deg == 60.0
    bad = bridge.set_parameters([Parameter("cmd_timeout", value=-1.0)])[0]
    assert not bad.successful and "cmd_timeout" in bad.reason
    assert bridge.set_parameters([Parameter("republish_period", value=0.3)])[0].successful
    assert bridge.config.republish_period == 0.3
    assert not bridge.set_parameters([Parameter("task", value="Stack")])[0].successful, "read-only"


def test_the_shipped_params_file_loads_and_a_misspelt_name_exits_with_it(tmp_path, ros_domain):
    from pathlib import Path

    shipped = (Path(__file__).resolve().parents[1] / "config" / "sim_bridge.yaml").read_text()
    typo = tmp_path / "typo.yaml"
    typo.write_text(shipped + "    camera_workspace_mx: [1.0, 2.0, 3.0]\n")
    proc = subprocess.run([sys.executable, "-m", "sim_bridge.node", "--params-file", str(typo)],
                          capture_output=True, text=True, timeout=120)
    out = proc.stderr + proc.stdout
    assert proc.returncode == 2 and "unknown parameters ['camera_workspace_mx']" in out, out[-2000:]


def atari_client(ros_context):
    """A SimClient of an atari bridge's streams (no depth, no camera info)."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Image
    from sugarl_msgs.msg import StepInfo

    from sugarl_ros.ros.sim_client import SimClient

    return SimClient("atari_client", context=ros_context.context, topics={
        "camera/image_raw": Image, "camera/pose": PoseStamped, "sim/step_info": StepInfo})


def test_the_atari_backend_publishes_the_canvas_and_the_crop_and_steps_on_a_game_action_and_a_cell(ros_context):
    """backend atari through ROS: a mono8 canvas, the crop's pixel position on camera/pose (atari_screen), a
    cell on camera/cell and a game action on motor/command, as the env called directly; bad ones rejected."""
    from std_msgs.msg import UInt16

    from sim_bridge.atari_env import ActiveAtariEnv, AtariConfig

    overrides = [Parameter(k, value=v) for k, v in (("backend", "atari"), ("atari_game", "breakout"), ("atari_fovea", 50),
                                                     ("seed", 4), ("republish_period", 0.2))]
    ros_context.add(SimBridgeNode(context=ros_context.context, parameter_overrides=overrides))
    client = ros_context.add(atari_client(ros_context))
    cells = client.create_publisher(UInt16, "camera/cell", 10)
    wait_until(lambda: cells.get_subscription_count() > 0, 30, "the bridge's camera/cell subscription")
    stamps = [client.wait_for_bridge()]
    image = client.by_topic["camera/image_raw"][stamps[0]]
    assert (image.encoding, image.width, image.height, image.step) == ("mono8", 84, 84, 84)
    assert client.by_topic["camera/pose"][stamps[0]].header.frame_id == "atari_screen"
    plan = [(1, 15), (2, 0), (3, 5)]
    for motor, cell in plan:
        cells.publish(UInt16(data=cell))   # before the motor command: the bridge takes it first
        stamps.append(client.step(stamps[-1], [motor]))
    client.send(stamps[-1], [2.5])                                   # not an action: rejected, nothing steps
    time.sleep(0.5)
    assert client.latest_stamp() == stamps[-1]
    stamps.append(client.step(stamps[-1], [0]))                      # and the node goes on
    info = client.info(stamps[-1])
    assert info.rejected_motor_commands == 1 and info.sensory_action[0] == 5   # no cell since: the crop stays at 5

    direct = ActiveAtariEnv(AtariConfig(game="breakout", fovea=50), seed=4)
    obs, _ = direct.reset(seed=4)
    frames = [direct.canvas(obs)[:, :, 0]]
    for motor, cell in plan + [(0, -1)]:
        obs = direct.step({"motor": motor, "sensory": cell})[0]
        frames.append(direct.canvas(obs)[:, :, 0])
    for stamp, expected, (_, cell) in zip(stamps, frames, [(None, None)] + plan + [(0, 5)]):
        got = np.frombuffer(bytes(client.by_topic["camera/image_raw"][stamp].data), np.uint8).reshape(84, 84)
        assert (got == expected).all(), stamp
        if cell is not None:
            row, col = direct.grid.positions[cell]
            pose = client.by_topic["camera/pose"][stamp].pose.position
            assert (pose.x, pose.y) == (col, row)


def test_with_a_periphery_the_atari_bridge_publishes_it_on_its_own_topic_as_the_env_sees_it(ros_context):
    from sensor_msgs.msg import Image

    from sim_bridge.atari_env import ActiveAtariEnv, AtariConfig
    from sugarl_ros.ros import ros_io

    overrides = [Parameter(k, value=v) for k, v in (("backend", "atari"), ("atari_game", "boxing"), ("atari_fovea", 30),
                                                     ("atari_periphery", 20), ("seed", 3), ("republish_period", 0.2))]
    ros_context.add(SimBridgeNode(context=ros_context.context, parameter_overrides=overrides))
    client = ros_context.add(atari_client(ros_context))
    periphery: dict[int, Image] = {}
    client.create_subscription(Image, "camera/periphery", lambda m: periphery.setdefault(ros_io.from_time(m.header.stamp), m),
                               ros_io.RELIABLE)
    stamps = [client.wait_for_bridge()]
    for motor in (1, 2):
        stamps.append(client.step(stamps[-1], [motor]))
    wait_until(lambda: all(s in periphery for s in stamps), 20, "a camera/periphery image of every step")
    direct = ActiveAtariEnv(AtariConfig(game="boxing", fovea=30, periphery=20), seed=3)
    observations = [direct.reset(seed=3)[0]] + [direct.step({"motor": m, "sensory": -1})[0] for m in (1, 2)]
    for stamp, obs in zip(stamps, observations):
        msg = periphery[stamp]
        assert (msg.encoding, msg.width, msg.height, msg.header.frame_id) == ("mono8", 20, 20, "atari_screen")
        assert (ros_io.image_to_numpy(msg) == obs["periphery"]).all()
        assert (client.rgb(stamp) == direct.canvas(obs)).all(), "the canvas carries the periphery under the crop"


def test_the_pvm_node_fuses_the_atari_canvases_in_mono8_as_its_pvm_buffer_does(ros_context):
    """The pvm node on an atari bridge: each pvm/observation holds B mono8 frames, the canvases at their own
    crop positions (stack), equal to PVMBuffer over the canvases."""
    from sugarl_msgs.msg import PvmObservation

    from sugarl_ros.core.pvm import PVMBuffer
    from sugarl_ros.nodes.pvm_node import PvmNode
    from sugarl_ros.ros import ros_io

    overrides = [Parameter(k, value=v) for k, v in (("backend", "atari"), ("atari_game", "boxing"), ("atari_fovea", 30),
                                                     ("seed", 1), ("republish_period", 0.2))]
    ros_context.add(SimBridgeNode(context=ros_context.context, parameter_overrides=overrides))
    ros_context.add(PvmNode(context=ros_context.context, parameter_overrides=[
        Parameter("pvm_mode", value="stack"), Parameter("frame_stack", value=3)]))
    client = ros_context.add(atari_client(ros_context))
    seen: dict[int, PvmObservation] = {}
    client.create_subscription(PvmObservation, "pvm/observation", lambda m: seen.setdefault(ros_io.from_time(m.header.stamp), m),
                               ros_io.RELIABLE)
    stamps = [client.wait_for_bridge()]
    for motor in (2, 3, 4):
        stamps.append(client.step(stamps[-1], [motor]))
    wait_until(lambda: all(s in seen for s in stamps), 20, "a pvm/observation of every step")
    buffer = PVMBuffer(3, "stack")
    for stamp in stamps:
        image = client.by_topic["camera/image_raw"][stamp]
        canvas = ros_io.image_to_numpy(image)
        assert canvas.shape == (84, 84, 1) and image.encoding == "mono8"
        buffer.add(0, canvas, None, np.eye(4), stamp)
        msg = seen[stamp]
        assert [f.encoding for f in msg.frames] == ["mono8"] * 3
        fused = ros_io.pvm_observation_to_numpy(msg)
        assert fused.shape == (3, 84, 84) and (fused == buffer.observation()).all()


def test_an_atari_recording_reads_back_as_grey_canvases_with_the_game_action_and_the_crop(ros_context, tmp_path):
    """bridge (atari) -> recorder -> bag -> ingest: mono8 canvases come back HxWx1, the motor action as the
    game's action index and the sensory action as [cell taken, row, column, 0, 0], episode end as truncated."""
    from std_msgs.msg import UInt16

    from sugarl_ros.core.bags import finished_bags
    from sugarl_ros.core.fovea import FoveaGrid
    from sugarl_ros.core.ingest import read_episodes
    from sugarl_ros.nodes.recorder import RecorderNode

    overrides = [Parameter(k, value=v) for k, v in (("backend", "atari"), ("atari_game", "boxing"), ("atari_max_frames", 24),
                                                     ("atari_noop_max", 0), ("seed", 3), ("republish_period", 0.2))]
    ros_context.add(SimBridgeNode(context=ros_context.context, parameter_overrides=overrides))
    ros_context.add(RecorderNode(context=ros_context.context, parameter_overrides=[
        Parameter("bag_dir", value=str(tmp_path / "bags")), Parameter("episodes_per_bag", value=1),
        Parameter("exclude", value="camera/depth,camera/camera_info")]))   # an atari bridge publishes neither
    client = ros_context.add(atari_client(ros_context))
    cells = client.create_publisher(UInt16, "camera/cell", 10)
    wait_until(lambda: cells.get_subscription_count() > 0, 30, "the bridge's camera/cell subscription")
    stamps = [client.wait_for_bridge()]
    time.sleep(1.0)   # the recorder has matched every stream
    plan = [(1, 0), (2, 5), (3, 10), (4, 15), (5, 3), (6, 12)]   # 24 frames: the sixth step truncates
    for motor, cell in plan:
        cells.publish(UInt16(data=cell))
        stamps.append(client.step(stamps[-1], [motor]))
    # the sixth step truncated episode 0 and the next one began at once (its first observation ends the bag)
    infos = client.by_topic["sim/step_info"]
    stamps = sorted(s for s, info in infos.items() if info.episode_id == 0)
    assert len(stamps) == 7 and infos[stamps[-1]].truncated
    wait_until(lambda: finished_bags(tmp_path / "bags"), 30, "the recorder to finish the episode's bag")
    (episode,) = read_episodes(finished_bags(tmp_path / "bags")[0]).episodes
    assert [o.stamp for o in episode] == stamps
    assert all(o.rgb.shape == (84, 84, 1) for o in episode)
    assert (episode[3].rgb == client.rgb(stamps[3])).all()
    grid_positions = FoveaGrid(84, 50).positions
    for obs, (motor, cell) in zip(episode[1:], plan):
        row, col = grid_positions[cell]
        assert obs.motor.tolist() == [motor] and obs.sensory.tolist() == [cell, row, col, 0, 0]
    assert episode[-1].truncated and not episode[-1].terminated

"""The camera adapter and the command output through a real ROS graph, fed by a camera the stack did not make:
640x480 bgr8 at 30 Hz and a pan-tilt JointState; at 10 Hz, observation sets of one stamp come out, bad input is
named and counted while the nodes go on, and commands go out only armed and while images come."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
from sugarl_msgs.msg import StepInfo

from sugarl_ros.core import camera_input
from sugarl_ros.nodes.camera_adapter import CameraAdapter
from sugarl_ros.nodes.command_output import CommandOutput
from sugarl_ros.ros import ros_io
from sugarl_ros.ros.sim_client import wait_until

pytestmark = pytest.mark.graph


class FakeCamera(Node):
    """A driver-like camera: 640x480 bgr8 frames (the centre 480x480 one colour, the sides another) and a
    pan-tilt JointState, at `rate` Hz on a timer; `encoding`, `size` and `joints` can be spoilt mid-stream."""

    def __init__(self, context, rate: float = 30.0) -> None:
        super().__init__("fake_camera", context=context)
        self.pub_image = self.create_publisher(Image, "/cam/image_raw", 10)
        self.pub_joints = self.create_publisher(JointState, "/cam/joint_states", 10)
        self.on, self.encoding, self.size, self.joints = True, "bgr8", (640, 480), (0.3, -0.2)
        self.create_timer(1.0 / rate, self._tick)

    def _tick(self) -> None:
        if not self.on:
            return
        w, h = self.size
        frame = np.zeros((h, w, 3), np.uint8)
        frame[:] = (0, 255, 0)
        frame[:, (w - h) // 2:(w + h) // 2] = (10, 20, 200)   # BGR: red-ish in RGB, what the square crop keeps
        msg = Image(height=h, width=w, encoding=self.encoding, step=w * 3, data=frame.tobytes())
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_image.publish(msg)
        joints = JointState(name=["pan", "tilt"], position=list(self.joints))
        joints.header.stamp = msg.header.stamp
        self.pub_joints.publish(joints)


class Listener(Node):
    """What the adapter and the command output publish."""

    def __init__(self, context) -> None:
        super().__init__("listener", context=context)
        self.lock = threading.Lock()
        self.images: dict[int, Image] = {}
        self.poses: dict[int, PoseStamped] = {}
        self.infos: dict[int, StepInfo] = {}
        self.arrivals: list[float] = []
        self.commands: list[tuple[float, list[float]]] = []
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.create_subscription(Image, "camera/image_raw", lambda m: self._keep(self.images, m), 10)
        self.create_subscription(PoseStamped, "camera/pose", lambda m: self._keep(self.poses, m), 10)
        self.create_subscription(StepInfo, "sim/step_info", self._on_info, 10)
        self.create_subscription(Float64MultiArray, "forward_position_controller/commands",
                                 lambda m: self.commands.append((time.monotonic(), list(m.data))), 10)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.pub_twist = self.create_publisher(Twist, "camera/cmd_vel", 10)
        self.enable = self.create_client(SetBool, "enable")

    def _keep(self, store: dict, msg) -> None:
        with self.lock:
            store[ros_io.from_time(msg.header.stamp)] = msg

    def _on_info(self, msg: StepInfo) -> None:
        self._keep(self.infos, msg)
        self.arrivals.append(time.monotonic())

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics[status.name.rsplit("/", 1)[-1]] = {kv.key: kv.value for kv in status.values}


def adapter(ros_context, **params) -> CameraAdapter:
    params = {"image_topic": "/cam/image_raw", "pose_source": "joints", "joint_state_topic": "/cam/joint_states",
              "mount_xyz": [0.1, 0.0, 1.3], **params}
    return ros_context.add(CameraAdapter(context=ros_context.context,
                                         parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))


def test_the_adapter_publishes_one_stamped_set_at_its_rate_from_the_newest_frame_and_names_bad_input(ros_context):
    camera = ros_context.add(FakeCamera(ros_context.context))
    listener = ros_context.add(Listener(ros_context.context))
    node = adapter(ros_context, episode_s=1.0)
    wait_until(lambda: len(listener.infos) >= 3, 20, "the first observation sets")
    start, count = time.monotonic(), len(listener.arrivals)
    time.sleep(2.5)
    with listener.lock:
        infos = [listener.infos[s] for s in sorted(listener.infos)]
        stamp = max(s for s in listener.infos if s in listener.images and s in listener.poses)
        image, pose, info = listener.images[stamp], listener.poses[stamp], listener.infos[stamp]
    first = [i for i in infos if i.step == 0 and i.episode_id > 0]
    rate = (len(listener.arrivals) - count - len(first)) / (time.monotonic() - start)
    assert 7.0 <= rate <= 12.0, f"{rate:.1f} sets/s at rate_hz 10 (besides the episodes' first)"
    assert (image.width, image.height, image.encoding) == (84, 84, "rgb8")
    rgb = ros_io.image_to_numpy(image)
    assert np.all(np.abs(rgb.astype(int) - (200, 20, 10)) <= 1), "bgr8 decoded, the sides cropped away"
    expected = camera_input.pan_tilt_pose(0.3, -0.2, [0.1, 0.0, 1.3], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(ros_io.pose_to_matrix(pose.pose), expected, atol=1e-6)
    assert info.reward == 0.0 and not info.terminated
    assert abs(ros_io.from_time(node.get_clock().now().to_msg()) - stamp) < 2e9, "stamped by the adapter's clock"
    # one set per step, none skipped; each 1-s episode's truncated last set is followed at once (not a period
    # later, which would leave the policy a period without an answer) by the next episode's first
    for before, after in zip(infos, infos[1:]):
        stamps = ros_io.from_time(before.header.stamp), ros_io.from_time(after.header.stamp)
        if before.truncated:
            assert (after.episode_id, after.step) == (before.episode_id + 1, 0)
            assert 0 < stamps[1] - stamps[0] < 20e6, f"the next episode {(stamps[1] - stamps[0]) / 1e6:.1f} ms later"
        else:
            assert (after.episode_id, after.step) == (before.episode_id, before.step + 1)
    assert len(first) >= 2, [(i.episode_id, i.step, i.truncated) for i in infos]
    # spoilt input: named and counted, the node goes on with what is good
    camera.encoding = "nv12"
    time.sleep(0.5)
    camera.encoding, camera.size = "bgr8", (320, 240)
    time.sleep(0.5)
    camera.size, camera.joints = (640, 480), (float("nan"), 0.0)
    time.sleep(0.5)
    camera.joints = (0.3, -0.2)
    wait_until(lambda: {"rejected.image_encoding", "rejected.image_size_changed", "rejected.joint_state_values"}
               <= set(listener.diagnostics.get("camera_adapter", {})), 10, "the three rejections on /diagnostics")
    count = len(listener.arrivals)
    wait_until(lambda: len(listener.arrivals) >= count + 5, 10, "sets again once the frames are good")
    assert node.slots.dropped > 0 and node.slots.used < node.slots.received, "a 30 Hz camera at 10 Hz: frames dropped"
    # no frames: no sets (and said once)
    camera.on = False
    time.sleep(1.0)
    count = len(listener.arrivals)
    time.sleep(1.0)
    assert len(listener.arrivals) == count, "stale images make no observation set"


def test_the_adapter_takes_pose_k_and_depth_from_the_drivers_topics_or_a_fixed_pose_and_counts_frames_never_taken(
        ros_context):
    """pose_source pose: the driver's PoseStamped is the set's pose; camera_info: K scaled to the 84x84 centre crop
    (by hand: fx 500 -> 87.5, cx 320 -> (320 - 80 + 0.5) x 84/480 - 0.5); depth: cropped and resized like the image.
    Then a fixed pose, and an adapter slower than the camera: the frames its newest-only reader overwrote while it
    worked never reach it, and it counts them from the driver's sequence numbers. Last, use_sim_time: the sets are
    stamped on the simulator's /clock."""
    from sensor_msgs.msg import CameraInfo

    camera = ros_context.add(FakeCamera(ros_context.context))
    listener = ros_context.add(Listener(ros_context.context))
    got: dict[str, list] = {"info": [], "depth": []}
    listener.create_subscription(CameraInfo, "camera/camera_info", got["info"].append, 10)
    listener.create_subscription(Image, "camera/depth", got["depth"].append, 10)
    driver = ros_context.add(Node("fake_driver_extras", context=ros_context.context))
    pub_pose = driver.create_publisher(PoseStamped, "/cam/pose", 10)
    pub_info = driver.create_publisher(CameraInfo, "/cam/camera_info", 10)
    pub_depth = driver.create_publisher(Image, "/cam/depth", 10)
    world = camera_input.fixed_pose([1.0, 2.0, 3.0], [0.0, 20.0, 45.0])
    depth = np.full((480, 640), 5.0, np.float32)
    depth[:, 80:560] = 2.0   # the centre square, which the crop keeps

    def extras() -> None:
        stamp = driver.get_clock().now().nanoseconds
        pub_pose.publish(ros_io.pose_stamped(world, stamp))
        pub_info.publish(ros_io.camera_info(np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]), 640, 480, stamp))
        pub_depth.publish(ros_io.depth_to_image(depth, stamp))
    driver.create_timer(0.05, extras)
    node = adapter(ros_context, pose_source="pose", pose_topic="/cam/pose", camera_info_topic="/cam/camera_info",
                   depth_topic="/cam/depth")
    wait_until(lambda: len(got["info"]) >= 3 and len(got["depth"]) >= 3 and len(listener.poses) >= 3, 20,
               "sets with K and depth")
    with listener.lock:
        pose = listener.poses[max(listener.poses)]
    np.testing.assert_allclose(ros_io.pose_to_matrix(pose.pose), world, atol=1e-6)
    k = np.array(got["info"][-1].k).reshape(3, 3)
    assert (got["info"][-1].width, got["info"][-1].height) == (84, 84)
    np.testing.assert_allclose(k, [[87.5, 0, 41.5875], [0, 87.5, 41.5875], [0, 0, 1]], atol=1e-9)
    d = ros_io.image_to_numpy(got["depth"][-1])
    assert d.shape[:2] == (84, 84) and np.all(d == 2.0), "depth cut and resized as the image"
    node.destroy_node()

    class Slow(CameraAdapter):   # 0.25 s a set: the ~7 frames that come meanwhile overwrite each other
        sequences: list[int] = []

        def _on_image(self, msg, info) -> None:
            self.sequences.append(info["publication_sequence_number"])
            super()._on_image(msg, info)

        def _publish(self, rgb, source) -> None:
            super()._publish(rgb, source)
            time.sleep(0.25)
    camera.on = False   # frames from a thread of their own: the executor's sleeping adapter must not stop them
    frames = driver.create_publisher(Image, "/cam/fast/image_raw", 10)
    stop = threading.Event()

    def feed() -> None:
        while not stop.is_set():
            frames.publish(Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(12)))
            time.sleep(1 / 30)
    listener.poses.clear()
    slow = ros_context.add(Slow(context=ros_context.context, parameter_overrides=[
        Parameter("image_topic", value="/cam/fast/image_raw"), Parameter("fixed_xyz", value=[0.5, 0.0, 1.0])]))
    # the feed starts once the slow adapter's subscription has met it (discovery on a loaded machine is slow)
    wait_until(lambda: frames.get_subscription_count() >= 1, 30, "the slow adapter's subscription")
    threading.Thread(target=feed, daemon=True).start()
    try:
        wait_until(lambda: slow.published >= 8, 40, "the slow adapter's sets")
    finally:
        stop.set()
    with listener.lock:
        pose = listener.poses[max(listener.poses)]
    np.testing.assert_allclose(ros_io.pose_to_matrix(pose.pose), camera_input.fixed_pose([0.5, 0.0, 1.0], [0.0, 0.0, 0.0]),
                               atol=1e-6)
    slots = slow.slots
    assert slots.missed >= 2 * slow.published, f"{slots.missed} frames counted missed in {slow.published} slow sets"
    assert slots.received + slots.missed == slow.sequences[-1] - slow.sequences[0] + 1, \
        "every frame the driver published since the first taken: taken or counted missed"
    slow.destroy_node()
    # a simulator's camera: with use_sim_time the sets are stamped on its /clock (here 1000 s on)
    from rosgraph_msgs.msg import Clock

    clock = driver.create_publisher(Clock, "/clock", 10)
    sim = [1000.0]

    def tick() -> None:
        sim[0] += 0.01
        clock.publish(Clock(clock=ros_io.to_time(int(sim[0] * 1e9))))
    driver.create_timer(0.01, tick)
    time.sleep(0.5)   # the slow adapter's last sets delivered
    with listener.lock:
        listener.infos.clear()
    camera.on = True
    sim_adapter = adapter(ros_context, use_sim_time=True)
    wait_until(lambda: sim_adapter.published >= 5, 20, "sets on the simulator's clock")
    with listener.lock:
        stamps = sorted(listener.infos)
    assert stamps and all(abs(s / 1e9 - sim[0]) < 5.0 for s in stamps), \
        f"stamped {stamps[-1] / 1e9:.2f} s, /clock {sim[0]:.2f} s"


def test_commands_go_out_armed_and_live_and_turn_safe_within_stale_after_s_when_images_stop(ros_context):
    camera = ros_context.add(FakeCamera(ros_context.context))
    listener = ros_context.add(Listener(ros_context.context))
    params = {"frames_topic": "/cam/image_raw", "joint_state_topic": "/cam/joint_states", "rate_hz": 10.0,
              "stale_after_s": 0.4, "smoothing": 1.0}
    output = ros_context.add(CommandOutput(context=ros_context.context,
                                           parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))
    stop = threading.Event()

    def policy() -> None:   # a policy answering at 10 Hz: pan left at 0.5 rad/s
        while not stop.is_set():
            msg = Twist()
            msg.angular.z, msg.linear.x = 0.5, 0.2
            listener.pub_twist.publish(msg)
            time.sleep(0.1)
    threading.Thread(target=policy, daemon=True).start()
    try:
        wait_until(lambda: len(listener.commands) >= 5, 10, "safe commands while disarmed: the measured position held")
        assert all(c == pytest.approx([0.3, -0.2]) for _, c in listener.commands), "disarmed means only safe commands"
        assert listener.enable.wait_for_service(timeout_sec=10)
        future = listener.enable.call_async(SetBool.Request(data=True))
        wait_until(future.done, 10, "the enable service")
        assert future.result().success
        armed_at = time.monotonic()
        time.sleep(1.5)
        live = [c for t, c in listener.commands if t > armed_at + 0.3]
        # the measured pan (0.3) goes on: each command is 0.5 rad/s x its ~0.1 s on from it
        assert live and all(c[0] == pytest.approx(0.35, abs=0.02) and c[1] == pytest.approx(-0.2) for c in live)
        assert output.head.linear_dropped > 0
        camera.on = False
        stopped = time.monotonic()
        time.sleep(1.2)
        late = [c for t, c in listener.commands if t > stopped + 0.4 + 0.1 + 0.05]
        assert late and all(c == late[0] for c in late), "stale images: the held position, not the policy's"
        # within the live commands' own spread (each is 0.5 rad/s x its measured ~0.1 s: +-0.02 under load), well apart
        # from the measured 0.3 a wrong hold would send
        assert late[0] == pytest.approx(live[-1], abs=0.02), "what is held is the last live command, not the measured 0.3"
        assert output.watchdog.reason.startswith("the newest image is")
        wait_until(lambda: listener.diagnostics.get("command_output", {}).get("safe_because", "").startswith(
            "the newest image is"), 5, "why the command is safe, on /diagnostics")
        camera.on = True
        wait_until(lambda: output.watchdog.reason == "", 5, "commands resuming with the frames")
        stop.set()
        time.sleep(0.6)
        assert "has not answered" in output.watchdog.reason
        assert listener.commands[-1][1] == pytest.approx([0.35, -0.2], abs=0.02), "a silent policy: its last command held"
    finally:
        stop.set()


def test_a_position_output_commands_nothing_until_it_knows_where_the_head_is(ros_context):
    """Armed, fresh images and a policy answering: a position output with no JointState yet and no
    initial_position sends nothing (integrating from 0 rad would swing the head there); the first JointState
    makes it live, from the measured position. With initial_position given, or a velocity output, it is live
    from the start."""
    for given in (Parameter("initial_position", value=[0.3, 0.0]), Parameter("command_mode", value="velocity")):
        other = CommandOutput(context=ros_context.context, parameter_overrides=[given])
        assert other.watchdog.position_known, given.name
        other.destroy_node()
    out = ros_context.add(CommandOutput(context=ros_context.context, parameter_overrides=[
        Parameter("armed_at_start", value=True), Parameter("joint_state_topic", value="/head/joint_states")]))
    assert not out.watchdog.position_known
    node = ros_context.add(Node("head_driver", context=ros_context.context))
    got: list = []
    node.create_subscription(Float64MultiArray, "/forward_position_controller/commands", lambda m: got.append(list(m.data)), 10)
    frames, twists = node.create_publisher(Image, "camera/image_raw", 10), node.create_publisher(Twist, "camera/cmd_vel", 10)
    joints = node.create_publisher(JointState, "/head/joint_states", 10)
    turn = Twist()
    turn.angular.z = 0.5

    def feed(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            frames.publish(Image(height=1, width=1, encoding="rgb8", step=3, data=b"\0\0\0"))
            twists.publish(turn)
            time.sleep(0.05)
    feed(1.0)
    assert got == [] and out.watchdog.cause == "unknown", got
    joints.publish(JointState(name=["pan", "tilt"], position=[0.7, 0.2]))
    feed(1.0)
    assert got and abs(got[0][0] - 0.7) < 0.1 and abs(got[0][1] - 0.2) < 1e-6, got[:3]


def test_the_deploy_launch_drives_a_pan_tilt_rig_at_its_rate_safely_and_refuses_a_checkpoint_that_does_not_fit(
        ros_context, tmp_path, monkeypatch):
    """configs/deploy.yaml against a pan-tilt rig of the test's own (test/pan_tilt_rig.py: 640x480 bgr8 at 30 Hz with
    jitter and drops, JointState, no step_info or /clock, driven only by Float64MultiArray): disarmed it gets only
    the held position; armed, the policy's answers and the commands at rate_hz (+-10% over 10 s, across 3-s
    episodes' boundaries), no motor action, and joints inside the soft limits; stopped
    images bring the safe command within stale_after_s + a period, and commands resume with them; a bad
    encoding, a size change and NaN joints are named with the nodes running on; a checkpoint of another input
    size is refused by name; with record=true its bags are ones sugarl-bag reads and sugarl-export exports."""
    from launch_run import REPO, Launch
    from pan_tilt_rig import PanTiltRig
    from sugarl_ros.core.agents.drq import SugarlAgent
    from sugarl_ros.core.config import AgentConfig

    cfg = AgentConfig(hidden_dim=32, feature_dim=16, bf16=False)
    SugarlAgent(7, 84, cfg, seed=1).save(tmp_path / "look.pt")
    SugarlAgent(7, 64, cfg, seed=1).save(tmp_path / "small.pt")
    rig = PanTiltRig(ros_context.context)
    ros_context.add(rig)
    node = ros_context.add(Node("operator", context=ros_context.context))
    enable = node.create_client(SetBool, "/actor_0/enable")
    targets: list[tuple[float, np.ndarray]] = []
    node.create_subscription(Float64MultiArray, "/forward_position_controller/commands",
                             lambda m: targets.append((time.monotonic(), np.asarray(m.data, float))), 10)
    answers: list[float] = []   # the policy's own commands: a rate of the output's alone would count safe ones too
    node.create_subscription(Twist, "/actor_0/camera/cmd_vel", lambda m: answers.append(time.monotonic()), 10)
    sets = ("image_topic=/rig/image_raw", "nodes.camera_adapter.parameters.pose_source=joints",
            "nodes.camera_adapter.parameters.joint_state_topic=/rig/joint_states",
            "nodes.command_output.parameters.joint_state_topic=/rig/joint_states")
    with Launch(tmp_path / "runs", f"checkpoint={tmp_path / 'look.pt'}", *sets, "record=true",
                "nodes.camera_adapter.parameters.episode_s=3.0", config=REPO / "configs" / "deploy.yaml", name="deploy") as run:
        assert enable.wait_for_service(timeout_sec=120), run.output()[-3000:]
        wait_until(lambda: "deploying checkpoint" in run.output() and len(targets) >= 5, 60, "the policy and safe commands")
        time.sleep(1.0)
        assert np.allclose(rig.joints, 0.0) and all(np.allclose(t, 0.0) for _, t in targets), "disarmed: the held position"
        future = enable.call_async(SetBool.Request(data=True))
        wait_until(future.done, 10, "the enable service")
        time.sleep(1.0)
        count, start = rig.commands, time.monotonic()
        joints = []
        while time.monotonic() < start + 10.0:
            joints.append(rig.joints.copy())
            time.sleep(0.05)
        rate = (rig.commands - count) / (time.monotonic() - start)
        assert 9.0 <= rate <= 11.0, f"{rate:.2f} commands/s at rate_hz 10:\n{run.output()[-3000:]}"
        policy_rate = sum(start <= t < start + 10.0 for t in answers) / 10.0   # 3-s episodes: 3 boundaries in it
        assert 9.0 <= policy_rate <= 11.0, f"the policy answered {policy_rate:.2f} sets/s at rate_hz 10"
        assert "has not answered" not in run.output(), "no watchdog trip at the episodes' boundaries"
        assert node.count_publishers("/actor_0/motor/command") == 0, "motor_topic '': no motor action published"
        joints = np.array(joints)
        assert np.all(joints >= [-1.57 - 1e-6, -0.5 - 1e-6]) and np.all(joints <= [1.57 + 1e-6, 0.8 + 1e-6])
        assert np.ptp(joints, axis=0).max() > 0.01, "the head moved as commanded"
        # the images stop: the safe command (the held position) within stale_after_s + a period, then again live
        rig.on = False
        stopped = time.monotonic()
        time.sleep(1.5)
        late = [t for at, t in targets if at > stopped + 0.5 + 0.1]
        assert late and all(np.allclose(t, late[0]) for t in late), "stale images: one held position"
        assert run.output().count("safe command: the newest image is") == 1, "said once"
        rig.on = True
        resumed = time.monotonic()
        time.sleep(1.5)
        live = [t for at, t in targets if at > resumed + 0.5]
        assert len({tuple(np.round(t, 6)) for t in live}) > 1, f"commands resume with the frames:\n{run.output()[-2000:]}"
        # spoilt input, named; the launch runs on
        for spoil, undo, said in ((lambda: setattr(rig, "encoding", "bgr16"), lambda: setattr(rig, "encoding", "bgr8"),
                                   "encoding 'bgr16'"),
                                  (lambda: setattr(rig, "size", (320, 240)), lambda: setattr(rig, "size", (640, 480)),
                                   "320x240, the first image was 640x480"),
                                  (lambda: setattr(rig, "spoil_joints", True), lambda: setattr(rig, "spoil_joints", False),
                                   "position of 'pan' is nan")):
            spoil()
            wait_until(lambda: said in run.output(), 10, said)
            undo()
        count = len(answers)
        wait_until(lambda: len(answers) > count + 10, 10, "the policy's answers after the spoilt input")
        assert run.proc.poll() is None and "Traceback" not in run.output()
        print(f"untrained policy: the ball {np.median(rig.centre_distance):.0f} px from the image centre (median)")
    # record=true: real bags, 3-s episodes, that sugarl-bag reads (and the trainer's checks pass)
    from sugarl_ros.tools import bag

    bags = tmp_path / "runs" / "deploy" / "bags"
    assert len([d for d in (bags / "actor_0").glob("bag_*")]) >= 4 and bag.main(["check", str(bags)]) == 0
    # their steps' camera actions are the head's measured motion (pan: yaw, tilt: pitch), not zeros
    from sugarl_ros.core.ingest import read_episodes

    steps = np.array([o.sensory for d in sorted((bags / "actor_0").glob("bag_*"))
                      for e in read_episodes(d).episodes for o in e[1:]])
    assert np.all(np.abs(steps) <= 1.0) and np.all(steps[:, :3] == 0.0), "a pan-tilt head only turns"
    assert np.mean(np.abs(steps[:, 3:]).max(axis=1) > 0.01) > 0.2, "the armed head's turns are in the bags"
    # and they export as a Minari dataset: the camera's actions, no motor ones
    import minari

    from sugarl_ros.tools import export

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    assert export.main(["minari", str(bags / "actor_0"), "--name", "sugarl/rig-deploy-v0"]) == 0
    dataset = minari.load_dataset("sugarl/rig-deploy-v0")
    assert dataset.total_steps == len(steps) and dataset.action_space.shape == (steps.shape[1],)
    targets.clear()
    with Launch(tmp_path / "runs", f"checkpoint={tmp_path / 'small.pt'}", *sets, "nodes.command_output.parameters."
                "armed_at_start=true", config=REPO / "configs" / "deploy.yaml", name="refused") as run:
        wait_until(lambda: "refused: checkpoint" in run.output(), 120, "the refusal")
        assert "image 64x64, the camera adapter sends 84x84" in run.output()
        time.sleep(2.0)
        held = rig.joints.copy()
        assert targets and all(np.allclose(t, targets[0][1]) for _, t in targets), \
            "armed, but the policy is silent: only the held (measured) position"
        assert np.allclose(rig.joints, held, atol=1e-3) and run.proc.poll() is None, "the nodes run on"

"""EpisodeRecorder: each message once, in the bag of its episode, Twists at the step they answer,
bags rotating every N episodes and finished only when complete, max_episodes."""
from __future__ import annotations

import json
import shutil

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo
from sugarl_msgs.msg import MotorCommand, StepInfo

from launch_run import read_bag
from sugarl_ros.core.ingest import read_episodes
from sugarl_ros.core.bags import TOPICS, finished_bags, header_stamp, unfinished_bags
from sugarl_ros.core.recording import MAX_WAITING_SETS, EpisodeRecorder
from sugarl_ros.ros import ros_io

NAMES = {t: f"/actor_0/{t}" for t in TOPICS}
STEP_NS = 100_000_000


def observation(stamp: int, episode: int, step: int, over: bool, size: int = 4) -> list[tuple[str, bytes, tuple | None]]:
    info = StepInfo(episode_id=episode, step=step, truncated=over)
    info.header.stamp = ros_io.to_time(stamp)
    pose = PoseStamped()
    pose.header.stamp = ros_io.to_time(stamp)
    caminfo = CameraInfo()
    caminfo.header.stamp = ros_io.to_time(stamp)
    rgb = np.full((size, size, 3), (stamp // STEP_NS) % 256, np.uint8)
    return [("camera/image_raw", serialize_message(ros_io.rgb_to_image(rgb, stamp)), None),
            ("camera/depth", serialize_message(ros_io.depth_to_image(np.ones((size, size)), stamp)), None),
            ("camera/camera_info", serialize_message(caminfo), None), ("camera/pose", serialize_message(pose), None),
            ("sim/step_info", serialize_message(info), (episode, step, over))]


def answer(stamp: int, value: float) -> list[tuple[str, bytes, None]]:
    command = MotorCommand(action=[value] * 7)
    command.header.stamp = ros_io.to_time(stamp)
    return [("camera/cmd_vel", serialize_message(ros_io.twist(yaw_rate=value)), None), ("motor/command", serialize_message(command), None)]


def episodes(count: int, steps: int, start_stamp: int = STEP_NS, first_episode: int = 0, size: int = 4):
    """The bridge's stream: each observation set (republished once), then the policy's answer."""
    stamp = start_stamp
    for episode in range(first_episode, first_episode + count):
        for step in range(steps + 1):
            over = step == steps
            obs = observation(stamp, episode, step, over, size)
            yield obs
            yield obs                       # the bridge repeats a pending set for late joiners
            if not over:
                yield answer(stamp, step / steps)
            stamp += STEP_NS
        stamp += STEP_NS                    # sim time moves on at a reset too


def test_rotating_bags_hold_each_message_once_in_its_episode_with_twists_at_the_step_they_answer(tmp_path):
    rec = EpisodeRecorder(tmp_path, NAMES, episodes_per_bag=2)
    now, consumable = 0.0, False
    for batch in episodes(5, 3):
        for topic, raw, info in batch:
            rec.on_message(topic, raw, now, info)
        now += 0.01
        consumable |= bool(finished_bags(tmp_path) and unfinished_bags(tmp_path))
    assert consumable, "no bag was finished while recording went on"
    rec.close()
    bags = finished_bags(tmp_path)
    assert [b.name for b in bags] == ["bag_0000", "bag_0001", "bag_0002"]
    for bag_path, episodes_in in zip(bags, ([0, 1], [2, 3], [4])):
        bag = read_bag(bag_path)
        infos = [m for _, _, m in bag["sim/step_info"]]
        assert sorted({i.episode_id for i in infos}) == episodes_in
        assert [(i.episode_id, i.step) for i in infos] == [(e, s) for e in episodes_in for s in range(4)]
        obs = [stamp for _, stamp, _ in bag["sim/step_info"]]
        for topic in ("camera/image_raw", "camera/depth", "camera/camera_info", "camera/pose"):
            assert [stamp for _, stamp, _ in bag[topic]] == obs, topic
        commands = [stamp for _, stamp, _ in bag["motor/command"]]
        assert commands == [s for s, i in zip(obs, infos) if not i.truncated]
        assert [t for t, _, _ in bag["camera/cmd_vel"]] == commands
        for (_, _, twist), (_, _, command) in zip(bag["camera/cmd_vel"], bag["motor/command"]):
            assert np.float32(twist.angular.z) == command.action[0], "a Twist is logged at the step it answers"
    assert rec.counters.repeats == 5 * 4 * 5


def test_pieces_that_arrive_before_their_step_info_wait_for_it_and_max_episodes_ends_the_recording(tmp_path):
    rec = EpisodeRecorder(tmp_path, NAMES, episodes_per_bag=10, max_episodes=2)
    for batch in episodes(3, 2):
        for topic, raw, info in reversed(batch):   # sim/step_info first, or last: the order must not matter
            rec.on_message(topic, raw, 0.0, info)
    assert rec.done
    bags = finished_bags(tmp_path)
    assert len(bags) == 1 and unfinished_bags(tmp_path) == []
    bag = read_bag(bags[0])
    assert [(m.episode_id, m.step) for _, _, m in bag["sim/step_info"]] == [(e, s) for e in (0, 1) for s in range(3)]
    assert len(bag["camera/image_raw"]) == 6, "nothing of the third episode is recorded"


def test_a_twist_taken_before_the_step_info_it_answers_is_logged_at_that_step_and_one_without_a_command_where_it_came(tmp_path):
    """The policy's Twist for step k can reach the recorder before the bridge's step_info of k (two writers:
    no order between them; composed with the bridge it often does). It belongs to k, whose command follows,
    not to k-1, which was answered already. A Twist that no command follows (a person driving the camera)
    stays at the observation it was received under."""
    rec = EpisodeRecorder(tmp_path, NAMES, episodes_per_bag=5)
    s = [STEP_NS * (k + 1) for k in range(4)]

    def feed(messages):
        for topic, raw, info in messages:
            rec.on_message(topic, raw, 0.0, info)

    feed(observation(s[0], 0, 0, False))
    feed(answer(s[0], 0.1))
    obs1 = observation(s[1], 0, 1, False)
    twist1, command1 = answer(s[1], 0.2)
    feed(obs1[:-1] + [twist1] + obs1[-1:] + [command1])   # the Twist before the step_info it answers
    feed(observation(s[2], 0, 2, False))
    feed(answer(s[2], 0.3)[:1])                          # a Twist and no command: someone drives the camera
    feed(observation(s[3], 0, 3, True))
    # the next episode's first Twist before its step_info: the episode's last observation, which no policy
    # answers, must not take it (a full-suite run logged every Twist of an episode one step early)
    s5 = s[3] + 2 * STEP_NS
    first = observation(s5, 1, 0, False)
    twist5, command5 = answer(s5, 0.5)
    feed(first[:-1] + [twist5] + first[-1:] + [command5])
    feed(observation(s5 + STEP_NS, 1, 1, True))
    rec.close()
    bag = read_bag(finished_bags(tmp_path)[0])
    logged = [(log_time, round(float(twist.angular.z), 3)) for log_time, _, twist in bag["camera/cmd_vel"]]
    assert logged == [(s[0], 0.1), (s[1], 0.2), (s[2], 0.3), (s5, 0.5)], logged


def feed_all(rec: EpisodeRecorder, stream, now: float) -> float:
    for batch in stream:
        for topic, raw, info in batch:
            rec.on_message(topic, raw, now, info)
        now += 0.1
        rec.tick(now)
    return now


def test_a_full_disk_stops_recording_with_a_clear_error_no_finished_bag_is_unreadable_and_room_again_resumes(small_disk):
    """64x64 images: about 28 KiB a step, so 512 KiB are full in the third or fourth 6-step episode."""
    bag_dir = small_disk("512k") / "bags"
    rec = EpisodeRecorder(bag_dir, NAMES, episodes_per_bag=1)
    now = feed_all(rec, episodes(8, 5, size=64), 0.0)   # nothing raises
    assert "No space left on device" in rec.error and str(bag_dir) in rec.error, rec.error
    assert rec.counters.write_errors >= 1 and rec.counters.not_recorded > 0
    full = finished_bags(bag_dir)
    # the bag the disk filled up in stays unfinished for salvage; those of the episodes after it had nothing
    assert 1 <= len(full) < 8 and len(unfinished_bags(bag_dir)) == 1, (full, unfinished_bags(bag_dir))
    for bag in full:   # every finished bag is whole: one complete episode of 6 observations
        (episode,) = read_episodes(bag).episodes
        assert len(episode) == 6 and episode[-1].truncated
    for bag in full:   # room again: the next episode is recorded whole into a new bag
        shutil.rmtree(bag)
    feed_all(rec, episodes(1, 5, start_stamp=100 * STEP_NS, first_episode=8, size=64), now)
    assert rec.error == "" and "recording again from episode 8" in rec.resumed
    (bag,) = rec.close()[len(full):]
    assert finished_bags(bag_dir) == [bag]
    (episode,) = read_episodes(bag).episodes
    assert [o.episode for o in episode] == [8] * 6 and [o.step for o in episode] == list(range(6))


def test_stray_pieces_never_reach_a_bag_or_open_one_and_incomplete_sets_are_dropped(tmp_path):
    """A foreign node's lone messages between the real steps: a step info of another episode (which must
    not open or rotate a bag), an image, a pose. The bags hold exactly the real steps, and what waits
    stays bounded (incomplete sets are dropped after the timeout, and beyond MAX_WAITING_SETS)."""
    rec = EpisodeRecorder(tmp_path, NAMES, episodes_per_bag=1, incomplete_timeout=1.0)
    now = 0.0
    for batch in episodes(3, 3):
        for topic, raw, info in batch:
            rec.on_message(topic, raw, now, info)
        if batch[0][0] != "camera/image_raw":
            continue   # the policy's answer
        stamp = header_stamp(batch[0][1])
        stray = dict((t, (r, i)) for t, r, i in observation(stamp + 1, 99, 5, False))
        rec.on_message("sim/step_info", stray["sim/step_info"][0], now, stray["sim/step_info"][1])
        rec.on_message("camera/image_raw", observation(stamp + 2, 0, 0, False)[0][1], now, None)
        rec.on_message("camera/pose", observation(stamp + 3, 0, 0, False)[3][1], now, None)
        now += 0.3
        rec.tick(now)
    for k in range(MAX_WAITING_SETS + 50):   # a flood of lone images at fresh stamps, all at once
        rec.on_message("camera/image_raw", observation(10**12 + k, 0, 0, False)[0][1], now, None)
    rec.tick(now)
    assert len(rec.waiting) <= MAX_WAITING_SETS
    bags = rec.close()
    assert len(bags) == 3 and finished_bags(tmp_path) == bags
    for episode, bag in enumerate(bags):
        (steps,) = read_episodes(bag).episodes
        assert [(o.episode, o.step) for o in steps] == [(episode, s) for s in range(4)]
    assert rec.counters.incomplete == 3 * 4 * 3 + MAX_WAITING_SETS + 50 and rec.waiting == {}   # 3 strays a step


def test_every_bag_says_what_made_it_and_a_salvaged_bag_keeps_it(tmp_path):
    """The bridge's sim/description (latched, unstamped) goes into every bag at its first set, also into a
    bag opened before it came; a recorder killed mid-bag leaves it in the part that salvage recovers."""
    from std_msgs.msg import String

    from sugarl_ros.core import backends
    from sugarl_ros.core.bags import salvage

    description = {**backends.description("atari", backends.BackendSettings()), "image_encoding": "mono8"}
    rec = EpisodeRecorder(tmp_path / "bags", NAMES, episodes_per_bag=1)
    stream = list(episodes(3, 3))
    now = feed_all(rec, stream[:1], 0.0)   # the first bag opens before the description comes
    rec.on_message("sim/description", serialize_message(String(data=json.dumps(description))), now)
    now = feed_all(rec, stream[1:-4], now)
    rec.tick(now + 5)                       # flushed: what a SIGKILL now leaves on disk
    killed = tmp_path / "killed" / "in_progress"
    shutil.copytree(unfinished_bags(tmp_path / "bags")[0], killed / "bag_0002")
    feed_all(rec, stream[-4:], now)
    rec.close()
    bags = finished_bags(tmp_path / "bags")
    assert len(bags) == 3 and all(read_episodes(b).description == description for b in bags)
    assert [len(read_bag(b)["sim/description"]) for b in bags] == [1, 1, 1], "once a bag"
    report = salvage(killed / "bag_0002")
    assert report.bag is not None and read_episodes(report.bag).description == description
    assert read_episodes(bags[0]).episodes, "the description is no observation"

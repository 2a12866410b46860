"""BagWriter: finished only when closed, rosbag2's QoS metadata, flushed data survives SIGKILL, salvage."""
from __future__ import annotations

import os
import signal

import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from sugarl_ros.core.bags import (BagError, BagWriter, finished_bags, header_stamp, next_bag_index, salvage, typestore,
                                  unfinished_bags)
from sugarl_ros.ros import ros_io

IMAGE = "/g/camera/image_raw"


def _serialized(i: int) -> bytes:
    return serialize_message(ros_io.rgb_to_image(np.full((8, 8, 3), i % 256, np.uint8), (i + 1) * 100_000_000))


# serialised once, at import (before any test forks a writer): rclpy leaves CDR alignment padding uninitialised,
# so two serialisations of one message may differ in their padding bytes, and a bag's bytes are compared with these
_IMAGES = [_serialized(i) for i in range(64)]


def image(i: int) -> bytes:
    return _IMAGES[i]


def read(path):
    with AnyReader([path], default_typestore=typestore()) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


def test_header_stamp_reads_the_cdr_header_without_deserialising():
    assert header_stamp(image(41)) == 4_200_000_000
    with pytest.raises(ValueError):
        header_stamp(b"\x00\x01\x00")


@pytest.mark.parametrize("storage, compression", [("mcap", "none"), ("mcap", "zstd"), ("sqlite3", "none")])
def test_a_bag_is_finished_only_when_closed_with_rosbag2_qos_metadata(tmp_path, storage, compression):
    path = tmp_path / "bags" / "bag_0000"
    with BagWriter(path, {IMAGE: "sensor_msgs/msg/Image"}, storage, compression) as bag:
        for i in range(5):
            bag.write(IMAGE, (i + 1) * 100_000_000, image(i))
        assert finished_bags(tmp_path / "bags") == []
        assert unfinished_bags(tmp_path / "bags") == [tmp_path / "bags" / "in_progress" / "bag_0000"]
    assert finished_bags(tmp_path / "bags") == [path] and unfinished_bags(tmp_path / "bags") == []
    assert [raw for _, _, raw in read(path)] == [image(i) for i in range(5)]
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"][0]
    assert (qos["reliability"], qos["history"], qos["durability"]) == ("reliable", "keep_last", "volatile")
    assert qos["deadline"] == qos["lifespan"] == qos["liveliness_lease_duration"] == {"sec": 0, "nsec": 0}
    assert meta["storage_identifier"] == storage
    assert next_bag_index(tmp_path / "bags") == 1


def test_bad_arguments_and_an_existing_bag_are_errors_naming_the_path(tmp_path):
    with pytest.raises(BagError, match="zstd.*mcap"):
        BagWriter(tmp_path / "b", {IMAGE: "sensor_msgs/msg/Image"}, "sqlite3", "zstd")
    (tmp_path / "b").mkdir()
    with pytest.raises(BagError, match=str(tmp_path / "b")):
        BagWriter(tmp_path / "b", {IMAGE: "sensor_msgs/msg/Image"}).open()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_what_was_flushed_survives_a_sigkill_and_salvage_recovers_it_into_a_finished_bag(tmp_path, storage):
    bag_dir = tmp_path / "bags"
    pid = os.fork()
    if pid == 0:   # a writer killed mid-bag: 30 messages flushed, 7 more written but not flushed
        try:
            writer = BagWriter(bag_dir / "bag_0003", {IMAGE: "sensor_msgs/msg/Image"}, storage).open()
            for i in range(37):
                writer.write(IMAGE, (i + 1) * 100_000_000, image(i))
                if i == 29:
                    writer.flush()
        finally:
            os.kill(os.getpid(), signal.SIGKILL)
    os.waitpid(pid, 0)
    assert finished_bags(bag_dir) == [] and len(unfinished_bags(bag_dir)) == 1
    report = salvage(unfinished_bags(bag_dir)[0])
    assert report.bag == bag_dir / "bag_0003" and finished_bags(bag_dir) == [report.bag]
    recovered = [raw for _, _, raw in read(report.bag)]
    assert 30 <= len(recovered) <= 37 and recovered == [image(i) for i in range(len(recovered))]
    assert "in_progress/bag_0003" in report.describe() and str(len(recovered)) in report.describe()
    assert unfinished_bags(bag_dir) == []


def test_an_unreadable_unfinished_bag_is_reported_and_kept(tmp_path):
    partial = tmp_path / "bags" / "in_progress" / "bag_0000"
    partial.mkdir(parents=True)
    (partial / "bag_0000.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 40)
    report = salvage(partial)
    assert report.bag is None and "nothing readable" in report.describe() and str(partial) in report.describe()
    assert partial.exists() and finished_bags(tmp_path / "bags") == []


def test_an_exception_inside_the_with_block_leaves_the_bag_unfinished_and_salvageable(tmp_path):
    bag_dir = tmp_path / "bags"
    with pytest.raises(RuntimeError, match="the recorder's own failure"):
        with BagWriter(bag_dir / "bag_0000", {IMAGE: "sensor_msgs/msg/Image"}) as bag:
            for i in range(5):
                bag.write(IMAGE, (i + 1) * 100_000_000, image(i))
            raise RuntimeError("the recorder's own failure")
    assert finished_bags(bag_dir) == [], "a bag left by an exception was published as finished"
    assert unfinished_bags(bag_dir) == [bag_dir / "in_progress" / "bag_0000"]
    report = salvage(unfinished_bags(bag_dir)[0])   # what was written before the exception is kept
    assert [raw for _, _, raw in read(report.bag)] == [image(i) for i in range(5)]


def test_a_salvage_that_fails_midway_publishes_nothing_keeps_the_source_and_a_retry_recovers_it(tmp_path, monkeypatch):
    bag_dir = tmp_path / "bags"
    pid = os.fork()
    if pid == 0:   # a recorder killed mid-bag after flushing 20 messages
        try:
            writer = BagWriter(bag_dir / "bag_0002", {IMAGE: "sensor_msgs/msg/Image"}).open()
            for i in range(20):
                writer.write(IMAGE, (i + 1) * 100_000_000, image(i))
            writer.flush()
        finally:
            os.kill(os.getpid(), signal.SIGKILL)
    os.waitpid(pid, 0)
    (partial,) = unfinished_bags(bag_dir)
    write, written = BagWriter.write, []

    def disk_full_after_8(self, topic, stamp, raw):
        if len(written) == 8:
            raise BagError(f"bag {self.partial}: cannot write {topic}: [Errno 28] No space left on device")
        written.append(stamp)
        write(self, topic, stamp, raw)

    monkeypatch.setattr(BagWriter, "write", disk_full_after_8)
    with pytest.raises(BagError, match="No space left"):
        salvage(partial)
    assert finished_bags(bag_dir) == [], "a salvage that failed midway published a half-written bag"
    assert unfinished_bags(bag_dir) == [partial], "the salvage's own staging copy is not a bag to salvage"
    monkeypatch.setattr(BagWriter, "write", write)
    report = salvage(partial)
    assert report.bag == bag_dir / "bag_0002" and [raw for _, _, raw in read(report.bag)] == [image(i) for i in range(20)]
    assert finished_bags(bag_dir) == [report.bag] and unfinished_bags(bag_dir) == []
    assert not (bag_dir / "in_progress").exists() or not any((bag_dir / "in_progress").iterdir())


def test_a_runs_bag_root_is_searched_into_its_actor_folders_and_a_path_without_bags_says_so(tmp_path, capsys):
    """`runs/NAME/bags` holds one folder per actor group: sugarl-bag, sugarl-export and the trainer's listing
    (`bags_under`) find the bags below it; a folder with none at any depth is named."""
    from factories import write_bags
    from sugarl_ros.core.bags import bags_under
    from sugarl_ros.tools import bag as bag_tool

    for group in ("actor_0", "actor_1"):
        write_bags(tmp_path / "run" / "bags" / group, episodes=2, steps=3)
    finished, unfinished = bags_under([tmp_path / "run" / "bags"])
    assert [(b.parent.name, b.name) for b in finished] == [("actor_0", "bag_0000"), ("actor_1", "bag_0000"),
                                                           ("actor_0", "bag_0001"), ("actor_1", "bag_0001")]
    assert unfinished == [] and bags_under([tmp_path / "run" / "bags" / "*"])[0] == finished, "as the trainer's glob"
    assert bag_tool.main(["check", str(tmp_path / "run" / "bags")]) == 0
    assert "4 of 4 bags would be trained on" in capsys.readouterr().out
    (tmp_path / "empty" / "actor_0").mkdir(parents=True)
    assert bag_tool.main(["check", str(tmp_path / "empty")]) == 1
    assert f"no finished bag in {tmp_path / 'empty'} or in any folder below" in capsys.readouterr().out

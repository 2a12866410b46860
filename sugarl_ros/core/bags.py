"""rosbag2 bags of one actor group's raw streams (pure: rosbags and mcap, no rclpy).

Layout of a recorder's bag directory (DESIGN.md "Bags"):

    <bag_dir>/bag_0000/            a finished bag: closed, metadata.yaml written (rosbag2's own marker)
    <bag_dir>/in_progress/bag_0001/  the bag being written; renamed into <bag_dir> when it is finished

A consumer (the trainer) therefore only ever sees finished bags: the rename is atomic. A bag left in
`in_progress/` by a killed recorder is salvaged by the next start (`salvage`): every message of the
chunks flushed to disk (about once a second) is copied into a finished bag, and what was lost is said.

`BagWriter` is a context manager like rosbags' `Writer`, with one error type, `BagError`, whose
messages name the path. Messages are written as the CDR bytes received (no deserialisation).
"""
from __future__ import annotations

import glob
import os
import shutil
import sqlite3
import struct
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sugarl_ros.core.durable import fsync_dir

# DESIGN.md "Bags": the raw streams of one actor group (topic relative to the group's namespace)
TOPICS = {
    "camera/image_raw": "sensor_msgs/msg/Image",
    "camera/depth": "sensor_msgs/msg/Image",
    "camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "camera/pose": "geometry_msgs/msg/PoseStamped",
    "camera/cmd_vel": "geometry_msgs/msg/Twist",
    "motor/command": "sugarl_msgs/msg/MotorCommand",
    "sim/step_info": "sugarl_msgs/msg/StepInfo",
    "sim/description": "std_msgs/msg/String",   # what made the bag: the backend and its settings (JSON, see DESCRIPTION)
}
DESCRIPTION = "sim/description"   # unstamped; a recorder writes it into every bag it opens, at the bag's first stamp
OBSERVATION_TOPICS = ("camera/image_raw", "camera/depth", "camera/camera_info", "camera/pose", "sim/step_info")
UNSTAMPED = ("camera/cmd_vel",)          # Twist has no header: it is logged at the stamp it answers
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
COMPRESSIONS = ("none", "zstd")
IN_PROGRESS = "in_progress"
STAGING = ".salvage"                     # suffix of salvage's copy being written, beside its source
SALVAGED_KEY = "sugarl_ros.salvaged_from"
# rosbag2's conventions for the offered QoS of a recorded topic: reliable, keep_last, zero durations
ZERO = QosTime(0, 0)
RELIABLE_QOS = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, ZERO, ZERO,
                   QosLiveliness.AUTOMATIC, ZERO, False)


class BagError(Exception):
    """A bag that cannot be written, read or salvaged; the message names its path and the reason."""


def _msg_dirs() -> list[Path]:
    here = Path(__file__).resolve()
    return [here.parents[2] / "msg_defs" / "msg", Path(sys.prefix) / "share" / "sugarl_msgs" / "msg"]


@lru_cache(maxsize=1)
def typestore():
    """rosbags' Jazzy typestore with the sugarl_msgs messages registered from their .msg files."""
    store = get_typestore(Stores.ROS2_JAZZY)
    folder = next((d for d in _msg_dirs() if (d / "StepInfo.msg").exists()), None)
    if folder is None:
        raise BagError(f"sugarl_msgs message definitions not found in {[str(d) for d in _msg_dirs()]}")
    types = {}
    for path in sorted(folder.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"sugarl_msgs/msg/{path.stem}"))
    store.register(types)
    return store


def header_stamp(raw: bytes | memoryview) -> int:
    """header.stamp (ns) of a CDR-serialised stamped message, read without deserialising it: the
    header is the first field, after the 4-byte encapsulation (byte 1 says the endianness)."""
    if len(raw) < 12:
        raise ValueError(f"CDR message of {len(raw)} bytes is too short to hold a header")
    endian = "<" if raw[1] == 1 else ">"
    sec, nanosec = struct.unpack_from(f"{endian}iI", raw, 4)
    return sec * 1_000_000_000 + nanosec


class BagWriter:
    """Writes one bag at `path` (rosbag2, version 9) through `<parent>/in_progress/<name>`.

    with BagWriter(path, {"/actor_0/camera/image_raw": "sensor_msgs/msg/Image", ...}) as bag:
        bag.write("/actor_0/camera/image_raw", stamp_ns, cdr_bytes)
        bag.flush()       # what is written so far survives a SIGKILL
    On a clean exit the bag is closed, its metadata written, and it is renamed to `path`.
    """

    def __init__(self, path: str | os.PathLike, topics: dict[str, str], storage: str = "mcap",
                 compression: str = "none", staging: str | os.PathLike | None = None,
                 custom_data: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"bag {self.path}: storage must be one of {sorted(STORAGES)}, got {storage!r}")
        if compression not in COMPRESSIONS:
            raise BagError(f"bag {self.path}: compression must be one of {COMPRESSIONS}, got {compression!r}")
        if compression == "zstd" and storage != "mcap":
            raise BagError(f"bag {self.path}: zstd chunk compression needs mcap storage (sqlite3 has no chunks)")
        self.topics, self.storage, self.compression = dict(topics), storage, compression
        self.partial = Path(staging) if staging else self.path.parent / IN_PROGRESS / self.path.name
        self.custom_data = dict(custom_data or {})
        self.counts = {topic: 0 for topic in self.topics}
        self.flushed = 0                   # messages on disk as of the last flush that succeeded
        self._writer: Writer | None = None
        self._connections = {}

    def open(self) -> "BagWriter":
        if self.path.exists() or self.partial.exists():
            raise BagError(f"bag {self.path}: already exists (or its unfinished copy {self.partial})")
        self.partial.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._writer = Writer(self.partial, version=9, storage_plugin=STORAGES[self.storage])
            if self.compression == "zstd":
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            for key, value in self.custom_data.items():
                self._writer.set_custom_data(key, value)
            self._writer.open()
            for topic, msgtype in self.topics.items():
                self._connections[topic] = self._writer.add_connection(
                    topic, msgtype, typestore=typestore(), offered_qos_profiles=[RELIABLE_QOS])
        except (WriterError, OSError) as exc:
            raise BagError(f"bag {self.partial}: cannot open for writing: {exc}") from exc
        return self

    def write(self, topic: str, stamp_ns: int, raw: bytes | memoryview) -> None:
        if self._writer is None:
            raise BagError(f"bag {self.path}: not open")
        if topic not in self._connections:
            raise BagError(f"bag {self.path}: topic {topic!r} was not declared (declared: {sorted(self.topics)})")
        try:
            self._writer.write(self._connections[topic], stamp_ns, bytes(raw))
        except (WriterError, OSError) as exc:
            raise BagError(f"bag {self.partial}: cannot write {topic}: {exc}") from exc
        self.counts[topic] += 1

    def flush(self) -> None:
        """Put everything written so far on disk (an MCAP chunk is closed, sqlite3 commits)."""
        storage = getattr(self._writer, "storage", None)
        if storage is None:
            return
        try:
            if self.storage == "mcap":
                if storage.chunk.bio.tell():
                    storage.close_chunk()
                storage.bio.flush()
                os.fsync(storage.bio.fileno())
            else:
                storage.conn.commit()
        except (AttributeError, OSError, sqlite3.Error) as exc:
            raise BagError(f"bag {self.partial}: cannot flush: {exc}") from exc
        self.flushed = self.message_count

    def close(self) -> Path:
        """Close (metadata written), then rename the finished bag to its path."""
        if self._writer is None:
            return self.path
        try:
            self._writer.close()
        except (WriterError, OSError) as exc:
            raise BagError(f"bag {self.partial}: cannot close: {exc}") from exc
        finally:
            self._writer = None
        try:
            _fsync_tree(self.partial)
            os.replace(self.partial, self.path)
        except OSError as exc:
            raise BagError(f"bag {self.partial}: closed but cannot be moved to {self.path}: {exc}") from exc
        try:
            fsync_dir(self.path.parent)
        except OSError:   # in place; only the directory entry's durability is unknown
            pass
        return self.path

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def __enter__(self) -> "BagWriter":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:   # leave what was written in in_progress/ for salvage: recorded data is never deleted
            self.abandon()

    def abandon(self) -> None:
        """Stop writing without finishing: what can still be flushed is, the files are closed, and the bag
        stays unfinished in in_progress/ for `salvage` (after an error, e.g. a full or read-only disk); a
        bag of which no message reached the disk is removed (there is nothing in it to salvage)."""
        if self._writer is None:
            return
        try:
            self.flush()
        except BagError:
            pass
        storage, self._writer = getattr(self._writer, "storage", None), None
        handle = getattr(storage, "bio", None) or getattr(storage, "conn", None)
        try:
            if handle is not None:
                handle.close()
        except (OSError, sqlite3.Error):
            pass
        if self.flushed == 0:
            shutil.rmtree(self.partial, ignore_errors=True)


def _fsync_tree(path: Path) -> None:
    for f in path.iterdir():
        with open(f, "rb") as handle:
            os.fsync(handle.fileno())
    fsync_dir(path)


def finished_bags(bag_dir: str | os.PathLike) -> list[Path]:
    """The finished bags directly in `bag_dir`, by name (those in in_progress/ are not finished)."""
    root = Path(bag_dir)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name != IN_PROGRESS and (p / "metadata.yaml").exists())


def unfinished_bags(bag_dir: str | os.PathLike) -> list[Path]:
    """The bags in `bag_dir/in_progress/`: being written, or left by a killed recorder (a salvage's own
    staging copy, `<name>.salvage`, is not one: `salvage` of its source starts it again)."""
    root = Path(bag_dir) / IN_PROGRESS
    return sorted(p for p in root.iterdir() if p.is_dir() and p.suffix != STAGING) if root.is_dir() else []


def bags_under(paths, named: bool = False) -> tuple[list[Path], list[Path]]:
    """(finished, unfinished) bags under these paths at any depth (a run's `bags/` holds one folder per actor
    group), globs expanded, finished ones in the trainer's order (by name, then path). A path that is itself a
    bag is one; `named`: so is a path that is no directory (a bag a user named, to be reported), else such a
    path holds none yet (a bag_dir a recorder has not created)."""
    dirs = [Path(p) for d in paths for p in (sorted(glob.glob(str(d))) if glob.has_magic(str(d)) else [d])]
    finished, unfinished = [], []
    for d in dirs:
        if (d / "metadata.yaml").exists() or (named and not d.is_dir()):
            finished.append(d)
            continue
        for folder, subdirs, _ in os.walk(d):   # a bag (metadata.yaml) or an in_progress/ folder is not walked into
            here = Path(folder)
            finished += finished_bags(here)
            unfinished += unfinished_bags(here)
            subdirs[:] = sorted(s for s in subdirs if s != IN_PROGRESS and not (here / s / "metadata.yaml").exists())
    return sorted(set(finished), key=lambda b: (b.name, str(b))), sorted(set(unfinished))


def next_bag_index(bag_dir: str | os.PathLike, prefix: str = "bag_") -> int:
    """One past the highest index of any bag (finished or not) named `<prefix>NNNN` in `bag_dir`."""
    names = [p.name for p in finished_bags(bag_dir) + unfinished_bags(bag_dir)]
    indices = [int(n[len(prefix):]) for n in names if n.startswith(prefix) and n[len(prefix):].isdigit()]
    return max(indices, default=-1) + 1


@dataclass
class SalvageReport:
    """What `salvage` recovered from an unfinished bag."""

    source: Path
    bag: Path | None                       # the finished bag written, None when nothing was readable
    counts: dict[str, int] = field(default_factory=dict)    # messages recovered per topic
    first_stamp: int | None = None
    last_stamp: int | None = None
    error: str = ""                        # why reading stopped early (e.g. a truncated chunk)

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def describe(self) -> str:
        if self.bag is None:
            return f"unfinished bag {self.source}: nothing readable ({self.error or 'empty'}); kept as is"
        span = f"stamps {self.first_stamp}..{self.last_stamp} ns" if self.messages else "no messages"
        tail = f"; reading stopped at: {self.error}" if self.error else ""
        per_topic = ", ".join(f"{topic} {n}" for topic, n in sorted(self.counts.items()))
        return f"salvaged unfinished bag {self.source} into {self.bag}: {self.messages} messages ({per_topic}), {span}{tail}"


def _read_partial_mcap(path: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]], str]:
    """Channels {id: (topic, type)} and messages (channel id, log time, data) of every complete record
    of a possibly truncated MCAP file, and the error that stopped reading ('' at a clean end)."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages, error = {}, {}, [], ""
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
                elif isinstance(record, Message):
                    messages.append((record.channel_id, record.log_time, bytes(record.data)))
        except Exception as exc:   # a truncated or damaged record ends the readable part
            error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return channels, messages, error


def _read_partial_sqlite(path: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]], str]:
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            channels = {i: (name, kind) for i, name, kind in db.execute("SELECT id, name, type FROM topics")}
            messages = [(t, ts, bytes(d)) for t, ts, d in db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")]
        return channels, messages, ""
    except sqlite3.Error as exc:
        return {}, [], f"sqlite3: {exc}"


def salvage(partial: str | os.PathLike) -> SalvageReport:
    """Copy what is readable of an unfinished bag into a finished bag of the same name beside
    `in_progress/`, then remove the unfinished copy. Nothing readable: the copy is kept, untouched."""
    partial = Path(partial)
    files = sorted(partial.glob("*.mcap")) + sorted(partial.glob("*.db3"))
    if not files:
        return SalvageReport(partial, None, error="no .mcap or .db3 file")
    channels, messages, error = (_read_partial_mcap if files[0].suffix == ".mcap" else _read_partial_sqlite)(files[0])
    if not messages:
        return SalvageReport(partial, None, error=error or "no message was flushed")
    target = partial.parent.parent / partial.name
    topics = {topic: kind for topic, kind in channels.values()}
    store = typestore()
    unknown = sorted(k for k in topics.values() if k not in store.fielddefs)
    if unknown:
        return SalvageReport(partial, None, error=f"unknown message types {unknown}")
    report = SalvageReport(partial, target, error=error)
    staging = partial.parent / f"{partial.name}{STAGING}"
    if staging.exists():
        shutil.rmtree(staging)
    kind = "mcap" if files[0].suffix == ".mcap" else "sqlite3"
    # written beside the unfinished copy, then moved into place: a crash here leaves both readable
    with BagWriter(target, topics, kind, staging=staging, custom_data={SALVAGED_KEY: str(partial)}) as writer:
        for channel_id, stamp, data in messages:
            topic = channels[channel_id][0]
            writer.write(topic, stamp, data)
            report.counts[topic] = report.counts.get(topic, 0) + 1
            report.first_stamp = stamp if report.first_stamp is None else min(report.first_stamp, stamp)
            report.last_stamp = stamp if report.last_stamp is None else max(report.last_stamp, stamp)
    shutil.rmtree(partial)
    return report

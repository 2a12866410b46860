"""The recorder's rules (pure: no rclpy): which bag a message goes to, once, at which log time.

- Every stream of DESIGN.md "Bags" is written as the CDR bytes received, with the message's header stamp
  (sim time) as log time. The bridge's `sim/description` (the backend and its settings: what made the
  bag) has no header: the latest one is written into every bag when it opens, at its first set's stamp
  (or, arriving later, at the open bags' newest), so a salvaged bag keeps it too. A Twist has no header:
  it is logged at the stamp of the motor/command that follows it (the policy sends the Twist, then the
  command; the bridge applies that Twist in that step), or, when no command follows before the next
  observation (a person driving the camera), at the stamp of the observation it was received under. A
  Twist that arrives after the command of the newest observation belongs to the next one, even when it
  is taken before that observation's step_info.
- A stamped message is written once per (topic, stamp): the bridge repeats a pending observation
  set for late joiners, and a repeat is not a new step.
- Only whole observation sets are written: the pieces of a stamp wait until every observation stream
  recorded and its `sim/step_info` are there, and only then does the set count (its episode, the
  bag it goes to, the Twist rule above). A set that stays incomplete for `incomplete_timeout`
  seconds (a lost piece, or a foreign node's lone message) is dropped and counted, so a bag never
  holds a step the trainer would refuse, and no stray step info can open or rotate a bag.
- Bags rotate every `episodes_per_bag` episodes: a message goes to the bag of its stamp's episode,
  and a bag is finished once the next episode has begun and its last observation set is complete (or
  `close_grace` seconds later), so finished bags can be consumed while recording goes on.
- After `max_episodes` episodes have ended (0: never) everything is finished and `done` is set.
- A bag that cannot be written (a full or read-only disk: any `BagError` of opening, writing, flushing
  or finishing it) is abandoned unfinished in `in_progress/`, where the part flushed before the error
  stays readable for `salvage`; no finished bag is ever left half-written. Recording stops with the
  reason in `error`, and the messages that follow are counted in `not_recorded`, until an episode
  that begins later gets a bag that can be written (so a disk that has room again is used again, from
  a whole episode on). The rest of the graph keeps stepping: the sets go on being acknowledged (`acks`),
  since a paused graph would never begin the episode recording resumes from.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from sugarl_ros.core import params
from sugarl_ros.core.checks import StepOrder
from sugarl_ros.core.bags import (COMPRESSIONS, DESCRIPTION, IN_PROGRESS, OBSERVATION_TOPICS, STORAGES, TOPICS, UNSTAMPED, BagError,
                                  BagWriter, header_stamp, next_bag_index)


MAX_WAITING_SETS = 256   # incomplete sets held at most (a flood of stray pieces must not grow the memory)


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder node's parameters."""

    bag_dir: str = "bags/recording"    # bag_NNNN/ (finished) and in_progress/ go here
    storage: str = "mcap"              # mcap | sqlite3
    compression: str = "none"          # none | zstd (mcap chunk compression)
    episodes_per_bag: int = 10         # a new bag every this many episodes
    max_episodes: int = 0              # exit after this many episodes have ended (0: record until stopped)
    exclude: str = ""                  # comma-separated streams not to record (e.g. camera/depth)

    def __post_init__(self) -> None:
        if self.storage not in STORAGES:
            raise ValueError(f"parameter storage must be one of {sorted(STORAGES)}, got {self.storage!r}")
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"parameter compression must be one of {COMPRESSIONS}, got {self.compression!r}")
        if self.compression == "zstd" and self.storage != "mcap":
            raise ValueError("parameter compression zstd needs storage mcap (sqlite3 has no chunks)")
        if self.episodes_per_bag < 1 or self.max_episodes < 0:
            raise ValueError("parameters episodes_per_bag must be >= 1 and max_episodes >= 0")
        unknown = sorted(set(self.excluded) - set(TOPICS))
        if unknown:
            raise ValueError(f"parameter exclude names unknown streams {unknown} (streams: {sorted(TOPICS)})")
        if "sim/step_info" in self.excluded:
            raise ValueError("parameter exclude cannot drop sim/step_info: the bags are aligned by it")

    @property
    def excluded(self) -> list[str]:
        return [t.strip() for t in self.exclude.split(",") if t.strip()]

    @property
    def topic_list(self) -> tuple[str, ...]:
        return tuple(t for t in TOPICS if t not in self.excluded)


def params_yaml() -> str:
    return params.ros_params_yaml(RecorderConfig, "recorder", "python -m sugarl_ros.core.recording > config/recorder.yaml")


@dataclass
class RecorderCounters:
    written: int = 0
    repeats: int = 0                # republished messages not written again
    bags_finished: int = 0
    episodes_ended: int = 0
    waiting: int = 0                # messages waiting for the rest of their stamp's set
    incomplete: int = 0             # sets dropped because they stayed incomplete
    not_recorded: int = 0           # pieces of an episode past max_episodes, of a bag already finished or abandoned
    write_errors: int = 0           # bags abandoned because they could not be written
    by_topic: dict[str, int] = field(default_factory=dict)


class _OpenBag:
    def __init__(self, writer: BagWriter, first_episode: int) -> None:
        self.writer, self.first_episode = writer, first_episode
        self.last_stamp: int | None = None
        self.last_complete = True
        self.due_since: float | None = None    # the next episode began at this wall time
        self.described = False                 # the bridge's description is in it


class EpisodeRecorder:
    """Routes raw messages of one actor group into rotating bags under `bag_dir`.

    `names` maps each DESIGN.md topic (relative, e.g. "camera/image_raw") to the name written in
    the bag (the resolved one, e.g. "/actor_0/camera/image_raw"). Call `on_message` for every
    message (with the decoded step info for sim/step_info), `tick(now)` about once a second (it also
    flushes), and `close()` at the end. `acks` lists the stamps of the sets taken (and of sets the bridge
    republished after they were taken), for the node to acknowledge.
    """

    def __init__(self, bag_dir: str | os.PathLike, names: dict[str, str], episodes_per_bag: int = 10,
                 max_episodes: int = 0, storage: str = "mcap", compression: str = "none",
                 close_grace: float = 2.0, topics: tuple[str, ...] = tuple(TOPICS), incomplete_timeout: float = 10.0) -> None:
        if episodes_per_bag < 1:
            raise ValueError(f"episodes_per_bag must be >= 1, got {episodes_per_bag}")
        if max_episodes < 0:
            raise ValueError(f"max_episodes must be >= 0, got {max_episodes}")
        unknown = sorted(set(topics) - set(TOPICS))
        if unknown:
            raise ValueError(f"topics {unknown} are not streams of DESIGN.md (known: {sorted(TOPICS)})")
        self.bag_dir, self.topics = Path(bag_dir), tuple(topics)
        self.names = {t: names[t] for t in self.topics}
        self.episodes_per_bag, self.max_episodes = episodes_per_bag, max_episodes
        self.storage, self.compression, self.close_grace = storage, compression, close_grace
        self.incomplete_timeout = incomplete_timeout
        self.observation_topics = tuple(t for t in OBSERVATION_TOPICS if t in self.topics)
        self.counters = RecorderCounters()
        self.bags: list[_OpenBag] = []                    # open bags, oldest first
        self.episode_of: dict[int, int] = {}              # stamp -> episode, from sim/step_info
        self.written: dict[int, set[str]] = {}            # stamp -> topics written
        self.waiting: dict[int, list[tuple[str, bytes]]] = {}   # stamp -> pieces of a set not complete yet
        self.waiting_since: dict[int, float] = {}
        self.waiting_info: dict[int, tuple[int, int, bool]] = {}   # stamp -> its step info, until the set is complete
        self.order = StepOrder()                          # the newest step recorded (checks.StepOrder)
        self.acks: list[int] = []                         # stamps of sets taken since the caller last looked
        self.newest_stamp: int | None = None              # newest observation stamp
        self.description: bytes | None = None             # the bridge's latest sim/description (what made the bags)
        self.newest_over = False                          # it ends its episode: no policy answers it
        self.twist: bytes | None = None                   # a Twist waiting for the command it goes with
        self.done = False
        self.final_episode: int | None = None             # the last episode recorded (max_episodes reached)
        self.finished: list[Path] = []
        self.error = ""                                   # why recording stopped ('' while recording)
        self.resumed = ""                                 # where it resumed after an error
        self.abandoned_through: int | None = None         # episodes up to this one get no new bag

    # --- input ---------------------------------------------------------------------------------
    def on_message(self, topic: str, raw: bytes, now: float, step_info: tuple[int, int, bool] | None = None) -> None:
        """One received message; step_info = (episode_id, step, episode over) for sim/step_info."""
        if self.done or topic not in self.names:
            return
        if topic == DESCRIPTION:
            self.description = raw
            for bag in self.bags:   # bags opened before it came
                self._describe(bag, bag.last_stamp)
            return
        if topic in UNSTAMPED:
            self._flush_twist()               # an earlier Twist that no command followed
            self.twist = raw
            return
        stamp = header_stamp(raw)
        if topic == "motor/command" and self.twist is not None:
            twist, self.twist = self.twist, None
            self._accept("camera/cmd_vel", stamp, twist, now)
        if topic == "sim/step_info":
            if stamp in self.episode_of:
                self.acks.append(stamp)       # a republished set: said again (its first word may be lost)
            else:
                self.waiting_info.setdefault(stamp, step_info)
        self._accept(topic, stamp, raw, now)
        self._finish_due(now)

    def _release(self, stamp: int, now: float) -> None:
        """A complete set: it joins its episode (and bag), then its pieces are written."""
        episode, step, over = self.waiting_info.pop(stamp)
        # a pending Twist answers this observation if the newest one was answered already, or ended
        # its episode (no policy answers that); else no command took it: it stays where it came
        if not self._answered(self.newest_stamp) and not self.newest_over:
            self._flush_twist()
        self.episode_of[stamp] = episode
        self.acks.append(stamp)
        self.order.taken(episode, step, stamp)
        if self.newest_stamp is None or stamp >= self.newest_stamp:
            self.newest_stamp, self.newest_over = stamp, over
        self._route_episode(episode, now, stamp)
        if over:
            self.counters.episodes_ended += 1
            if self.max_episodes and self.counters.episodes_ended >= self.max_episodes and self.final_episode is None:
                self.final_episode = episode
        self.waiting_since.pop(stamp, None)
        for topic, raw in self.waiting.pop(stamp, []):
            self._write(topic, stamp, raw)

    def _answered(self, stamp: int | None) -> bool:
        """A motor command for this observation was written: a Twist still pending then answers a later one
        (the policy's Twist for the next step, taken before that step's step_info: two writers, no order)."""
        return stamp is not None and "motor/command" in self.written.get(stamp, ())

    def _flush_twist(self) -> None:
        if self.twist is not None and self.newest_stamp is not None:
            twist, self.twist = self.twist, None
            if self.newest_stamp in self.episode_of:   # the newest set is always recorded (unless long gone)
                self._write("camera/cmd_vel", self.newest_stamp, twist)

    def _accept(self, topic: str, stamp: int, raw: bytes, now: float) -> None:
        if stamp in self.episode_of:      # its set is complete (and recorded)
            self._write(topic, stamp, raw)
            return
        self.waiting.setdefault(stamp, []).append((topic, raw))
        self.waiting_since.setdefault(stamp, now)
        if stamp in self.waiting_info and set(self.observation_topics) <= {t for t, _ in self.waiting[stamp]}:
            self._release(stamp, now)
        self.counters.waiting = sum(len(v) for v in self.waiting.values())

    def tick(self, now: float) -> None:
        """Drop the sets that stayed incomplete, flush the open bags and finish those that are due."""
        for stamp, since in list(self.waiting_since.items()):
            if now - since > self.incomplete_timeout or len(self.waiting_since) > MAX_WAITING_SETS:
                self._drop_waiting(stamp)
        for bag in list(self.bags):
            self._guarded(bag.writer.flush)
        self._finish_due(now)

    def _drop_waiting(self, stamp: int) -> None:
        self.waiting.pop(stamp, None)
        self.waiting_info.pop(stamp, None)
        self.waiting_since.pop(stamp, None)
        self.counters.incomplete += 1
        self.counters.waiting = sum(len(v) for v in self.waiting.values())

    # --- bags ----------------------------------------------------------------------------------
    def _describe(self, bag: _OpenBag, stamp: int | None) -> None:
        """Write the bridge's description (the latest) into a bag that has none, at `stamp` (its first set's)."""
        if self.description is None or bag.described or stamp is None:
            return
        if self._guarded(bag.writer.write, self.names[DESCRIPTION], stamp, self.description):
            bag.described = True
            self.counters.by_topic[DESCRIPTION] = self.counters.by_topic.get(DESCRIPTION, 0) + 1

    def _route_episode(self, episode: int, now: float, stamp: int) -> None:
        current = self.bags[-1] if self.bags else None
        if current is not None and episode < current.first_episode + self.episodes_per_bag:
            return
        if current is not None and current.due_since is None:
            current.due_since = now
        if self.max_episodes and self.counters.episodes_ended >= self.max_episodes:
            return                            # no new bag after the last episode
        if self.abandoned_through is not None and episode <= self.abandoned_through:
            return                            # the rest of an episode whose bag was abandoned: not recorded
        try:
            path = self.bag_dir / f"bag_{next_bag_index(self.bag_dir):04d}"
            writer = BagWriter(path, {self.names[t]: TOPICS[t] for t in self.topics}, self.storage, self.compression).open()
        except (BagError, OSError) as exc:
            self._abandon(exc if isinstance(exc, BagError) else BagError(f"bag dir {self.bag_dir}: {exc}"), episode)
            return
        if self.error:
            self.resumed = f"recording again from episode {episode} into {path} (it had stopped: {self.error})"
            self.error = ""
        self.bags.append(_OpenBag(writer, episode))
        if DESCRIPTION in self.names:
            self._describe(self.bags[-1], stamp)

    def _bag_for(self, episode: int) -> _OpenBag | None:
        """The open bag of an episode; None for an episode past the last one recorded (max_episodes) or
        one whose bag is already finished (a piece that came too late: counted, not misfiled)."""
        if self.final_episode is not None and episode > self.final_episode:
            return None
        for bag in reversed(self.bags):
            if bag.first_episode <= episode < bag.first_episode + self.episodes_per_bag:
                return bag
        return None

    def _write(self, topic: str, stamp: int, raw: bytes) -> None:
        seen = self.written.setdefault(stamp, set())
        if topic in seen and topic not in UNSTAMPED:
            self.counters.repeats += 1
            return
        bag = self._bag_for(self.episode_of[stamp])
        if bag is None:
            self.counters.not_recorded += 1
            return
        seen.add(topic)
        if not self._guarded(bag.writer.write, self.names[topic], stamp, raw):
            self.counters.not_recorded += 1
            return
        self.counters.written += 1
        self.counters.by_topic[topic] = self.counters.by_topic.get(topic, 0) + 1
        if bag.last_stamp is None or stamp >= bag.last_stamp:
            bag.last_stamp = stamp
        if len(self.written) > 256:           # keep the repeat filter small
            for old in sorted(self.written)[:-128]:
                del self.written[old]
                self.episode_of.pop(old, None)

    @property
    def ready(self) -> bool:
        """A complete observation set has been written."""
        return any(self._complete(stamp) for stamp in self.written)

    def _complete(self, stamp: int | None) -> bool:
        return stamp is None or all(t in self.written.get(stamp, ()) for t in self.observation_topics)

    def _finish_due(self, now: float) -> None:
        for bag in list(self.bags):
            if bag.due_since is None:
                continue
            if self._complete(bag.last_stamp) or now - bag.due_since > self.close_grace:
                self._finish(bag)
        if self.max_episodes and self.counters.episodes_ended >= self.max_episodes and not self.done:
            last = self.bags[-1] if self.bags else None
            if last is None or self._complete(last.last_stamp):
                self.close()   # what waits belongs to the next episode: not recorded

    def _finish(self, bag: _OpenBag) -> None:
        if self._guarded(bag.writer.close):
            self.bags.remove(bag)
            self.finished.append(bag.writer.path)
            self.counters.bags_finished += 1

    def _guarded(self, call, *args) -> bool:
        """Run a bag operation; False (everything open abandoned, see the module docstring) on a BagError."""
        try:
            call(*args)
            return True
        except BagError as exc:
            self._abandon(exc, max(self.episode_of.values(), default=-1))
            return False

    def _abandon(self, exc: BagError, episode: int) -> None:
        for bag in self.bags:
            bag.writer.abandon()
        self.bags.clear()
        self.counters.write_errors += 1
        self.abandoned_through = episode if self.abandoned_through is None else max(self.abandoned_through, episode)
        self.error = f"{exc}; what was flushed before stays unfinished in {self.bag_dir / IN_PROGRESS}, salvaged " \
                     "by the recorder's next start"

    def close(self) -> list[Path]:
        """Finish every open bag (sets still incomplete are dropped: a bag holds whole steps only)."""
        self._flush_twist()
        for stamp in list(self.waiting):
            self._drop_waiting(stamp)
        for bag in list(self.bags):
            self._finish(bag)
        self.done = True
        return self.finished


if __name__ == "__main__":
    from sugarl_ros.core import recording   # the importable module (not __main__), so the header names it

    print(recording.params_yaml(), end="")

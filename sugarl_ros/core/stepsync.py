"""Matching the messages of one observation set by stamp (pure: no ROS).

The bridge publishes each observation set as several messages with one stamp (image, depth, camera
info, pose, step info) and repeats a pending set for late joiners. A consumer must combine the pieces
of one stamp, use each stamp once, and never wait forever for a piece that will not come.
`StampMatcher` does exactly that; the pvm node (the bridge's five topics) and the policy node (its
PVM observation and step info) both use it.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

NEW, REPEAT, DROPPED = "new", "repeat", "dropped"


@dataclass
class MatchCounters:
    """What the matcher saw that was not a fresh complete set."""

    repeats: int = 0        # pieces of a stamp that was already complete (republished sets)
    late: int = 0           # pieces older than the newest complete set (out of order), dropped
    incomplete: int = 0     # stamps whose set stayed incomplete for `timeout` seconds, or was overtaken, dropped
    overtaken: int = 0      # of those: sets without `last_topic` dropped when a newer set was complete
    incomplete_missing: dict[str, int] = field(default_factory=dict)   # which piece each dropped set lacked


class StampMatcher:
    """Collects pieces (topic, stamp) until every topic of a stamp is there, and releases complete sets
    in stamp order.

    `add` returns a list of events: (NEW, stamp, pieces) once per completed stamp, oldest first (a
    complete set waits while an older one is still pending, so an episode's last observation is never
    overtaken by the next episode's first), and (REPEAT, stamp, None) when `last_topic` of an already
    released stamp arrives again (the bridge republished its pending set). A piece older than the newest
    released stamp that is not pending is late and dropped. `expire(now)` drops the sets that stayed
    incomplete for `timeout` seconds and releases what waited behind them, so a lost piece is reported
    (counted by the missing topic) and never blocks the next step.

    An older set that still lacks `last_topic` when a newer set is complete is dropped at once, as
    (DROPPED, stamp, missing topics): `last_topic` comes last in every set, on one topic, in order, so
    that set's will never come (a piece lost, or a foreign node's stray message). Only a set that has
    its `last_topic` and waits for another piece holds the newer ones back, up to `timeout`.
    """

    def __init__(self, topics: tuple[str, ...], timeout: float = 2.0, last_topic: str | None = None,
                 remember: int = 64) -> None:
        if not topics:
            raise ValueError("StampMatcher needs at least one topic")
        self.topics, self.timeout = tuple(topics), timeout
        self.last_topic = last_topic or self.topics[-1]   # the piece published last: it signals a repeat
        self.pending: dict[int, tuple[float, dict[str, Any]]] = {}
        self.released: OrderedDict[int, None] = OrderedDict()   # recently released stamps
        self.remember = remember
        self.newest: int | None = None     # newest released stamp
        self.counters = MatchCounters()

    def add(self, topic: str, stamp: int, value: Any, now: float) -> list[tuple[str, int, Any]]:
        if topic not in self.topics:
            raise ValueError(f"unknown topic {topic!r}; this matcher joins {self.topics}")
        if stamp in self.released:
            self.counters.repeats += 1
            return [(REPEAT, stamp, None)] if topic == self.last_topic else []
        if stamp not in self.pending and self.newest is not None and stamp < self.newest:
            self.counters.late += 1
            return []
        self.pending.setdefault(stamp, (now, {}))[1][topic] = value
        return self._release()

    def expire(self, now: float) -> tuple[list[tuple[int, list[str]]], list[tuple[str, int, Any]]]:
        """Drop the sets incomplete for longer than the timeout; returns them as (stamp, missing topics)
        and the events of the complete sets that waited behind them."""
        dropped = []
        for stamp in sorted(self.pending):
            first_seen, pieces = self.pending[stamp]
            if now - first_seen > self.timeout and len(pieces) < len(self.topics):
                del self.pending[stamp]
                missing = [t for t in self.topics if t not in pieces]
                self._count_incomplete(missing)
                dropped.append((stamp, missing))
        return dropped, self._release()

    def _count_incomplete(self, missing: list[str]) -> None:
        self.counters.incomplete += 1
        for t in missing:
            self.counters.incomplete_missing[t] = self.counters.incomplete_missing.get(t, 0) + 1

    def _release(self) -> list[tuple[str, int, Any]]:
        events = []
        complete = [stamp for stamp, (_, pieces) in self.pending.items() if len(pieces) == len(self.topics)]
        newest_complete = max(complete, default=None)
        for stamp in sorted(self.pending):
            pieces = self.pending[stamp][1]
            if len(pieces) < len(self.topics):
                if newest_complete is not None and stamp < newest_complete and self.last_topic not in pieces:
                    del self.pending[stamp]
                    missing = [t for t in self.topics if t not in pieces]
                    self._count_incomplete(missing)
                    self.counters.overtaken += 1
                    events.append((DROPPED, stamp, missing))
                    continue
                break                      # an older set is still pending: later ones wait for it
            del self.pending[stamp]
            self.newest = stamp
            self.released[stamp] = None
            while len(self.released) > self.remember:
                self.released.popitem(last=False)
            events.append((NEW, stamp, pieces))
        return events

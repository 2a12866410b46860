"""StampMatcher: one event per complete observation set, in stamp order, repeats and losses handled."""
from sugarl_ros.core.stepsync import NEW, REPEAT, StampMatcher

TOPICS = ("image", "pose", "info")


def feed(m, pieces, now=0.0):
    events = []
    for topic, stamp in pieces:
        events += m.add(topic, stamp, f"{topic}@{stamp}", now)
    return [(kind, stamp) for kind, stamp, _ in events]


def test_a_set_is_released_once_when_complete_and_a_republished_one_is_a_repeat():
    m = StampMatcher(TOPICS, last_topic="info")
    assert feed(m, [("image", 1), ("pose", 1)]) == []
    events = m.add("info", 1, "i1", 0.0)
    assert events == [(NEW, 1, {"image": "image@1", "pose": "pose@1", "info": "i1"})]
    assert feed(m, [("image", 1), ("pose", 1)]) == [] and feed(m, [("info", 1)]) == [(REPEAT, 1)]
    assert m.counters.repeats == 3


def test_sets_are_released_in_stamp_order_and_a_late_piece_is_dropped():
    m = StampMatcher(TOPICS)
    assert feed(m, [("info", 1), ("image", 2), ("pose", 2), ("info", 2)]) == []   # 2 waits for 1 (it has its info)
    assert feed(m, [("pose", 1), ("image", 1)]) == [(NEW, 1), (NEW, 2)]
    m2 = StampMatcher(TOPICS)
    feed(m2, [(t, 5) for t in TOPICS])
    assert feed(m2, [("image", 3)]) == [] and m2.counters.late == 1 and 3 not in m2.pending


def test_an_incomplete_set_expires_named_by_its_missing_piece_and_releases_what_waited():
    m = StampMatcher(TOPICS, timeout=2.0)
    feed(m, [("image", 1), ("info", 1)], now=0.0)
    feed(m, [(t, 2) for t in TOPICS], now=1.0)
    assert m.expire(1.5) == ([], [])
    dropped, events = m.expire(2.5)
    assert dropped == [(1, ["pose"])] and [(k, s) for k, s, _ in events] == [(NEW, 2)]
    assert m.counters.incomplete == 1 and m.counters.incomplete_missing == {"pose": 1}


def test_an_older_set_without_its_last_piece_is_dropped_at_once_when_a_newer_one_is_complete():
    """A stray piece (a foreign node's, or one whose set lost its step info) must not hold the next
    real step back for the whole timeout; a set that has its last piece still does."""
    m = StampMatcher(TOPICS, timeout=2.0, last_topic="info")
    feed(m, [("image", 1), ("pose", 3), ("image", 5), ("info", 5)])
    assert feed(m, [("image", 6), ("pose", 6), ("info", 6)]) == [("dropped", 1), ("dropped", 3)]
    assert m.counters.incomplete == m.counters.overtaken == 2 and 5 in m.pending   # 5 has its info: 6 waits for it
    assert feed(m, [("pose", 5)]) == [(NEW, 5), (NEW, 6)]

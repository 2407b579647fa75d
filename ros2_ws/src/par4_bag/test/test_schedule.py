"""Replay timing (pause, rate) and topic selection, with a fake clock."""

import pytest

from par4_bag.schedule import JitterStats, ReplayClock, SelectionError, parse_remaps, qos_settings, select_topics

TOPICS = ["/camera/image_raw", "/joint_states", "/leg_edges", "/servo/status"]


class FakeTime:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_due_times_follow_the_rate_and_skip_pauses():
    now = FakeTime()
    clock = ReplayClock(bag_0=5_000_000_000, rate=2.0, now=now)
    # 1 s of bag time at rate 2 is due 0.5 s after the start
    assert clock.due(6_000_000_000) == pytest.approx(100.5)
    now.t = 100.2
    assert clock.toggle_pause() and clock.paused
    now.t = 103.2  # paused 3 s: every later message is due 3 s later, bag time frozen
    assert clock.bag_time() == 5_400_000_000
    assert not clock.toggle_pause()
    assert clock.due(6_000_000_000) == pytest.approx(103.5)
    assert clock.bag_time() == 5_400_000_000
    clock.restart()
    assert clock.due(5_000_000_000) == pytest.approx(103.2)
    with pytest.raises(ValueError):
        ReplayClock(bag_0=0, rate=0.0)


def test_topic_selection_list_and_regexes():
    assert select_topics(TOPICS) == TOPICS
    assert select_topics(TOPICS, include="^/servo/|edges") == ["/leg_edges", "/servo/status"]
    assert select_topics(TOPICS, exclude="image") == TOPICS[1:]
    assert select_topics(TOPICS, topics=["joint_states", "/leg_edges"], exclude="leg") == ["/joint_states"]
    with pytest.raises(SelectionError, match="not in the bag: /nope"):
        select_topics(TOPICS, topics=["/nope"])
    with pytest.raises(SelectionError, match="regex"):
        select_topics(TOPICS, include="(")


def test_remaps():
    assert parse_remaps(["/a:=/b", "c:=d"]) == {"/a": "/b", "/c": "/d"}
    with pytest.raises(SelectionError):
        parse_remaps(["/a=/b"])


def test_replay_qos_from_recorded_offers():
    v9 = "- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: transient_local\n"
    assert qos_settings(v9) == {"reliability": "best_effort", "durability": "transient_local"}
    v8 = "- history: 1\n  depth: 5\n  reliability: 1\n  durability: 2\n"
    assert qos_settings(v8) == {"reliability": "reliable", "durability": "volatile"}
    mixed = v9 + "- history: keep_last\n  depth: 5\n  reliability: reliable\n  durability: volatile\n"
    assert qos_settings(mixed) == {"reliability": "reliable", "durability": "volatile"}
    assert qos_settings("") == {"reliability": "reliable", "durability": "volatile"}
    assert qos_settings(": not yaml [") == {"reliability": "reliable", "durability": "volatile"}


def test_jitter_summary():
    j = JitterStats()
    assert j.summary() == {"count": 0}
    for v in [0.001] * 99 + [-0.010]:
        j.add(v)
    s = j.summary()
    assert s["count"] == 100 and s["max_ms"] == pytest.approx(10.0) and s["p50_ms"] == pytest.approx(1.0)

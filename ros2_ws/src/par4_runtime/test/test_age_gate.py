"""AgeGate: the bound in camera periods counts from the freshest frames' age, the one in seconds as it is."""

from __future__ import annotations

import pytest

from par4_runtime.age_gate import AgeGate

PERIOD = 0.002  # 500 Hz


def test_a_camera_period_shorter_than_the_transport_still_passes_the_fresh_frames():
    # frames arriving 3 ms after their stamp at 500 Hz: 2 periods from the stamp (4 ms) would skip
    # nearly all of them once any jitter adds up; counted from the freshest frames' age, none is skipped
    gate = AgeGate(max_age=0.03, max_periods=2.0)
    ages = [0.003 + 0.0015 * (k % 3) for k in range(200)]  # 3.0 to 6.0 ms
    assert not any(gate.too_old(a, PERIOD) for a in ages)
    assert gate.floor == pytest.approx(0.003)
    assert gate.limit == pytest.approx(0.003 + 2 * PERIOD)


def test_a_backlog_beyond_the_bound_is_skipped_and_the_fresh_frames_after_it_are_not():
    gate = AgeGate(max_age=0.03, max_periods=2.0)
    for _ in range(20):
        assert not gate.too_old(0.003, PERIOD)
    # a host stall: frames 10-20 ms old in the queue, more than 2 periods beyond 3 ms
    assert [gate.too_old(a, PERIOD) for a in (0.020, 0.015, 0.0075, 0.0069)] == [True, True, True, False]
    assert not gate.too_old(0.003, PERIOD)


def test_the_bound_in_seconds_applies_when_it_is_the_smaller():
    gate = AgeGate(max_age=0.005, max_periods=2.0)
    for _ in range(10):
        gate.too_old(0.001, 0.01)  # 100 Hz: 1 ms + 2 periods = 21 ms > 5 ms
    assert gate.too_old(0.0051, 0.01)
    assert gate.limit == pytest.approx(0.005)
    assert not gate.too_old(0.0049, 0.01)


def test_no_period_known_or_no_bound():
    gate = AgeGate(max_age=0.0, max_periods=2.0)
    assert not gate.too_old(10.0, 0.0)  # period unknown: the bound in periods does not apply
    assert not AgeGate().too_old(10.0, PERIOD)  # both off
    only_periods = AgeGate(max_age=0.0, max_periods=2.0)
    assert not only_periods.too_old(0.001, PERIOD)
    assert only_periods.too_old(1.0, PERIOD)


def test_the_floor_forgets_frames_beyond_its_span():
    gate = AgeGate(max_periods=2.0, span=4)
    gate.too_old(0.001, PERIOD)
    for _ in range(4):
        gate.too_old(0.010, PERIOD)  # persistently late: the floor rises with them
    assert gate.floor == pytest.approx(0.010)
    assert not gate.too_old(0.012, PERIOD)

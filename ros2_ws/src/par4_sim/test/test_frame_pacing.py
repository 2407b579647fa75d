"""FramePacer: every frame while frames fit the camera period, one in k on the grid when they do not."""

from __future__ import annotations

import math

import pytest

from par4_sim.frame_pacing import FramePacer


def test_frames_that_fit_the_period_are_all_rendered():
    pacer = FramePacer(period=0.004)  # 250 Hz: 3.2 ms of budget
    assert pacer.every == 1 and all(pacer.keep(k) for k in range(10))  # nothing measured yet
    for _ in range(100):
        pacer.record(0.0025)
    assert pacer.every == 1 and all(pacer.keep(k) for k in range(10))


@pytest.mark.parametrize(("cost", "every"), [(0.0019, 2), (0.0029, 2), (0.0033, 3), (0.0070, 5)])
def test_frames_costing_more_than_the_budget_are_rendered_one_in_k_on_the_grid(cost, every):
    pacer = FramePacer(period=0.002)  # 500 Hz: 1.6 ms of budget
    for _ in range(200):
        pacer.record(cost)
    assert pacer.every == every == math.ceil(cost / 0.0016)
    kept = [k for k in range(20) if pacer.keep(k)]
    assert kept == list(range(0, 20, every))  # frames on the camera's grid, stamps unchanged


def test_the_average_follows_the_cost_and_ignores_bad_measurements():
    pacer = FramePacer(period=0.002, smoothing=0.5)
    pacer.record(0.001)
    pacer.record(0.003)
    assert pacer.cost == pytest.approx(0.002)
    for bad in (math.nan, math.inf, -1.0):
        pacer.record(bad)
    assert pacer.cost == pytest.approx(0.002)
    for _ in range(40):
        pacer.record(0.0005)  # the load went away: every frame again
    assert pacer.every == 1


@pytest.mark.parametrize("kw", [{"period": 0.0}, {"period": 0.01, "budget": 0.0}, {"period": 0.01, "smoothing": 2.0}])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError, match="FramePacer"):
        FramePacer(**kw)

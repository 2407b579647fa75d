"""par4 doctor: the stage timings and the rate budget."""

from __future__ import annotations

import json
import math
import subprocess

import pytest

from par4_bringup.cli import main
from par4_bringup.doctor import (
    MACHINE_SHARE,
    PROCESS_SHARE,
    RUN_FACTOR,
    STAGES,
    VIEW_STAGE,
    StageCost,
    assess,
    machine_info,
    measure_stage_costs,
    process_costs,
    run_costs,
    source_commit,
)


def costs(**mean_ms: float) -> dict[str, StageCost]:
    return {s: StageCost(s, mean_ms.get(s, 0.1), mean_ms.get(s, 0.1), mean_ms.get(s, 0.1), 10) for s in STAGES}


def test_the_machine_budget_limits_a_loop_of_small_stages():
    c = costs(render=1.0, track=1.0, control=0.5, record=0.5)  # simulate, publish: 0.1 each
    a = assess(c, 250.0, cores=2)
    f = RUN_FACTOR
    run = 1.2 * f["sim"] + 1.0 * f["vision"] + 0.5 * f["servo"] + 0.5 * f["recorder"]
    assert sum(run_costs(c).values()) == pytest.approx(run)
    assert a.highest_rate == pytest.approx(MACHINE_SHARE * 2 * 1000.0 / run)
    assert a.fits == (250.0 <= a.highest_rate)
    assert "2 cores" in a.limit


def test_a_process_is_budgeted_on_all_its_pieces():
    """The sim's simulate, render and publish are one process: their sum limits it."""
    highest = PROCESS_SHARE * 1000.0 / (9.0 * RUN_FACTOR["sim"])
    a = assess(costs(simulate=3.0, render=3.0, publish=3.0), 0.9 * highest, cores=64)
    assert process_costs(costs(simulate=3.0, render=3.0, publish=3.0))["sim"] == pytest.approx(9.0)
    assert a.highest_rate == pytest.approx(highest)
    assert a.fits and "the sim:" in a.limit
    assert not assess(costs(simulate=3.0, render=3.0, publish=3.0), 1.1 * highest, cores=64).fits


def test_one_slow_stage_limits_the_rate_by_its_process():
    a = assess(costs(track=10.0), 100.0, cores=64)
    assert a.highest_rate == pytest.approx(PROCESS_SHARE * 1000.0 / (10.0 * RUN_FACTOR["vision"]))
    assert not a.fits and "the vision" in a.limit
    assert "does NOT fit" in a.text()


# Per-frame CPU [ms] of the pieces (benchmarks/frame_cost.py, par4 doctor) on the 2-core AMD EPYC (2.0 GHz)
# where the realtime loop was run end to end (the calibration, par4_bringup.doctor's docstring), on a
# quiet machine: there 100 Hz held every frame, 150-250 Hz had the vision skip frames.
MEASURED = {"simulate": 0.30, "render": 0.62, "publish": 0.14, "track": 1.11, "control": 0.67, "record": 0.67}


def test_the_verdict_matches_the_runs_the_shares_come_from():
    assert assess(costs(**MEASURED), 100.0, cores=2).fits
    assert not assess(costs(**MEASURED), 150.0, cores=2).fits
    assert not assess(costs(**MEASURED), 250.0, cores=2).fits
    assert not assess(costs(**MEASURED), 100.0, cores=1).fits  # one core would not do


def test_a_bad_rate_is_refused():
    for bad in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="camera rate"):
            assess(costs(), bad)


def test_stage_costs_are_measured_on_the_loop():
    c = measure_stage_costs(frames=20)
    assert set(c) == set(STAGES)
    for s in c.values():
        assert s.frames == 20 and 0.0 < s.median_ms <= s.p90_ms and s.mean_ms > 0.0
    info = machine_info()
    assert info["cores"] >= 1 and info["cpu_model"]


def test_the_live_view_is_timed_and_budgeted_when_asked():
    c = measure_stage_costs(frames=20, view=True)
    assert set(c) == {*STAGES, VIEW_STAGE} and c[VIEW_STAGE].mean_ms > 0.0
    assert run_costs(c)["view"] == pytest.approx(c[VIEW_STAGE].mean_ms * RUN_FACTOR["view"])
    without = {k: v for k, v in c.items() if k != VIEW_STAGE}
    assert "view" not in run_costs(without)
    assert assess(c, 50.0, cores=2).highest_rate < assess(without, 50.0, cores=2).highest_rate


def test_cli_writes_json_and_exits_by_the_verdict(tmp_path, capsys):
    out = tmp_path / "doctor.json"
    rc = main(["doctor", "--frames", "20", "--rate", "1e6", "--json", str(out)])
    assert rc == 1  # no machine holds a megahertz camera
    d = json.loads(out.read_text())
    assert d["fits"] is False and d["rate"] == 1e6 and set(d["stages"]) == set(STAGES)
    assert "highest rate that fits" in capsys.readouterr().out
    assert main(["doctor", "--rate", "0"]) == 2
    assert main(["doctor", "--frames", "20", "--rate", "1", "--view", "--json", str(out)]) == 0
    assert set(json.loads(out.read_text())["run_costs_ms"]) == {"sim", "vision", "servo", "recorder", "view"}


def test_the_realtime_demo_says_before_starting_when_its_rate_does_not_fit():
    from par4_bringup.demo import DemoConfig, check_rate
    from par4_description.params import load_params

    lines: list[str] = []
    out = check_rate(DemoConfig(mode="realtime", camera_rate=1e6), load_params(), lines.append)
    assert out["fits"] is False and out["highest_rate"] < 1e6
    assert lines[0].startswith("rate check: camera 1e+06 Hz does NOT fit") and lines[1].startswith("WARNING")
    lines.clear()
    assert check_rate(DemoConfig(mode="realtime", camera_rate=1.0), load_params(), lines.append)["fits"]
    assert len(lines) == 1 and "fits on this machine" in lines[0]


def test_the_realtime_demo_without_a_rate_takes_the_highest_that_fits():
    from par4_bringup.demo import DemoConfig, check_rate
    from par4_description.params import load_params

    lines: list[str] = []
    config = DemoConfig(mode="realtime", camera_rate=1e6, auto_rate=True)
    out = check_rate(config, load_params(), lines.append)
    assert config.camera_rate == max(10.0, 10 * math.floor(out["highest_rate"] / 10))
    assert out["rate"] == config.camera_rate
    assert "the highest this machine holds" in lines[0] and (out["fits"] or config.camera_rate == 10.0)
    config = DemoConfig(mode="realtime", camera_rate=20.0, auto_rate=True)  # never above the rate given
    assert check_rate(config, load_params(), lines.append)["rate"] <= 20.0
    viewed = DemoConfig(mode="realtime", camera_rate=1e6, auto_rate=True, view_port=0)  # the view budgeted too
    assert "view" in check_rate(viewed, load_params(), lines.append)["run_costs_ms"]


def test_source_commit_names_head_and_says_when_the_tree_differs(tmp_path):
    assert source_commit(tmp_path) is None  # not a git checkout

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                              capture_output=True, text=True, check=True).stdout.strip()

    git("init", "-q")
    (tmp_path / "a.txt").write_text("1\n")
    git("add", "a.txt")
    git("commit", "-q", "-m", "one")
    head = git("rev-parse", "--short", "HEAD")
    (tmp_path / "untracked.txt").write_text("not part of the code\n")
    assert source_commit(tmp_path) == head
    (tmp_path / "a.txt").write_text("2\n")
    assert source_commit(tmp_path) == head + " +changes"

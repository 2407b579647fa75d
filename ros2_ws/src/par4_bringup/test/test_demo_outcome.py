"""`par4 demo`'s outcome comes from the servo's states; its exit code says whether the goal was reached."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from par4_bringup.demo import DemoResult, main_exit_code
from par4_bringup.outcome_watch import OutcomeWatch
from par4_runtime.processes import find_executable

SERVOING, CONVERGED, HOLDING, FAULT, SETTLED, STALLED = 1, 2, 3, 4, 5, 6
DT = 0.004


def _feed(watch: OutcomeWatch, states: list[tuple[int, float]], reason: str = "why",
          reasons: tuple[int, ...] = ()) -> tuple[str, str] | None:
    """Feed (state, seconds) runs at 250 Hz, going on from the last call; return the first decision."""
    for state, seconds in states:
        for _ in range(round(seconds / DT)):
            _CLOCK[id(watch)] = t = _CLOCK.get(id(watch), 0.0) + DT
            result = watch.update(t, state, reason, reasons)
            if result is not None:
                return result
    return None


_CLOCK: dict[int, float] = {}


@pytest.mark.parametrize(("state", "outcome"), [(CONVERGED, "converged"), (SETTLED, "settled"),
                                                (STALLED, "stalled")])
def test_the_servos_final_states_end_the_run_after_settle(state, outcome):
    w = OutcomeWatch(settle=0.5, hold_limit=2.0)
    assert _feed(w, [(SERVOING, 3.0), (state, 0.45)]) is None  # not yet 0.5 s
    assert _feed(w, [(state, 0.1)], reason="the servo's text") == (outcome, "the servo's text")


def test_a_break_restarts_the_settle_time():
    w = OutcomeWatch(settle=0.5, hold_limit=2.0)
    assert _feed(w, [(SETTLED, 0.4), (SERVOING, 0.1), (SETTLED, 0.4)]) is None
    assert w.settled_at == pytest.approx(DT)  # the first report is kept


@pytest.mark.parametrize("state", [HOLDING, FAULT])
def test_holding_longer_than_the_bound_is_a_failure_with_the_reason(state):
    w = OutcomeWatch(settle=0.5, hold_limit=2.0)
    assert _feed(w, [(SERVOING, 1.0), (state, 1.9), (SERVOING, 0.1), (state, 1.9)]) is None
    outcome, reason = _feed(w, [(state, 0.2)], reason="leg edges stale")
    assert outcome == "held" and "leg edges stale" in reason and "limit 2 s" in reason, reason


def test_the_servos_stall_hold_ends_the_run_as_stalled():
    """HOLDING with reason STALLED (the servo's stall hold) continues the stall: the run ends as
    stalled after settle s of both, with the reason, not as held after hold_limit."""
    w = OutcomeWatch(settle=0.5, hold_limit=0.2)
    assert _feed(w, [(SERVOING, 1.0), (STALLED, 0.3)]) is None
    outcome, reason = _feed(w, [(HOLDING, 0.3)], reason="holding: ||e_c|| stalled at 1e-3", reasons=(23,))
    assert outcome == "stalled" and "stalled at" in reason, (outcome, reason)
    w = OutcomeWatch(settle=0.5, hold_limit=0.2)  # another HOLDING reason is a hold
    assert _feed(w, [(HOLDING, 0.3)], reasons=(3,))[0] == "held"


def test_single_refused_frames_inside_a_final_state_are_not_a_break():
    w = OutcomeWatch(settle=0.5, hold_limit=2.0, max_refused=2)
    assert _feed(w, [(SETTLED, 0.3), (HOLDING, 2 * DT), (SETTLED, 0.1)]) is None
    assert _feed(w, [(SETTLED, 0.1)]) == ("settled", "why")  # 0.5 s since the first SETTLED
    w = OutcomeWatch(settle=0.5, hold_limit=2.0, max_refused=2)
    assert _feed(w, [(SETTLED, 0.3), (HOLDING, 3 * DT), (SETTLED, 0.3)]) is None  # 3 refused: a break


def test_without_stop_at_goal_only_a_stall_ends_the_run():
    w = OutcomeWatch(settle=0.5, hold_limit=2.0, stop_at_goal=False)
    assert _feed(w, [(SERVOING, 1.0), (SETTLED, 3.0)]) is None
    assert w.at_end() == ("settled", "the servo's state at the end of the run")
    assert _feed(w, [(STALLED, 0.6)])[0] == "stalled"


def test_exit_code_is_zero_only_when_the_goal_is_reached():
    def result(outcome: str) -> DemoResult:
        return DemoResult(run_dir="", outcome=outcome, reason="", sim_time=0.0, wall_time=0.0, final_error_norm=None,
                          final_state="none", convergence_time=None, settled_time=None, position_error_mm=None,
                          theta_error_deg=None, statuses=0, dead_processes=[])

    for outcome in ("converged", "settled"):
        assert main_exit_code(result(outcome)) == 0
    for outcome in ("stalled", "held", "timeout", "failed", "interrupted"):
        assert main_exit_code(result(outcome)) == 1


@pytest.mark.ros
@pytest.mark.slow
def test_par4_demo_exits_1_when_the_goal_is_not_reached(tmp_path):
    """A run stopped by its timeout before the goal: exit code 1, the outcome in run.json."""
    done = subprocess.run([find_executable("par4"), "demo", "--scenario", "general", "--timeout", "6",
                           "--output", str(tmp_path), "--no-report"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "goal reached: no" in done.stdout
    run = json.loads(next(Path(tmp_path).glob("*/run.json")).read_text())
    assert run["result"]["outcome"] == "timeout" and run["result"]["goal_reached"] is False

"""A run's outcome from the servo's states (``servo/status``), shared by `par4 demo` and the pipeline; no ROS."""

from __future__ import annotations

from collections.abc import Iterable

from par4_servo.status import Reason, ServoState

__all__ = ["REACHED", "OutcomeWatch"]

REACHED = ("converged", "settled")  # outcomes with the goal reached (`par4 demo` exit code 0)


class OutcomeWatch:
    """The run's outcome from the servo's states (status time t [s]); no ROS.

    The servo decides (``par4_servo.outcome``): CONVERGED, SETTLED or STALLED reported without a
    break for ``settle`` s end the run as converged, settled (the goal reached) or stalled;
    HOLDING or FAULT for longer than ``hold_limit`` s ends it as held, with the servo's reason.
    ``stop_at_goal`` False: converged and settled do not end the run. The servo's stall hold
    (HOLDING with reason STALLED, after its ``stall_hold_time``) counts as STALLED: the stall goes
    on at zero velocity and ends the run as stalled (``reasons``: the status' reason codes). Up to
    ``max_refused`` consecutive other HOLDING statuses (frames the servo refused) inside a final
    state do not break it (the servo's ``outcome_max_refused``).
    """

    FINAL = {ServoState.CONVERGED: "converged", ServoState.SETTLED: "settled", ServoState.STALLED: "stalled"}
    HELD = (ServoState.HOLDING, ServoState.FAULT)

    def __init__(self, settle: float, hold_limit: float, stop_at_goal: bool = True, max_refused: int = 2) -> None:
        self.settle, self.hold_limit, self.stop_at_goal = settle, hold_limit, stop_at_goal
        self.max_refused = max_refused
        self._refused = 0
        self.result: tuple[str, str] | None = None  # (outcome, reason) once decided
        self.converged_at: float | None = None  # first report of each [s]
        self.settled_at: float | None = None
        self._state: int | None = None
        self._since = 0.0

    def update(self, t: float, state: int, reason: str, reasons: Iterable[int] = ()) -> tuple[str, str] | None:
        if state == ServoState.HOLDING and Reason.STALLED in (int(r) for r in reasons):
            state = ServoState.STALLED  # the stall hold
        elif state == ServoState.HOLDING and self._state in self.FINAL and self._refused < self.max_refused:
            self._refused += 1  # a refused frame inside a final state: not a break
            return self.result
        self._refused = 0
        if state != self._state:
            self._state, self._since = state, t
        if state == ServoState.CONVERGED and self.converged_at is None:
            self.converged_at = t
        if state == ServoState.SETTLED and self.settled_at is None:
            self.settled_at = t
        held = t - self._since
        if self.result is None:
            outcome = self.FINAL.get(state)
            if outcome is not None and held >= self.settle and (self.stop_at_goal or outcome == "stalled"):
                self.result = (outcome, reason)
            elif state in self.HELD and held > self.hold_limit:
                what = "fault" if state == ServoState.FAULT else "holding"
                self.result = ("held", f"servo {what} for {held:.2f} s (limit {self.hold_limit:g} s): {reason}")
        return self.result

    def at_end(self) -> tuple[str, str] | None:
        """The outcome of a run that ran out its time without a decision (stop_at_goal False)."""
        outcome = self.FINAL.get(self._state) if self._state is not None else None
        return (outcome, "the servo's state at the end of the run") if outcome in REACHED else None

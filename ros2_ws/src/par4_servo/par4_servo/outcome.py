"""The servo's outcome: has ||e|| stopped falling, and is the level where it stopped explained by noise?

A servo through images rarely gets ||e_c|| below ``convergence_threshold`` (CONVERGED): the
measured edges are noisy, so ||e_c|| falls to a floor. :class:`OutcomeMonitor` watches the
SERVOING cycles and tells the two ways ||e_c|| stops falling apart:

- SETTLED: ||e_c|| stopped falling at a level no higher than ``noise_factor`` times the floor the
  image explains (:mod:`par4_servo.edge_noise`: the edges' frame-to-frame noise, their fit
  residuals and sample counts, and the tracker's roughness, the part of each edge normal that is
  not affine in the joints over the last two windows, counted only while the robot is still: the
  law's pose correction |V_xyz| / lambda, median over the last window, below ``still_step``, none
  beyond twice it, linear between): the goal is reached as well as the images allow;
- STALLED: ||e_c|| stopped falling above it (a local minimum, a feature tracked on the wrong line,
  a bias): the goal is not being reached. The reason gives the level, the floor and the edges
  furthest above their own noise.

"Stopped falling": over the last ``2 window`` seconds of SERVOING cycles, the median ||e_c|| of
the last ``window`` fell by less than ``min_decrease`` (a fraction) from the median of the one
before (taken 20 times per window). Once SETTLED, the state holds while the last window's median
stays within the limit; once STALLED, until ||e_c|| falls by ``min_decrease`` below the level it
stalled at (or settles). Any other state (CONVERGED, HOLDING, ...) passes through and starts the
watch again, except up to ``max_refused`` consecutive HOLDING cycles (frames the servo refused:
a leg invalid on one noisy image), which pass through without ending the watch. The command is
the law's in both states: the monitor only names what the servo is doing, until STALLED has
lasted ``stall_hold`` s. A plateau is not named STALLED while the robot does not follow the law:
the joints measured over the last window moved less than ``MIN_FOLLOWING`` of the joint path the
commands asked for (the robot refusing late commands, edges arriving too sparsely for the
commands to act): ||e_c|| then stops falling because nothing moved, not because the law is stuck.

Stall hold: then the servo holds (HOLDING, reason STALLED, zero velocity; the detail gives the level
and how long it stalled), since commanding on would only dither where ||e_c|| does not fall. The
hold is latched: it outlasts frames the servo refuses (they pass through, zero velocity as well),
and only a new goal or configuration (:meth:`OutcomeMonitor.reset`), CONVERGED, or ||e_c|| rising
to ``STALL_RELEASE`` times the level it stalled at (median over a window: the robot was moved, the
scene changed) releases it, and the law commands again. No ROS here; time is the edges' stamps [s].
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from par4_description.params import Par4Params

from .control import Controller, ServoOutput
from .edge_noise import edge_normal_sigma, expected_error_floor, roughness
from .status import Reason, ServoState

__all__ = ["MIN_FOLLOWING", "STALL_RELEASE", "OutcomeConfig", "OutcomeMonitor", "following", "plateau"]

STALL_RELEASE = 2.0  # ||e_c|| over the stall level that releases a stall hold (window median)
MIN_FOLLOWING = 0.5  # measured / commanded joint path over a window below which no stall is named


@dataclass(frozen=True)
class OutcomeConfig:
    """window [s]; min_decrease (0, 1); noise_factor >= 1: SETTLED up to this multiple of the
    expected floor; bias_share [0, 1]: share of the tracker's deterministic line error that does
    not cancel between s and s* taken from an image; span (0, 1]: fraction of a leg's image length
    the vision's samples cover (:mod:`par4_servo.edge_noise`); stall_hold >= 0 [s]: STALLED for this
    long holds the robot; max_refused >= 0: consecutive refused (HOLDING) cycles that do not end
    the watch (module docstring); roughness_share [0, 1]: share of the measured roughness of the
    tracker (:func:`par4_servo.edge_noise.roughness`) counted in the floor, 0: none; still_step > 0
    [m]: the roughness counts fully while the law's median pose correction |V_xyz| / lambda over the
    last window is below this, not at all beyond twice it (a robot the lines' jumps move back and
    forth is not at a floor: it dithers)."""

    window: float = 1.0
    min_decrease: float = 0.05
    noise_factor: float = 2.0
    bias_share: float = 0.025
    span: float = 0.8
    stall_hold: float = 2.0
    max_refused: int = 2
    roughness_share: float = 1.0
    still_step: float = 1e-5

    def __post_init__(self) -> None:
        if not (self.window > 0.0 and math.isfinite(self.window)):
            raise ValueError(f"outcome window must be finite and > 0, got {self.window!r}")
        if not 0.0 < self.min_decrease < 1.0:
            raise ValueError(f"outcome min_decrease must be in (0, 1), got {self.min_decrease!r}")
        if not (self.noise_factor >= 1.0 and math.isfinite(self.noise_factor)):
            raise ValueError(f"outcome noise_factor must be finite and >= 1, got {self.noise_factor!r}")
        if not 0.0 <= self.bias_share <= 1.0:
            raise ValueError(f"outcome bias_share must be in [0, 1], got {self.bias_share!r}")
        if not 0.0 < self.span <= 1.0:
            raise ValueError(f"outcome span must be in (0, 1], got {self.span!r}")
        if not (self.stall_hold >= 0.0 and math.isfinite(self.stall_hold)):
            raise ValueError(f"outcome stall_hold must be finite and >= 0, got {self.stall_hold!r}")
        if not 0.0 <= self.roughness_share <= 1.0:
            raise ValueError(f"outcome roughness_share must be in [0, 1], got {self.roughness_share!r}")
        if not (self.still_step > 0.0 and math.isfinite(self.still_step)):
            raise ValueError(f"outcome still_step must be finite and > 0, got {self.still_step!r}")
        if isinstance(self.max_refused, bool) or int(self.max_refused) != self.max_refused or self.max_refused < 0:
            raise ValueError(f"outcome max_refused must be an integer >= 0, got {self.max_refused!r}")


def following(times: np.ndarray, q: list[np.ndarray | None], qdot_sum: np.ndarray) -> float:
    """How much of the commanded joint path the joints measured moved: sum_k |q_k+1 - q_k| over
    sum_k sum_j |qdot_kj| (t_k+1 - t_k) (1-norms over the joints, consecutive cycles). 1 when the
    joints are unknown or the commands asked for (almost) nothing (1e-9 rad)."""
    if len(times) < 2 or any(v is None for v in q):
        return 1.0
    qs = np.array(q)
    measured = float(np.abs(np.diff(qs, axis=0)).sum())
    commanded = float((qdot_sum[:-1] * np.diff(times)).sum())
    return 1.0 if commanded < 1e-9 else measured / commanded


def plateau(times: np.ndarray, values: np.ndarray, window: float, min_decrease: float) -> float | None:
    """Median of the last ``window`` of ``values`` if it fell by less than ``min_decrease`` from
    the median of the window before (the series must cover 2 windows), else None."""
    if times.size < 4 or times[-1] - times[0] < 2.0 * window - 1.5 * float(times[-1] - times[-2]):
        return None
    split = times[-1] - window
    recent, before = values[times > split], values[times <= split]
    if recent.size == 0 or before.size == 0:
        return None
    now, prev = float(np.median(recent)), float(np.median(before))
    return now if now > (1.0 - min_decrease) * prev else None


class OutcomeMonitor:
    """SETTLED / STALLED from the history of ||e_c|| (module docstring).

    ``update(t, out, ...)`` takes each cycle's :class:`ServoOutput` with the measurement it came
    from and returns it, or a copy with the state SETTLED or STALLED and its reason, or, once a
    stall has lasted ``stall_hold``, HOLDING (reason STALLED) with zero velocity. ``reset`` when
    the goal or the configuration changes (it releases a stall hold). ``floor``: the last expected
    floor computed; ``holding``: whether a stall hold is on.
    """

    def __init__(self, params: Par4Params, config: OutcomeConfig | None = None, goal_measured: bool = True) -> None:
        self.params = params
        self.config = config if config is not None else OutcomeConfig()
        self.goal_measured = goal_measured
        self._t: deque[float] = deque()
        self._e: deque[float] = deque()
        self._dsq: deque[np.ndarray] = deque()  # (4, 2) squared change of c_n since the cycle before
        self._qn: deque[tuple[np.ndarray, np.ndarray]] = deque()  # (q (4,), c_n (4, 2, 3), NaN: not used)
        self._step: deque[float] = deque()  # the law's pose correction |V_xyz| / lambda [m]
        self._move: deque[tuple[np.ndarray | None, float]] = deque()  # (q measured, sum |qdot| commanded)
        self._prev: np.ndarray | None = None
        self.reset()

    def reset(self, goal_measured: bool | None = None, config: OutcomeConfig | None = None) -> None:
        """Forget the history (new goal: s* measured in an image or from the model; new config)."""
        if goal_measured is not None:
            self.goal_measured = goal_measured
        if config is not None:
            self.config = config
        self._t.clear()
        self._e.clear()
        self._dsq.clear()
        self._qn.clear()
        self._step.clear()
        self._move.clear()
        self._prev = None
        self._hold: tuple[float, str] | None = None  # stall hold: (level it stalled at, detail)
        self._held: deque[tuple[float, float]] = deque()  # (t, ||e_c||) while held: the release test
        self._stalled_at = math.inf  # stamp of the first STALLED cycle of the current stall [s]
        self._refused = 0  # consecutive refused cycles passed through without ending the watch
        self._state = ServoState.SERVOING
        self._level = math.inf  # ||e_c|| where it stalled
        self._detail = ""
        self._idle = ""  # why a plateau was not named STALLED (the robot not following), until the next check
        self.floor: float | None = None
        self.following: float | None = None  # measured / commanded joint path, last plateau judged
        self.plateau_level: float | None = None  # ||e_c|| of the last plateau judged (settled or stalled)
        self._sigma: np.ndarray | None = None  # (4, 2) the fit spread behind it
        self._sigma_t: np.ndarray | None = None  # (4, 2) the random part
        self.rough: np.ndarray | None = None  # (4, 2) the tracker's roughness counted (times its share)
        self.still: float | None = None  # the weight of the roughness from the law's pose correction [0, 1]
        self._floor_t = -math.inf  # when it was computed [s]
        self._next_check = -math.inf  # next cycle that takes the medians [s]

    @property
    def holding(self) -> bool:
        return self._hold is not None

    @property
    def level(self) -> float | None:
        """||e_c|| where it last stopped falling (None before)."""
        return self._level if math.isfinite(self._level) else None

    def update(self, t: float, out: ServoOutput, q: np.ndarray | None = None, n_c: np.ndarray | None = None,
               n_p: np.ndarray | None = None, residual: np.ndarray | None = None,
               num_samples: np.ndarray | None = None) -> ServoOutput:
        """The cycle's output, renamed SETTLED or STALLED when ||e_c|| stopped falling, HOLDING
        (reason STALLED, zero velocity) once it has been STALLED for ``stall_hold`` s.

        t: the edges' stamp [s]; q, n_c, n_p, residual [px], num_samples (4, 2): the measurement
        the cycle used (:mod:`par4_servo.edge_noise`). Without n_c the random part of the floor is
        unknown, without residuals the deterministic one (each taken as 0).
        """
        if self._hold is not None:
            return self._holding(t, out)
        res = self._watch(t, out, q, n_c, n_p, residual, num_samples)
        if self._refused:  # a refused cycle inside the watch: the stall (if any) goes on
            return res
        if res.state != ServoState.STALLED:
            self._stalled_at = math.inf
            return res
        self._stalled_at = min(self._stalled_at, t)
        stalled_for = t - self._stalled_at
        if stalled_for < self.config.stall_hold:
            return res
        self._hold = (self._level, (
            f"holding: ||e_c|| stalled at {self._level:.3e} for {stalled_for:.2f} s (stall_hold_time "
            f"{self.config.stall_hold:g} s); a new goal or ||e_c|| above {STALL_RELEASE:g} x that level releases "
            f"it; ||e_c|| {self._detail}"))
        self._held.clear()
        return self._holding(t, out)

    def _holding(self, t: float, out: ServoOutput) -> ServoOutput:
        """A stall hold's cycle: zero velocity unless CONVERGED or a rise of ||e_c|| releases it."""
        assert self._hold is not None
        level, detail = self._hold
        if out.state == ServoState.CONVERGED:
            self.reset()
            return out
        if out.state != ServoState.SERVOING or not math.isfinite(t):
            return out  # a refusal: zero velocity already, the hold stays
        if self._held and t <= self._held[-1][0]:  # time went back (a replay restarted)
            self.reset()
            return out
        self._held.append((t, out.error_norm_camera))
        while self._held[0][0] < t - self.config.window - 1e-9:
            self._held.popleft()
        covered = self._held[-1][0] - self._held[0][0] >= 0.5 * self.config.window  # not on a single frame
        if covered and float(np.median([e for _, e in self._held])) >= STALL_RELEASE * level:
            self.reset()
            return out
        return replace(out, state=ServoState.HOLDING, reasons=(Reason.STALLED,), detail=detail,
                       qdot=np.zeros(4), twist=np.zeros(4), scale=0.0)

    def _watch(self, t: float, out: ServoOutput, q: np.ndarray | None, n_c: np.ndarray | None,
               n_p: np.ndarray | None, residual: np.ndarray | None, num_samples: np.ndarray | None) -> ServoOutput:
        """SETTLED / STALLED naming (module docstring), before the stall hold."""
        cfg = self.config
        if out.state != ServoState.SERVOING or not math.isfinite(t):
            if self._t:
                if out.state == ServoState.HOLDING and self._refused < cfg.max_refused:
                    self._refused += 1
                    return out
                self.reset()
            return out
        self._refused = 0
        if self._t and t <= self._t[-1]:  # time went back (a replay restarted): start again
            self.reset()
        self._t.append(t)
        self._e.append(out.error_norm_camera)
        self._move.append((None if q is None else np.array(q, dtype=float).reshape(4),
                           float(np.abs(out.qdot).sum())))
        if n_c is not None:
            n_c = np.asarray(n_c, dtype=float)
            d = np.full((4, 2), np.nan) if self._prev is None else np.where(
                out.used, ((n_c - self._prev) ** 2).sum(axis=-1), np.nan)
            self._prev = n_c.copy()
        else:
            d = np.full((4, 2), np.nan)
        self._dsq.append(d)
        if cfg.roughness_share > 0.0:
            qa = np.full(4, np.nan) if q is None else np.asarray(q, dtype=float).reshape(4)
            na = np.full((4, 2, 3), np.nan) if n_c is None else np.where(out.used[..., None], n_c, np.nan)
            self._qn.append((qa.copy(), na))
            v = out.twist[:3]
            v2 = float(v @ v)
            self._step.append(math.sqrt(v2) / out.gain if out.gain > 0.0 else (0.0 if v2 == 0.0 else math.inf))
        while self._t and self._t[0] < t - 2.0 * cfg.window - 1e-9:
            self._t.popleft()
            self._e.popleft()
            self._move.popleft()
            self._dsq.popleft()
            if self._qn:
                self._qn.popleft()
                self._step.popleft()
        if t < self._next_check:  # the medians are taken 20 times per window: cheap cycles between
            if self._state != ServoState.SERVOING:
                return self._renamed(out, self._state)
            return replace(out, detail=_join(out.detail, self._idle)) if self._idle else out
        self._next_check = t + 0.05 * cfg.window
        self._idle = ""
        times, values = np.fromiter(self._t, float), np.fromiter(self._e, float)
        meas = (q, n_c, n_p, residual, num_samples)
        if self._state != ServoState.SERVOING:
            now = float(np.median(values[times > t - cfg.window]))
            if self._state == ServoState.STALLED and now >= (1.0 - cfg.min_decrease) * self._level:
                if not self._settles(t, now, out, meas):
                    return self._renamed(out, ServoState.STALLED)
                return self._renamed(out, ServoState.SETTLED)
            if self._state == ServoState.SETTLED and self.floor is not None and now <= cfg.noise_factor * self.floor:
                return self._renamed(out, ServoState.SETTLED)
            self._state = ServoState.SERVOING
        level = plateau(times, values, cfg.window, cfg.min_decrease)
        if level is None:
            return out
        if self._settles(t, level, out, meas):
            return self._renamed(out, ServoState.SETTLED)
        recent = times > t - cfg.window
        moves = [m for m, keep in zip(self._move, recent, strict=True) if keep]
        self.following = following(times[recent], [m[0] for m in moves], np.array([m[1] for m in moves]))
        if self.following < MIN_FOLLOWING:  # nothing moved as commanded: not the law's plateau (module docstring)
            self._idle = (f"||e_c|| stopped falling at {level:.3e}, but the joints moved {100 * self.following:.0f} % "
                          f"of the path the commands asked for over {cfg.window:g} s: the robot does not follow them")
            return replace(out, detail=_join(out.detail, self._idle))
        self._state, self._level = ServoState.STALLED, level
        self._detail = self._stall_text(level, out)
        return self._renamed(out, ServoState.STALLED)

    def observe(self, t: float, out: ServoOutput, controller: Controller, residual: np.ndarray | None = None,
                num_samples: np.ndarray | None = None) -> ServoOutput:
        """:meth:`update` after ``controller.step``: a SERVOING cycle's measurement is the
        controller's last accepted edges and joints (what the servo node and the pipeline call)."""
        edges, q = controller.last, controller.last_q
        if out.state != ServoState.SERVOING or edges is None:
            return self.update(t, out)
        return self.update(t, out, q=q, n_c=edges.n_c, n_p=edges.n_p, residual=residual, num_samples=num_samples)

    # --------------------------------------------------------------------------------------
    def _settles(self, t: float, level: float, out: ServoOutput, meas: tuple) -> bool:
        cfg = self.config
        self.plateau_level = level
        if self.floor is None or t - self._floor_t >= 0.25 * cfg.window:  # a few times per window at most
            q, n_c, n_p, residual, num_samples = meas
            sigma = None
            if not any(v is None for v in meas):
                sigma = edge_normal_sigma(self.params, q, n_c, n_p, out.used, residual, num_samples, cfg.span)
            recent = np.array(self._dsq)[-max(2, int(0.5 * len(self._dsq))):]  # the last window
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN edges: unknown, 0
                sigma_t = np.sqrt(np.nan_to_num(np.nanmedian(recent, axis=0)) / (2.0 * math.log(2.0)))
            rough = None
            if cfg.roughness_share > 0.0 and len(self._qn) == len(self._t):
                qs = np.array([a for a, _ in self._qn])
                ns = np.array([b for _, b in self._qn])
                times = np.fromiter(self._t, float)
                step = float(np.median(np.fromiter(self._step, float)[times > t - cfg.window]))
                self.still = min(1.0, max(0.0, 2.0 - step / cfg.still_step))  # 1 still, 0 dithering
                # dithering: none counted, and the fit over the two windows is not worth its cost
                rough = (cfg.roughness_share * self.still * roughness(qs, ns, sigma_t) if self.still > 0.0
                         else np.zeros((4, 2)))
            self._sigma, self._sigma_t, self.rough, self._floor_t = sigma, sigma_t, rough, t
            self.floor = expected_error_floor(sigma_t, np.zeros((4, 2)) if sigma is None else sigma, out.used,
                                              self.goal_measured, cfg.bias_share, rough)
        if level <= cfg.noise_factor * self.floor:
            self._state, self._detail = ServoState.SETTLED, (
                f"{level:.3e} (< {100 * cfg.min_decrease:g} % decrease over {cfg.window:g} s), floor "
                f"{self.floor:.3e} expected from the edges' frame-to-frame noise, fit residuals and the "
                f"tracker's roughness (limit {cfg.noise_factor:g} x)")
            return True
        return False

    def _stall_text(self, level: float, out: ServoOutput) -> str:
        cfg = self.config
        head = (f"{level:.3e} (< {100 * cfg.min_decrease:g} % decrease over {cfg.window:g} s), above "
                f"{cfg.noise_factor:g} x the floor {self.floor:.3e} expected from the edges' frame-to-frame noise, "
                "fit residuals and the tracker's roughness")
        if self._sigma is None:
            head += " (no fit residuals)"
        if out.error_norm != out.error_norm_camera:  # pixel feature space: per-edge e_c not at hand
            return head
        e_c = np.sqrt(out.edge_error_sq.reshape(4, 2))
        sig_t = self._sigma_t if self._sigma_t is not None else np.zeros((4, 2))
        sig = self._sigma if self._sigma is not None else np.zeros((4, 2))
        share = cfg.bias_share if self.goal_measured else 1.0
        rough = self.rough if self.rough is not None else np.zeros((4, 2))
        expect = np.sqrt((2.0 if self.goal_measured else 1.0) * (sig_t ** 2 + (share * sig) ** 2 + rough ** 2))
        excess = np.where(out.used, e_c / np.maximum(expect, 1e-300), 0.0)
        worst = [k for k in np.argsort(-excess, axis=None)[:3] if out.used.flat[k]]
        parts = [f"({k // 2 + 1},{k % 2 + 1}) {e_c.flat[k]:.2g} vs {expect.flat[k]:.2g}" for k in worst]
        return head + "; edges furthest above their noise, |e_ij| vs expected: " + ", ".join(parts)

    def _renamed(self, out: ServoOutput, state: ServoState) -> ServoOutput:
        reason = Reason.SETTLED if state == ServoState.SETTLED else Reason.STALLED
        detail = f"||e_c|| {self._detail}" if self._detail else ""
        return replace(out, state=state, reasons=(*out.reasons, reason), detail=_join(out.detail, detail))


def _join(a: str, b: str) -> str:
    return f"{a}; {b}" if a and b else a or b

"""Outcome monitor (SETTLED / STALLED) and the edge noise model behind its floor."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from par4_description import load_params, model_edges
from par4_description.lines import leg_axes
from par4_servo.control import Controller
from par4_servo.edge_noise import edge_normal_sigma, expected_error_floor, roughness
from par4_servo.outcome import MIN_FOLLOWING, STALL_RELEASE, OutcomeConfig, OutcomeMonitor, following, plateau
from par4_servo.status import Reason, ServoState

PARAMS = load_params()
X = PARAMS.scenarios["general"]
ME = model_edges(PARAMS, None, X)
ALL = np.ones((4, 2), dtype=bool)
DT = 0.004  # 250 Hz


def _out(e: float, state: ServoState = ServoState.SERVOING):
    c = Controller(PARAMS)
    moving = np.full(4, 0.1) if state == ServoState.SERVOING else np.zeros(4)  # the law's command
    return c.output(state, [], error_norm=e, error_norm_camera=e, used=ALL.copy(),
                    error=np.full((4, 2, 3), e / math.sqrt(24.0)), qdot=moving, twist=moving.copy())


def _tangent_noise(rng: np.random.Generator, n_c: np.ndarray, sigma: float) -> np.ndarray:
    """n_c moved by an isotropic 2-D Gaussian in each normal's tangent plane, E |d|^2 = sigma^2."""
    d = rng.normal(scale=sigma / math.sqrt(2.0), size=n_c.shape)
    d -= (d * n_c).sum(axis=-1, keepdims=True) * n_c
    m = n_c + d
    return m / np.linalg.norm(m, axis=-1, keepdims=True)


def _dithered(k: int) -> np.ndarray:
    """The joints of a robot following _out's command (0.1 rad/s on each joint) back and forth."""
    return ME.q + 0.1 * DT * (k % 2)


def _run(monitor: OutcomeMonitor, errors, noise: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    states = []
    for k, e in enumerate(errors):
        n_c = _tangent_noise(rng, ME.n_c, noise) if noise else ME.n_c
        out = monitor.update(k * DT, _out(e), q=_dithered(k), n_c=n_c, n_p=ME.n_p, residual=np.zeros((4, 2)),
                             num_samples=np.full((4, 2), 64))
        states.append(out)
    return states


def test_plateau_above_the_noise_floor_is_stalled():
    # ||e|| decays at 4/s towards 6.5e-4 (the plateau) with noise-free edges: the floor the
    # images explain is 0 (no frame-to-frame change, zero residuals), so it stalls.
    t = np.arange(0.0, 6.0, DT)
    outs = _run(OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0)), 6.5e-4 + 0.5 * np.exp(-4.0 * t))
    states = [o.state for o in outs]
    # falling by more than 5 % per second until 0.5 exp(-4 t) < ~0.05 x 6.5e-4 x ... (t ~ 2.4 s), then
    # one more 2 s window before the medians compare
    first = states.index(ServoState.STALLED)
    assert 2.0 < first * DT < 4.5, first * DT
    assert all(s == ServoState.SERVOING for s in states[:first])
    assert all(s == ServoState.STALLED for s in states[first:])
    reason = outs[-1].reason
    assert "stopped falling above" in reason and "6.5" in reason and "floor 0.000e+00" in reason, reason
    assert np.allclose(outs[-1].qdot, 0.1)  # the command is passed through unchanged (before the stall hold)


def test_decay_to_the_noise_floor_is_settled():
    # Each edge normal jitters by sigma = 1e-4 per frame; s* taken from an image: the expected floor is
    # sqrt(8 edges x 2 x sigma^2) = 4e-4. ||e|| falls to it.
    sigma = 1e-4
    floor = math.sqrt(16.0) * sigma
    t = np.arange(0.0, 6.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(bias_share=0.0))
    outs = _run(mon, np.hypot(floor, 0.5 * np.exp(-4.0 * t)), noise=sigma)
    states = [o.state for o in outs]
    first = states.index(ServoState.SETTLED)
    assert 2.0 < first * DT < 4.5, first * DT
    assert ServoState.STALLED not in states
    assert all(s == ServoState.SETTLED for s in states[first:])
    assert mon.floor == pytest.approx(floor, rel=0.25)
    assert "at the floor the image noise explains" in outs[-1].reason


def test_the_same_plateau_with_that_noise_is_stalled_when_far_above_it():
    sigma = 1e-4  # floor 4e-4, limit 8e-4: a plateau at 3e-3 is far above
    t = np.arange(0.0, 6.0, DT)
    outs = _run(OutcomeMonitor(PARAMS, OutcomeConfig(bias_share=0.0, stall_hold=10.0)), 3e-3 + 0.5 * np.exp(-4.0 * t),
                noise=sigma)
    assert outs[-1].state == ServoState.STALLED
    assert "edges furthest above their noise" in outs[-1].reason


def test_falling_error_stays_servoing_and_other_states_reset():
    t = np.arange(0.0, 6.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0, max_refused=0))
    outs = _run(mon, 0.5 * np.exp(-1.0 * t))  # 63 % per second: never a plateau
    assert all(o.state == ServoState.SERVOING for o in outs)
    mon.reset()
    outs = _run(mon, np.full(t.size, 1e-3))
    assert outs[-1].state == ServoState.STALLED
    held = mon.update(t[-1] + DT, _out(1e-3, ServoState.HOLDING))
    assert held.state == ServoState.HOLDING  # passed through
    again = mon.update(t[-1] + 2 * DT, _out(1e-3), n_c=ME.n_c)
    assert again.state == ServoState.SERVOING  # the watch starts again


def test_stalled_recovers_when_the_error_falls_again():
    t = np.arange(0.0, 4.0, DT)
    e = np.where(t < 3.0, 1e-3, 1e-3 * np.exp(-4.0 * (t - 3.0)))
    outs = _run(OutcomeMonitor(PARAMS), e)
    assert ServoState.STALLED in [o.state for o in outs]
    assert outs[-1].state == ServoState.SERVOING


def test_plateau_needs_two_windows():
    t = np.arange(0.0, 1.5, DT)
    assert plateau(t, np.ones(t.size), 1.0, 0.05) is None
    t = np.arange(0.0, 2.0 + DT / 2, DT)
    assert plateau(t, np.ones(t.size), 1.0, 0.05) == 1.0
    assert plateau(t, np.exp(-t), 1.0, 0.05) is None


def test_edge_normal_sigma_matches_monte_carlo_line_fits():
    """The closed form (edge_noise docstring) against least-squares lines through noisy points."""
    rng = np.random.default_rng(1)
    K = PARAMS.camera.K
    A_c, u_c = leg_axes(PARAMS, ME.q, X)
    B_c = A_c + PARAMS.robot.forearm_length * u_c
    n, noise, span = 64, 0.3, 0.8
    residual = np.full((4, 2), noise * math.sqrt((n - 2) / n))
    predicted = edge_normal_sigma(PARAMS, ME.q, ME.n_c, ME.n_p, ALL, residual, np.full((4, 2), n), span)
    assert predicted is not None and (predicted > 0).all()
    for i, j in [(0, 0), (1, 1), (3, 0)]:
        p = ME.n_p[i, j] / np.linalg.norm(ME.n_p[i, j, :2])
        normal = p[:2]
        ends = np.stack((A_c[i], B_c[i])) @ K.T
        ends = ends[:, :2] / ends[:, 2:]
        foot = ends - ((ends @ normal) + p[2])[:, None] * normal  # the segment's ends on the line
        s = np.linspace(0.5 - span / 2, 0.5 + span / 2, n)
        pts0 = foot[0] + s[:, None] * (foot[1] - foot[0])
        errs = []
        for _ in range(400):
            pts = pts0 + rng.normal(scale=noise, size=n)[:, None] * normal
            c = pts.mean(axis=0)
            _, _, vt = np.linalg.svd(pts - c)
            nl = vt[1]
            line = np.array([nl[0], nl[1], -nl @ c])
            line *= np.sign(line[:2] @ normal)
            kp = K.T @ line  # seed eq. 2
            nc = kp / np.linalg.norm(kp)
            errs.append(np.linalg.norm(nc - ME.n_c[i, j]))
        rms = math.sqrt(float(np.mean(np.square(errs))))
        assert rms == pytest.approx(predicted[i, j], rel=0.15), (i, j, rms, predicted[i, j])


def test_expected_floor_counts_a_measured_goal_twice():
    sig_t = np.full((4, 2), 1e-4)
    sig = np.full((4, 2), 1e-3)
    # model goal: nothing cancels: 8 x (1e-8 + 1e-6)
    assert expected_error_floor(sig_t, sig, ALL, False, 0.1) == pytest.approx(math.sqrt(8 * (1e-8 + 1e-6)))
    # measured goal: s and s*, the deterministic part cancels but for 10 %: 2 x 8 x (1e-8 + 1e-8)
    assert expected_error_floor(sig_t, sig, ALL, True, 0.1) == pytest.approx(math.sqrt(16 * 2e-8))
    used = ALL.copy()
    used[2] = False
    assert expected_error_floor(sig_t, sig, used, True, 0.1) == pytest.approx(math.sqrt(12 * 2e-8))


def _stall_then(mon: OutcomeMonitor, t0: float, errors, state: ServoState = ServoState.SERVOING):
    outs = []
    for k, e in enumerate(errors):
        outs.append(mon.update(t0 + k * DT, _out(e, state), q=_dithered(k), n_c=ME.n_c, n_p=ME.n_p,
                               residual=np.zeros((4, 2)), num_samples=np.full((4, 2), 64)))
    return outs


def test_a_stall_holds_the_robot_after_stall_hold():
    t = np.arange(0.0, 5.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=0.5))
    outs = _run(mon, np.full(t.size, 1e-3))
    states = [o.state for o in outs]
    k, h = states.index(ServoState.STALLED), states.index(ServoState.HOLDING)
    assert (h - k) * DT == pytest.approx(0.5, abs=1.5 * DT)
    assert all(s == ServoState.STALLED for s in states[k:h]) and all(s == ServoState.HOLDING for s in states[h:])
    assert np.allclose(outs[h - 1].qdot, 0.1)  # STALLED: the law's command
    held = outs[-1]
    assert mon.holding and np.all(held.qdot == 0.0) and np.all(held.twist == 0.0)
    assert held.reasons == (Reason.STALLED,)
    assert "stalled at 1.000e-03 for 0.50 s (stall_hold_time 0.5 s)" in held.reason, held.reason
    assert held.error_norm_camera == pytest.approx(1e-3)  # the status still shows the error


def test_a_stall_hold_outlasts_refusals_and_a_new_goal_releases_it():
    t = np.arange(0.0, 4.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=0.2))
    _run(mon, np.full(t.size, 1e-3))
    assert mon.holding
    refused = mon.update(t[-1] + DT, _out(1e-3, ServoState.HOLDING))
    assert refused.state == ServoState.HOLDING and refused.reasons == ()  # passed through, zero velocity
    again = _stall_then(mon, t[-1] + 2 * DT, [1e-3] * 5)
    assert all(o.state == ServoState.HOLDING and o.reasons == (Reason.STALLED,) for o in again)
    mon.reset(goal_measured=True)  # a new goal
    assert not mon.holding
    assert _stall_then(mon, t[-1] + 10 * DT, [1e-3])[0].state == ServoState.SERVOING


def test_a_rising_error_or_convergence_releases_a_stall_hold():
    t = np.arange(0.0, 4.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=0.2))
    _run(mon, np.full(t.size, 1e-3))
    assert mon.holding
    spike = _stall_then(mon, t[-1] + DT, [1e-3] * 50 + [5e-3] * 10)  # 40 ms: a spike, not a rise
    assert all(o.state == ServoState.HOLDING for o in spike)
    moved = _stall_then(mon, t[-1] + 61 * DT, [STALL_RELEASE * 1.5e-3] * 200)  # the robot was pushed
    states = [o.state for o in moved]
    r = states.index(ServoState.SERVOING)
    assert 0.2 < r * DT < 0.8, r * DT  # once the window's median has risen
    assert not mon.holding and np.allclose(moved[r].qdot, 0.1)
    mon2 = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=0.2))
    _run(mon2, np.full(t.size, 1e-3))
    assert mon2.holding
    assert mon2.update(t[-1] + DT, _out(1e-6, ServoState.CONVERGED)).state == ServoState.CONVERGED
    assert not mon2.holding


@pytest.mark.parametrize("value", [-1.0, math.inf, math.nan])
def test_stall_hold_must_be_finite_and_not_negative(value):
    with pytest.raises(ValueError, match="stall_hold"):
        OutcomeConfig(stall_hold=value)


def test_single_refused_frames_do_not_restart_the_watch():
    """Up to max_refused consecutive HOLDING cycles (a leg invalid on one noisy image) pass through
    without ending the watch; one more ends it."""
    t = np.arange(0.0, 3.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0, max_refused=2))
    assert _run(mon, np.full(t.size, 1e-3))[-1].state == ServoState.STALLED
    for k in range(2):
        assert mon.update(t[-1] + (k + 1) * DT, _out(1e-3, ServoState.HOLDING)).state == ServoState.HOLDING
    assert _stall_then(mon, t[-1] + 3 * DT, [1e-3])[0].state == ServoState.STALLED
    for k in range(3):
        mon.update(t[-1] + (k + 4) * DT, _out(1e-3, ServoState.HOLDING))
    assert _stall_then(mon, t[-1] + 7 * DT, [1e-3])[0].state == ServoState.SERVOING  # the watch starts again


def _tangent(n_c: np.ndarray, d: np.ndarray) -> np.ndarray:
    d = d - (d * n_c).sum(axis=-1, keepdims=True) * n_c
    m = n_c + d
    return m / np.linalg.norm(m, axis=-1, keepdims=True)


def _rough_run(monitor: OutcomeMonitor, errors, rho: float, drift: float = 1e-3, hold: int = 25, seed: int = 3,
               step: float = 1e-6):
    """The robot drifts at ``drift`` rad/s on every joint; c_n is affine in q (0.5 per rad, tangent)
    plus the tracker's roughness: tangent offsets of RMS ``rho`` per edge that jump to a new value
    every ``hold`` frames (sparse jumps: most frame-to-frame changes are the motion alone). The law
    asks for a pose correction |V_xyz| / lambda of ``step`` [m] (lambda 4 /s)."""
    lam = 4.0
    twist = np.array([step * lam, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(seed)
    J = rng.normal(scale=0.5, size=(4, 2, 3, 4))
    outs, r = [], np.zeros((4, 2, 3))
    for k, e in enumerate(errors):
        t = k * DT
        q = ME.q + drift * t
        if k % hold == 0:
            r = rng.normal(scale=rho / math.sqrt(2.0), size=(4, 2, 3))
        n_c = _tangent(ME.n_c, J @ (q - ME.q) + r)
        out = replace(_out(e), twist=twist, gain=lam, qdot=np.full(4, drift))  # the robot follows the law
        outs.append(monitor.update(t, out, q=q, n_c=n_c, n_p=ME.n_p, residual=np.zeros((4, 2)),
                                   num_samples=np.full((4, 2), 64)))
    return outs


def test_roughness_is_what_is_not_affine_in_the_joints():
    rng = np.random.default_rng(5)
    n = 400
    q = ME.q + rng.normal(scale=1e-3, size=(n, 4))
    J = rng.normal(size=(4, 2, 3, 4))
    smooth = ME.n_c + np.einsum("ijkl,nl->nijk", J, q - ME.q)
    assert np.abs(roughness(q, smooth)).max() < 1e-12  # motion, however large, is not roughness
    rough = rng.normal(scale=2e-5 / math.sqrt(3.0), size=(n, 4, 2, 3))
    rho = roughness(q, smooth + rough)
    assert rho == pytest.approx(np.full((4, 2), 2e-5), rel=0.15)
    # the frame-to-frame part is counted apart; an edge not measured on some samples uses the others
    assert roughness(q, smooth + rough, np.full((4, 2), 1e-5)) == pytest.approx(np.sqrt(rho ** 2 - 1e-10))
    gaps = smooth + rough
    gaps[::2, 1, 0] = np.nan
    assert roughness(q, gaps)[1, 0] == pytest.approx(2e-5, rel=0.2)
    assert roughness(q[:8], smooth[:8] + rough[:8]).max() == 0.0  # too few samples: unknown


def test_a_plateau_at_the_trackers_roughness_is_settled():
    # Noise-free, zero residuals: the frame-to-frame floor is ~0 and the fit floor 0, but the lines jump
    # by rho = 2e-5 between poses: s and s* each carry it, floor sqrt(2 x 8) rho = 8e-5.
    rho = 2e-5
    floor = 4.0 * rho
    t = np.arange(0.0, 6.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0))
    outs = _rough_run(mon, floor + 0.5 * np.exp(-4.0 * t), rho, drift=2.5e-4)
    states = [o.state for o in outs]
    assert ServoState.STALLED not in states and outs[-1].state == ServoState.SETTLED
    assert mon.floor == pytest.approx(floor, rel=0.25)
    assert "tracker's roughness" in outs[-1].reason
    # the same trace without the roughness term stalls: it is what explains the level
    mon0 = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0, roughness_share=0.0))
    assert _rough_run(mon0, floor + 0.5 * np.exp(-4.0 * t), rho, drift=2.5e-4)[-1].state == ServoState.STALLED
    assert mon0.floor < 0.15 * floor  # the frame-to-frame part: the slow motion


def test_a_plateau_five_times_above_the_roughness_is_stalled():
    rho = 2e-5
    t = np.arange(0.0, 6.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0))
    outs = _rough_run(mon, 5.0 * 4.0 * rho + 0.5 * np.exp(-4.0 * t), rho, drift=2.5e-4)
    assert outs[-1].state == ServoState.STALLED
    assert mon.floor == pytest.approx(4.0 * rho, rel=0.25)
    assert "edges furthest above their noise" in outs[-1].reason


def test_motion_alone_is_not_roughness():
    # Smooth lines moving by ~2e-3 over the two windows (a spread of c_n far above the 1e-5 per edge that
    # would explain the level): a plateau at 8e-5 stalls.
    t = np.arange(0.0, 6.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0))
    outs = _rough_run(mon, 8e-5 + 0.5 * np.exp(-4.0 * t), 0.0, drift=1e-3)
    assert outs[-1].state == ServoState.STALLED
    assert mon.rough is not None and mon.rough.max() < 1e-6


def test_roughness_does_not_explain_a_dithering_robot():
    # The same plateau at the roughness floor, but the law still asks for 0.03 mm of correction (3 x
    # still_step 1e-5 m): the lines' jumps move the robot, it is not still at a floor: stalled. At
    # 1.5 x still_step the roughness counts half.
    rho, t = 2e-5, np.arange(0.0, 6.0, DT)
    errors = 4.0 * rho + 0.5 * np.exp(-4.0 * t)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0))
    assert _rough_run(mon, errors, rho, drift=2.5e-4, step=3e-5)[-1].state == ServoState.STALLED
    assert mon.still == 0.0 and mon.rough is not None and mon.rough.max() == 0.0
    half = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=10.0))
    _rough_run(half, errors, rho, drift=2.5e-4, step=1.5e-5)
    assert half.still == pytest.approx(0.5)
    assert half.floor == pytest.approx(0.5 * 4.0 * rho, rel=0.3)


def test_roughness_share_must_be_in_unit_interval():
    with pytest.raises(ValueError, match="roughness_share"):
        OutcomeConfig(roughness_share=1.5)


def test_a_robot_that_does_not_follow_the_law_is_not_called_stalled():
    # The same plateau as a stall, but the joints do not move while the law asks for 0.1 rad/s (the
    # robot refusing late commands): ||e_c|| is flat because nothing moved, not a stall of the law.
    t = np.arange(0.0, 5.0, DT)
    mon = OutcomeMonitor(PARAMS, OutcomeConfig(stall_hold=0.5))
    outs = [mon.update(tk, _out(1e-3), q=ME.q, n_c=ME.n_c, n_p=ME.n_p, residual=np.zeros((4, 2)),
                       num_samples=np.full((4, 2), 64)) for tk in t]
    assert {o.state for o in outs} == {ServoState.SERVOING} and not mon.holding
    assert mon.following == 0.0
    assert "the joints moved 0 % of the path the commands asked for" in outs[-1].reason, outs[-1].reason
    # once it follows again the plateau is the law's: stalled, then held
    again = _stall_then(mon, t[-1] + DT, [1e-3] * 1000)
    assert ServoState.STALLED in {o.state for o in again} and mon.holding
    assert mon.following >= MIN_FOLLOWING  # named once the last window is mostly the robot following


def test_following_is_the_measured_over_the_commanded_joint_path():
    times = np.array([0.0, 0.1, 0.2, 0.3])
    qdot_sum = np.full(4, 0.4)  # 0.1 rad/s on each of 4 joints
    moved = [ME.q + 0.1 * tk for tk in times]
    assert following(times, moved, qdot_sum) == pytest.approx(1.0)
    # commands acting 20 ms of each 100 ms between sparse edges (a robot refusing stale commands)
    part = [ME.q + 0.002 * k for k in range(4)]
    assert following(times, part, qdot_sum) == pytest.approx(0.2)
    assert following(times, part, qdot_sum) < MIN_FOLLOWING
    assert following(times, [ME.q] * 4, np.zeros(4)) == 1.0  # nothing asked: nothing to follow
    assert following(times, [None] * 4, qdot_sum) == 1.0  # joints unknown

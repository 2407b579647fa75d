"""Leg-edge tracker benchmark (issue 4): accuracy against the renderer's truth, time per frame, assignment.

    .venv/bin/python benchmarks/vision.py            # full run (a few minutes on a shared 2-core machine)
    .venv/bin/python benchmarks/vision.py --quick    # fewer poses and frames

One file of about 450 lines on purpose: its parts share the renders, the trackers and the tables.

1. Accuracy: random poses of the nominal workspace (leg axes >= 0.1 m from the camera centre,
   seeded), rendered 640 x 480 with no noise and with Gaussian noise sigma = 8 grey levels. Per
   pose the tracker starts from the prediction (the model's edges at the joints, pose by the FGM
   from the start pose), then tracks 4 more renders of the same pose (fresh noise). Line error:
   distance of the true edge from the fitted line over the visible segment, RMS over the segment
   (renderer ground truth); the table gives the RMS over edges of that per-edge RMS, its 95th
   percentile and the largest distance anywhere.
2. Trajectories: the seed's two scenarios, poses interpolated linearly from params.start_pose to
   params.scenarios['rotation'] and ['general'], tracked frame to frame with the prediction from
   the joints (warm-started FGM, as in the vision node). Counts edges assigned to the wrong leg or
   to the twin leg (nearer another silhouette than their own) and visible edges reported invalid.
3. Time: tracker.track() alone (one thread: cv2.setNumThreads(1); the moving-edges pass is a
   compiled numba kernel, par4_vision.kernels, single-threaded), per frame while tracking, and the
   (re)initialisation frames; the prediction
   (FGM + model edges) separately. Wall-clock (perf_counter) and CPU time of the thread
   (thread_time: excludes the time the thread waits for a core); the machine is shared with
   other work: see the load average in the JSON.
4. Robustness (no target): the general trajectory with blur, gain/offset, flicker, the renderer's
   moving distractor bar and stronger noise.
5. Refinement (``TrackerConfig.refine``, :mod:`par4_vision.refine`): the same renders tracked with
   and without the coverage refinement, noise-free, sigma 2 and 8, Gaussian blur 1 px, and the
   cylinders' shading without a flat rim (silhouette grey 120, +100 at the middle: the edge profile
   is no longer a step); line error RMS, p95, max, mean signed offset (outward +), invalid visible
   edges, and the thread CPU time of ``track()`` per frame. ``--only-refine`` runs this part alone.
6. Start-up: in fresh processes, the Tracker constructor (it compiles, or loads from numba's
   cache, the kernels) and the first track() call, with an empty cache (``NUMBA_CACHE_DIR`` = a
   new directory) and again with that cache filled.

Writes benchmarks/results/vision.json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numba
import numpy as np
from fresh_start import startup_runs

from par4_description.geometry import igm, random_poses
from par4_description.params import default_params_path, load_params
from par4_sim.image_options import ImageOptions
from par4_sim.render import Renderer, RenderOptions
from par4_sim.scene import Appearance
from par4_vision.config import TrackerConfig
from par4_vision.edges import segment_line_error
from par4_vision.evaluation import all_leg_edges, score_edges
from par4_vision.prediction import PosePredictor, predict_from_joints
from par4_vision.tracker import Tracker

RESULTS = Path(__file__).resolve().parent / "results" / "vision.json"
NOISE_LEVELS = (0.0, 8.0)


def _cpu_model() -> str:
    """The CPU model as ``lscpu`` prints it ("Model name"), from /proc/cpuinfo; "" when unknown."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def _clock_mhz() -> list[float]:
    """Each core's clock [MHz] from /proc/cpuinfo."""
    try:
        return [float(ln.split(":", 1)[1]) for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.lower().startswith("cpu mhz")]  # fmt: skip
    except (OSError, ValueError):
        return []


def _stats_ms(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples) * 1e3
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "median": float(np.median(a)),
        "mean": float(a.mean()),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }


def _line_stats(rms: list[float], mx: list[float]) -> dict[str, float]:
    r = np.asarray(rms)
    if r.size == 0:
        return {"edges": 0}
    return {
        "edges": int(r.size),
        "rms_px": float(np.sqrt(np.mean(r * r))),
        "p95_px": float(np.percentile(r, 95)),
        "worst_edge_rms_px": float(r.max()),
        "max_px": float(np.max(mx)),
    }


def accuracy(params, n_poses: int, repeats: int, seed: int) -> dict:
    """Section 1: random poses, init then tracking on fresh renders of the same pose."""
    poses = random_poses(params, n_poses, np.random.default_rng(seed), min_axis_distance=0.1)
    out = {}
    for noise in NOISE_LEVELS:
        renderer = Renderer(params, RenderOptions(noise_sigma=noise, seed=seed + 1))
        init_rms, init_max, trk_rms, trk_max = [], [], [], []
        t_init, t_track, c_init, c_track = [], [], [], []
        visible = valid_init = valid_trk = visible_trk = wrong = 0
        for X in poses:
            q = igm(params.robot, X)
            pred = predict_from_joints(params, q)
            tracker = Tracker(params.camera.K, params.camera.width, params.camera.height)
            all_edges = all_leg_edges(params, q, X)
            for k in range(repeats + 1):
                res = renderer.render(q, X)
                c0, t0 = time.thread_time(), time.perf_counter()
                es = tracker.track(res.image, pred)
                dt, dc = time.perf_counter() - t0, time.thread_time() - c0
                sc = score_edges(es, res.edges_pixel, res.segments, res.visible, all_edges)
                wrong += int(sc.wrong.sum())
                ok = sc.scored & ~sc.wrong
                if k == 0:
                    t_init.append(dt)
                    c_init.append(dc)
                    visible += int(res.visible.sum())
                    valid_init += int(sc.scored.sum())
                    init_rms += list(sc.rms[ok])
                    init_max += list(sc.max[ok])
                else:
                    t_track.append(dt)
                    c_track.append(dc)
                    visible_trk += int(res.visible.sum())
                    valid_trk += int(sc.scored.sum())
                    trk_rms += list(sc.rms[ok])
                    trk_max += list(sc.max[ok])
        out[f"noise_{noise:g}"] = {
            "noise_sigma": noise,
            "poses": len(poses),
            "init": {**_line_stats(init_rms, init_max), "visible": visible, "valid": valid_init},
            "tracking": {**_line_stats(trk_rms, trk_max), "visible": visible_trk, "valid": valid_trk},
            "wrong_assignments": wrong,
            "time_init_ms": _stats_ms(t_init),
            "time_track_ms": _stats_ms(t_track),
            "cpu_init_ms": _stats_ms(c_init),
            "cpu_track_ms": _stats_ms(c_track),
        }
    return out


def trajectories(params, frames: int, seed: int) -> dict:
    """Section 2: the seed's scenarios tracked frame to frame with the node's prediction."""
    out = {}
    start = np.asarray(params.start_pose, dtype=float)
    for name in ("rotation", "general"):
        goal = np.asarray(params.scenarios[name], dtype=float)
        s = np.linspace(0.0, 1.0, frames)
        poses = start[None, :] + s[:, None] * (goal - start)[None, :]
        for noise in NOISE_LEVELS:
            renderer = Renderer(params, RenderOptions(noise_sigma=noise, seed=seed + 2))
            tracker = Tracker(params.camera.K, params.camera.width, params.camera.height)
            predictor = PosePredictor(params)
            rms, mx, t_track, t_init, t_pred, c_track, c_init = [], [], [], [], [], [], []
            wrong = invalid_visible = scored = visible = reinit = 0
            for X in poses:
                q = igm(params.robot, X)
                res = renderer.render(q, X)
                t0 = time.perf_counter()
                pred = predictor.predict(q)
                t1, c1 = time.perf_counter(), time.thread_time()
                es = tracker.track(res.image, pred)
                t2, c2 = time.perf_counter(), time.thread_time()
                t_pred.append(t1 - t0)
                (t_init if es.initialised.any() else t_track).append(t2 - t1)
                (c_init if es.initialised.any() else c_track).append(c2 - c1)
                reinit += int(es.initialised.sum())
                sc = score_edges(es, res.edges_pixel, res.segments, res.visible, all_leg_edges(params, q, X))
                wrong += int(sc.wrong.sum())
                ok = sc.scored & ~sc.wrong
                rms += list(sc.rms[ok])
                mx += list(sc.max[ok])
                scored += int(sc.scored.sum())
                visible += int(res.visible.sum())
                invalid_visible += int((res.visible & ~es.valid).sum())
            out[f"{name}_noise_{noise:g}"] = {
                "scenario": name,
                "noise_sigma": noise,
                "frames": frames,
                "edges_visible": visible,
                "edges_valid_and_visible": scored,
                "visible_but_invalid": invalid_visible,
                "wrong_assignments": wrong,
                "leg_initialisations": reinit,
                **_line_stats(rms, mx),
                "time_track_ms": _stats_ms(t_track),
                "time_init_ms": _stats_ms(t_init),
                "time_prediction_ms": _stats_ms(t_pred),
                "cpu_track_ms": _stats_ms(c_track),
                "cpu_init_ms": _stats_ms(c_init),
            }
    return out


DEGRADATIONS = {
    "blur 1 px + noise 4": RenderOptions(blur_sigma=1.0, noise_sigma=4.0),
    "blur 2 px": RenderOptions(blur_sigma=2.0),
    "gain 0.6, offset 20, noise 8": RenderOptions(gain=0.6, offset=20.0, noise_sigma=8.0),
    "flicker 30 %, noise 8": RenderOptions(flicker_amplitude=0.3, flicker_period=0.5, noise_sigma=8.0),
    "moving distractor bar, noise 8": RenderOptions(distractor=True, noise_sigma=8.0),
    "noise 16": RenderOptions(noise_sigma=16.0),
}


def robustness(params, frames: int, seed: int) -> dict:
    """Section 4 (beyond the targets): the general trajectory under the renderer's other degradations."""
    out = {}
    start = np.asarray(params.start_pose, dtype=float)
    goal = np.asarray(params.scenarios["general"], dtype=float)
    for name, options in DEGRADATIONS.items():
        options.seed = seed + 3
        renderer = Renderer(params, options)
        tracker = Tracker(params.camera.K, params.camera.width, params.camera.height)
        predictor = PosePredictor(params)
        rms, mx = [], []
        wrong = invalid_visible = visible = 0
        for k, s in enumerate(np.linspace(0.0, 1.0, frames)):
            X = start + s * (goal - start)
            q = igm(params.robot, X)
            res = renderer.render(q, X, t=0.02 * k)
            es = tracker.track(res.image, predictor.predict(q))
            sc = score_edges(es, res.edges_pixel, res.segments, res.visible, all_leg_edges(params, q, X))
            ok = sc.scored & ~sc.wrong
            rms += list(sc.rms[ok])
            mx += list(sc.max[ok])
            wrong += int(sc.wrong.sum())
            visible += int(res.visible.sum())
            invalid_visible += int((res.visible & ~es.valid).sum())
        out[name] = {
            "frames": frames,
            "edges_visible": visible,
            "visible_but_invalid": invalid_visible,
            "wrong_assignments": wrong,
            **_line_stats(rms, mx),
        }
    return out


REFINE_CASES = {
    "noise-free": (RenderOptions(), None),
    "noise 2": (RenderOptions(noise_sigma=2.0), None),
    "noise 8": (RenderOptions(noise_sigma=8.0), None),
    "blur 1 px + noise 2": (RenderOptions(blur_sigma=1.0, noise_sigma=2.0), None),
    "shading without rim + noise 2": (RenderOptions(noise_sigma=2.0),
                                      Appearance(rim=0.0, leg_edge=120.0, leg_amp=100.0)),
}


def refine_comparison(params, n_poses: int, seed: int) -> dict:
    """Section 5: the same renders tracked without and with the coverage refinement."""
    poses = random_poses(params, n_poses, np.random.default_rng(seed + 5), min_axis_distance=0.1)
    out: dict = {}
    for case, (options, appearance) in REFINE_CASES.items():
        options.seed = seed + 6
        renderer = Renderer(params, options, appearance)
        trackers = {name: Tracker(params.camera.K, params.camera.width, params.camera.height,
                                  TrackerConfig(refine=name == "refine")) for name in ("passes", "refine")}  # fmt: skip
        rms: dict = {k: [] for k in trackers}
        mx: dict = {k: [] for k in trackers}
        offset: dict = {k: [] for k in trackers}
        invalid = dict.fromkeys(trackers, 0)
        cpu: dict = {k: [] for k in trackers}
        for X in poses:
            q = igm(params.robot, X)
            pred = predict_from_joints(params, q)
            frames = [renderer.render(q, X) for _ in range(3)]  # initialise, then track two more
            for name, tracker in trackers.items():
                tracker.reset()
                for k, res in enumerate(frames):
                    c0 = time.thread_time()
                    es = tracker.track(res.image, pred)
                    if k:
                        cpu[name].append(time.thread_time() - c0)
                for i in range(4):
                    for j in range(2):
                        if not res.visible[i, j]:
                            continue
                        if not es.valid[i, j]:
                            invalid[name] += 1
                            continue
                        line = es.normal_pixel[i, j] / np.hypot(*es.normal_pixel[i, j, :2])
                        seg = res.segments[i, j]
                        r, m = segment_line_error(line, seg)
                        rms[name].append(r)
                        mx[name].append(m)
                        pts = np.linspace(seg[0], seg[1], 11)
                        offset[name].append(-float(np.mean(pts @ line[:2] + line[2])))
        out[case] = {name: {**_line_stats(rms[name], mx[name]), "mean_offset_px": float(np.mean(offset[name])),
                            "visible_but_invalid": invalid[name], "cpu_track_ms": _stats_ms(cpu[name])}
                     for name in trackers}  # fmt: skip
    return out


_RIMLESS = Appearance(rim=0.0, leg_edge=120.0, leg_amp=100.0)  # shading without a flat rim
_LENS = {"camera.distortion": [-0.05, 0.0, 0.0, 0.0, 0.0]}


def _harder_cases() -> dict:
    """Section 6's images: name -> (RenderOptions, Appearance or None, ImageOptions or None, model overrides)."""
    n2 = {"noise_sigma": 2.0}
    return {
        "noise-free": (RenderOptions(), None, None, None),
        "noise 2": (RenderOptions(**n2), None, None, None),
        "noise 8": (RenderOptions(noise_sigma=8.0), None, None, None),
        "blur 1 px": (RenderOptions(blur_sigma=1.0, **n2), None, None, None),
        "shading 0.6": (RenderOptions(**n2), None, ImageOptions(shading=0.6), None),
        "shading 0.6, light 30 deg": (RenderOptions(**n2), None, ImageOptions(shading=0.6, light_angle=30.0), None),
        "blur 1 px + shading 0.6": (RenderOptions(blur_sigma=1.0, **n2), None, ImageOptions(shading=0.6), None),
        "shading without rim": (RenderOptions(**n2), _RIMLESS, None, None),
        "blur 1 px + shading without rim": (RenderOptions(blur_sigma=1.0, **n2), _RIMLESS, None, None),
        "textured background": (RenderOptions(**n2), None,
                                ImageOptions(background_texture=8.0, background_gradient=40.0), None),  # fmt: skip
        "lens k1 -0.05": (RenderOptions(**n2), None, None, _LENS),
        "occluder disc 40 px": (RenderOptions(**n2), None, "occluder", None),
    }


def _occluder_on_a_leg(res_free, rng: np.random.Generator) -> ImageOptions:
    """A 40 px disc over part of a visible edge of this render (centre 0-15 px off the edge's middle)."""
    vis = np.argwhere(res_free.visible)
    i, j = vis[rng.integers(len(vis))] if len(vis) else (0, 0)
    seg = res_free.segments[i, j]
    c = seg[0] + rng.uniform(0.3, 0.7) * (seg[1] - seg[0]) + rng.uniform(-15.0, 15.0, 2)
    return ImageOptions(occluder="disc", occluder_center=(float(c[0]), float(c[1])), occluder_size=(40.0, 40.0))


def harder_images(params, n_poses: int, seed: int, configs: dict | None = None, only: list[str] | None = None) -> dict:
    """Section 6: the harder-image options at noise sigma 2 (and the plain images, sigma 0 and 8), random
    poses, each initialised then tracked on two more frames; line error on the visible segment, mean
    signed offset (outward +), visible edges invalid, valid edges beyond 0.3 px (an occluded edge must
    be within 0.3 px or invalid), wrong leg, track() thread CPU per frame."""
    configs = configs or {"tracker": TrackerConfig()}
    poses = random_poses(params, n_poses, np.random.default_rng(seed + 7), min_axis_distance=0.1)
    out: dict = {}
    for case, (options, appearance, image, overrides) in _harder_cases().items():
        if only and case not in only:
            continue
        p = load_params(default_params_path(), overrides=overrides) if overrides else params
        options.seed = seed + 8
        occluder = image == "occluder"
        renderer = Renderer(p, options, appearance, None if occluder else image)
        D = p.camera.distortion if p.camera.has_distortion else None
        trackers = {n: Tracker(p.camera.K, p.camera.width, p.camera.height, c, distortion=D)
                    for n, c in configs.items()}  # fmt: skip
        acc = {n: {"rms": [], "max": [], "offset": [], "invalid": 0, "beyond": 0, "wrong": 0, "cpu": [], "visible": 0}
               for n in trackers}  # fmt: skip
        rng = np.random.default_rng(seed + 9)
        for X in poses:
            q = igm(p.robot, X)
            pred = predict_from_joints(p, q)
            if occluder:
                opts = _occluder_on_a_leg(renderer.render(q, X), rng)
                frames = [Renderer(p, options, appearance, opts).render(q, X) for _ in range(3)]
            else:
                frames = [renderer.render(q, X) for _ in range(3)]
            all_edges = all_leg_edges(p, q, X)
            for name, tracker in trackers.items():
                a = acc[name]
                tracker.reset()
                for k, res in enumerate(frames):
                    c0 = time.thread_time()
                    es = tracker.track(res.image, pred)
                    if k:
                        a["cpu"].append(time.thread_time() - c0)
                sc = score_edges(es, res.edges_pixel, res.segments, res.visible, all_edges)
                a["wrong"] += int(sc.wrong.sum())
                a["visible"] += int(res.visible.sum())
                a["invalid"] += int((res.visible & ~es.valid).sum())
                for i, j in np.argwhere(sc.scored & ~sc.wrong):
                    line = es.normal_pixel[i, j] / np.hypot(*es.normal_pixel[i, j, :2])
                    seg = res.segments[i, j]
                    a["rms"].append(float(sc.rms[i, j]))
                    a["max"].append(float(sc.max[i, j]))
                    a["beyond"] += int(sc.max[i, j] > 0.3)
                    pts = np.linspace(seg[0], seg[1], 11)
                    a["offset"].append(-float(np.mean(pts @ line[:2] + line[2])))
        out[case] = {n: {**_line_stats(a["rms"], a["max"]), "mean_offset_px": float(np.mean(a["offset"])),
                         "edges_visible": a["visible"], "visible_but_invalid": a["invalid"],
                         "valid_beyond_0.3_px": a["beyond"], "wrong_assignments": a["wrong"],
                         "cpu_track_ms": _stats_ms(a["cpu"])} for n, a in acc.items()}  # fmt: skip
    return out


END_ON_BANDS = ((30.0, 40.0), (40.0, 52.0))  # visible length of an edge [px]
END_ON_AXIS = 60.0  # candidate forearms: image of the axis shorter than this [px]


def end_on(params, n_poses: int, seed: int, noises=(0.0, 2.0, 8.0)) -> dict:
    """Section 7: forearms seen nearly end-on: random poses with a forearm whose axis image is under
    END_ON_AXIS px (``n_poses`` of them), each edge of those legs binned by the length of its visible
    segment (END_ON_BANDS, the issue's "30-40 px"); its status after an initialisation and two
    tracked frames, the line error of the valid ones, wrong leg."""
    from par4_vision.edges import EdgeStatus

    rng = np.random.default_rng(seed + 10)
    cases = []
    for X in random_poses(params, 20000, rng, min_axis_distance=0.1):
        q = igm(params.robot, X)
        pred = predict_from_joints(params, q)
        length = np.linalg.norm(pred.ends[:, 1] - pred.ends[:, 0], axis=-1)
        legs = np.flatnonzero(length < END_ON_AXIS)
        if legs.size:
            cases.append((X, q, pred, legs))
        if len(cases) >= n_poses:
            break
    out: dict = {}
    for noise in noises:
        renderer = Renderer(params, RenderOptions(noise_sigma=noise, seed=seed + 11))
        acc = {b: {"rms": [], "max": [], "n": 0, "valid": 0, "wrong": 0, "statuses": {}} for b in END_ON_BANDS}
        for X, q, pred, legs in cases:
            tracker = Tracker(params.camera.K, params.camera.width, params.camera.height)
            for _ in range(3):
                res = renderer.render(q, X)
                es = tracker.track(res.image, pred)
            sc = score_edges(es, res.edges_pixel, res.segments, res.visible, all_leg_edges(params, q, X))
            seg = np.linalg.norm(res.segments[:, :, 1] - res.segments[:, :, 0], axis=-1)
            for i in legs:
                for j in range(2):
                    band = [b for b in END_ON_BANDS if res.visible[i, j] and b[0] <= seg[i, j] < b[1]]
                    if not band:
                        continue
                    a = acc[band[0]]
                    a["n"] += 1
                    name = EdgeStatus(int(es.status[i, j])).name.lower()
                    a["statuses"][name] = a["statuses"].get(name, 0) + 1
                    a["wrong"] += int(sc.wrong[i, j])
                    if sc.scored[i, j] and not sc.wrong[i, j]:
                        a["valid"] += 1
                        a["rms"].append(float(sc.rms[i, j]))
                        a["max"].append(float(sc.max[i, j]))
        for b, a in acc.items():
            out[f"{b[0]:g}-{b[1]:g} px, noise {noise:g}"] = {
                "band_px": list(b), "noise_sigma": noise, "poses": len(cases), "edges_visible": a["n"],
                "valid": a["valid"], "statuses": a["statuses"], "wrong_assignments": a["wrong"],
                "beyond_0.3_px": int(np.sum(np.asarray(a["max"]) > 0.3)), **_line_stats(a["rms"], a["max"]),
            }
    return out


_STARTUP = """
import json, time
import numpy as np
from par4_description import igm, load_params
from par4_sim.render import Renderer
from par4_vision.prediction import predict_from_joints
p = load_params()
q = igm(p.robot, p.start_pose)
image = Renderer(p).render(q, p.start_pose).image
pred = predict_from_joints(p, q)
t0 = time.perf_counter()
from par4_vision.tracker import Tracker
t1 = time.perf_counter()
tracker = Tracker(p.camera.K, p.camera.width, p.camera.height)
t2 = time.perf_counter()
tracker.track(image, pred)
t3 = time.perf_counter()
tracker.track(image, pred)
t4 = time.perf_counter()
print(json.dumps({"import_ms": 1e3 * (t1 - t0), "constructor_ms": 1e3 * (t2 - t1),
                  "first_track_ms": 1e3 * (t3 - t2), "second_track_ms": 1e3 * (t4 - t3)}))
"""


def startup() -> dict:
    """Section 5: import, constructor (kernels compiled or loaded) and first track() in fresh processes."""
    return {"load_average": list(os.getloadavg()), **startup_runs(_STARTUP)}


def table(results: dict) -> str:
    lines = [
        "| run | noise | edges (valid/visible) | line RMS [px] | p95 [px] | max [px] | wrong leg "
        "| track ms med/p95 (CPU med) | init ms med |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results["accuracy"].values():
        for phase in ("init", "tracking"):
            p = r[phase]
            t = r["time_track_ms"] if phase == "tracking" else r["time_init_ms"]
            ct = r["cpu_track_ms"]
            tm = f"{t['median']:.3f}/{t['p95']:.3f} ({ct['median']:.3f})" if phase == "tracking" else "-"
            ti = f"{r['time_init_ms']['median']:.2f}" if phase == "init" else "-"
            lines.append(
                f"| random poses, {phase} | {r['noise_sigma']:g} | {p['valid']}/{p['visible']} | {p['rms_px']:.3f} | "
                f"{p['p95_px']:.3f} | {p['max_px']:.3f} | {r['wrong_assignments'] if phase == 'init' else ''} | "
                f"{tm} | {ti} |"
            )
    for r in results["trajectories"].values():
        t, ti = r["time_track_ms"], r["time_init_ms"]
        init = f"{ti['median']:.2f}" if ti.get("n") else "-"
        lines.append(
            f"| {r['scenario']} trajectory ({r['frames']} frames) | {r['noise_sigma']:g} | "
            f"{r['edges_valid_and_visible']}/{r['edges_visible']} | {r['rms_px']:.3f} | {r['p95_px']:.3f} | "
            f"{r['max_px']:.3f} | {r['wrong_assignments']} | {t['median']:.3f}/{t['p95']:.3f} "
            f"({r['cpu_track_ms']['median']:.3f}) | {init} |"
        )
    if results.get("robustness"):
        lines += [
            "",
            "| general trajectory, degraded image | edges invalid/visible | line RMS [px] | p95 [px] | max [px] "
            "| wrong leg |",
            "|---|---|---|---|---|---|",
        ]
        for name, r in results["robustness"].items():
            lines.append(
                f"| {name} | {r['visible_but_invalid']}/{r['edges_visible']} | {r['rms_px']:.3f} | "
                f"{r['p95_px']:.3f} | {r['max_px']:.3f} | {r['wrong_assignments']} |"
            )
    if results.get("refine"):
        lines += [
            "",
            "| image | tracker | line RMS [px] | p95 [px] | max [px] | mean offset (outward +) [px] "
            "| visible invalid | track CPU ms med |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for case, by in results["refine"].items():
            for name, r in by.items():
                lines.append(
                    f"| {case} | {name} | {r['rms_px']:.4f} | {r['p95_px']:.4f} | {r['max_px']:.3f} | "
                    f"{r['mean_offset_px']:+.4f} | {r['visible_but_invalid']} | {r['cpu_track_ms']['median']:.3f} |"
                )
    if results.get("harder"):
        lines += [
            "",
            "| image (noise 2 unless said) | tracker | line RMS [px] | p95 [px] | max [px] "
            "| mean offset (outward +) [px] | visible invalid | valid beyond 0.3 px | wrong leg | track CPU ms med |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for case, by in results["harder"].items():
            for name, r in by.items():
                if not r.get("edges"):
                    lines.append(f"| {case} | {name} | - | - | - | - | {r['visible_but_invalid']}/{r['edges_visible']} "
                                 f"| - | {r['wrong_assignments']} | - |")  # fmt: skip
                    continue
                lines.append(
                    f"| {case} | {name} | {r['rms_px']:.4f} | {r['p95_px']:.4f} | {r['max_px']:.3f} | "
                    f"{r['mean_offset_px']:+.4f} | {r['visible_but_invalid']}/{r['edges_visible']} | "
                    f"{r['valid_beyond_0.3_px']} | {r['wrong_assignments']} | {r['cpu_track_ms']['median']:.3f} |"
                )
    if results.get("end_on"):
        lines += [
            "",
            "| visible edge length, noise | edges | valid | statuses | line RMS [px] | max [px] "
            "| valid beyond 0.3 px | wrong leg |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, r in results["end_on"].items():
            st = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items()))
            rms = f"{r['rms_px']:.3f} | {r['max_px']:.3f}" if r.get("edges") else "- | -"
            lines.append(f"| {name} | {r['edges_visible']} | {r['valid']} | {st} | {rms} | {r['beyond_0.3_px']} "
                         f"| {r['wrong_assignments']} |")  # fmt: skip
    if results.get("startup"):
        lines += [
            "",
            "| start-up (fresh process) | import ms | Tracker() ms | first track ms | second track ms |",
            "|---|---|---|---|---|",
        ]
        for name, r in results["startup"].items():
            if isinstance(r, dict):
                lines.append(
                    f"| {name} | {r['import_ms']:.0f} | {r['constructor_ms']:.0f} | {r['first_track_ms']:.1f} | "
                    f"{r['second_track_ms']:.2f} |"
                )
    return "\n".join(lines)


def _configs(variants: list[str]) -> dict:
    """``--variant`` strings -> {name: TrackerConfig}, the default tracker first."""
    out = {"tracker": TrackerConfig()}
    for v in variants:
        kw = {}
        for item in v.split(","):
            k, val = item.split("=", 1)
            kw[k.strip()] = {"true": True, "false": False}.get(val.strip().lower())
            if kw[k.strip()] is None:
                kw[k.strip()] = float(val) if "." in val else int(val)
        out[v] = TrackerConfig(**kw)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="20 poses, 60 frames per trajectory")
    ap.add_argument("--poses", type=int, default=100)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--only-refine", action="store_true", help="only section 5 (refinement), --poses poses")
    ap.add_argument("--only-harder", action="store_true",
                    help="only section 6 (harder images), --poses poses; writes results/vision_harder.json")
    ap.add_argument("--only-end-on", type=int, default=0, metavar="N",
                    help="only section 7 (forearms seen nearly end-on), N poses")
    ap.add_argument("--cases", nargs="+", default=None, metavar="NAME", help="section 6: only these images")
    ap.add_argument("--variant", action="append", default=[], metavar="FIELD=VALUE[,FIELD=VALUE]",
                    help="section 6: also a tracker with these TrackerConfig fields (true/false or a number)")
    args = ap.parse_args(argv)
    if args.quick:
        args.poses, args.frames = 20, 60
    cv2.setNumThreads(1)
    params = load_params(default_params_path())
    t0 = time.time()
    machine = {"cpu_model": _cpu_model(), "cores": os.cpu_count(), "clock_mhz": _clock_mhz(),
               "load_average_start": list(os.getloadavg())}  # fmt: skip
    if args.only_end_on:
        results = {"benchmark": "vision, legs seen nearly end-on", "accuracy": {}, "trajectories": {},
                   "end_on": end_on(params, args.only_end_on, args.seed), "machine": machine}
        results["duration_s"] = time.time() - t0
        md = table(results)
        print(md)
        out = args.out.with_name("vision_end_on.json") if args.out == RESULTS else args.out
        out.write_text(json.dumps({**results, "table": md}, indent=2) + "\n", encoding="utf-8")
        print(f"\nwrote {out}")
        return 0
    if args.only_harder:
        results = {"benchmark": "vision, harder images", "accuracy": {}, "trajectories": {},
                   "harder": harder_images(params, args.poses, args.seed, _configs(args.variant), args.cases),
                   "machine": machine}  # fmt: skip
        results["machine"]["load_average_end"] = list(os.getloadavg())
        results["duration_s"] = time.time() - t0
        md = table(results)
        print(md)
        out = args.out.with_name("vision_harder.json") if args.out == RESULTS else args.out
        out.write_text(json.dumps({**results, "table": md}, indent=2) + "\n", encoding="utf-8")
        print(f"\nwrote {out}")
        return 0
    if args.only_refine:
        results = {"benchmark": "vision, refinement", "accuracy": {}, "trajectories": {},
                   "refine": refine_comparison(params, args.poses, args.seed),
                   "machine": {"cpu_model": _cpu_model(), "cores": os.cpu_count(),
                               "load_average": list(os.getloadavg())}}  # fmt: skip
        results["duration_s"] = time.time() - t0
        md = table(results)
        print(md)
        out = args.out.with_name("vision_refine.json") if args.out == RESULTS else args.out
        out.write_text(json.dumps({**results, "table": md}, indent=2) + "\n", encoding="utf-8")
        print(f"\nwrote {out}")
        return 0
    results = {
        "benchmark": "vision",
        "issue": 4,
        "image": [params.camera.width, params.camera.height],
        "targets": {"line_rms_px_no_noise": 0.1, "line_rms_px_noise_8": 0.25, "track_ms": 1.0, "wrong_assignments": 0},
        "reference": "ViSP vpMeLine on similar images: about 0.5 px RMS, 1.2 px max (issue 4, not re-measured here)",
        "accuracy": accuracy(params, args.poses, 4, args.seed),
        "trajectories": trajectories(params, args.frames, args.seed),
        "robustness": robustness(params, max(args.frames // 2, 30), args.seed),
        "refine": refine_comparison(params, max(args.poses // 4, 10), args.seed),
        "harder": harder_images(params, max(args.poses // 4, 10), args.seed),
        "end_on": end_on(params, max(args.poses // 5, 10), args.seed),
        "startup": startup(),
        "machine": {
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "numba": numba.__version__,
            "opencv": cv2.__version__,
            "cpu": platform.processor() or platform.machine(),
            "cpu_model": _cpu_model(),
            "cores": os.cpu_count(),
            "load_average": list(os.getloadavg()),
            "cv2_threads": cv2.getNumThreads(),
        },
    }
    results["duration_s"] = time.time() - t0
    md = table(results)
    print(md)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**results, "table": md}, indent=2) + "\n", encoding="utf-8")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`par4 render`: one simulated camera image (PNG) and the ground-truth edges of its observed legs (JSON)."""

from __future__ import annotations

import argparse
import sys

# --flag: ImageOptions field (par4_sim.image_options; the sim_node parameter of the same name)
IMAGE_FLAGS = {
    "shading": "shading", "light_angle": "light_angle", "texture": "background_texture",
    "texture_scale": "background_texture_scale", "gradient": "background_gradient",
    "gradient_angle": "background_gradient_angle", "motion_blur": "motion_blur_exposure",
    "motion_samples": "motion_blur_samples", "drift_gain": "lighting_drift_gain",
    "drift_offset": "lighting_drift_offset", "drift_period": "lighting_drift_period", "occluder": "occluder",
    "occluder_center": "occluder_center", "occluder_size": "occluder_size", "occluder_angle": "occluder_angle",
    "occluder_grey": "occluder_grey",
}  # fmt: skip


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "render",
        help="render the simulated camera image of a pose (PNG) and its ground-truth leg edges (JSON)",
        description="Render what the simulator's camera sees at a pose (--pose) or at joint values (--joints, "
        "the pose then comes from the forward geometric model), with optional degradations. Writes the "
        "image and a JSON file with the true edge normals (pixel and camera frame, model.md conventions), "
        "the visible segments and visibility of the eight edges of the observed legs.",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--pose", nargs=4, type=float, metavar=("X", "Y", "Z", "THETA_DEG"),
                       help="pose of C4: x y z [m] theta [deg] (default: the file's start_pose)")  # fmt: skip
    where.add_argument("--joints", nargs=4, type=float, metavar=("Q1", "Q2", "Q3", "Q4"), help="joint angles [deg]")
    where.add_argument("--scenario", help="a scenario of the parameter file (e.g. general, rotation)")
    p.add_argument("--output", "-o", default="par4_render.png", help="PNG file to write (default par4_render.png)")
    p.add_argument("--edges", default=None, help="JSON file for the edges (default: the PNG name with .json)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="Gaussian noise sigma [grey levels]")
    p.add_argument("--blur", type=float, default=0.0, metavar="SIGMA", help="Gaussian blur sigma [px]")
    p.add_argument("--gain", type=float, default=1.0, help="illumination gain (default 1)")
    p.add_argument("--offset", type=float, default=0.0, help="illumination offset [grey levels]")
    p.add_argument("--distractor", action="store_true", help="draw the moving distractor (at --time)")
    p.add_argument("--time", type=float, default=0.0, metavar="S",
                   help="time [s] of the frame: distractor, flicker, lighting drift (default 0)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="noise and background texture seed (default 0)")
    h = p.add_argument_group("harder images (par4_sim.image_options; all off by default)")
    h.add_argument("--shading", type=float, metavar="S", help="Lambertian shading across the cylinders, 0-1")
    h.add_argument("--light-angle", type=float, metavar="DEG", help="light angle from the line of sight [deg]")
    h.add_argument("--texture", type=float, metavar="SIGMA", help="background texture std [grey levels]")
    h.add_argument("--texture-scale", type=float, metavar="PX", help="background texture feature size [px]")
    h.add_argument("--gradient", type=float, metavar="GREY", help="extra background gradient [grey levels]")
    h.add_argument("--gradient-angle", type=float, metavar="DEG", help="its direction (0: left to right) [deg]")
    h.add_argument("--motion-blur", type=float, metavar="S", help="exposure [s] at --joint-velocities")
    h.add_argument("--motion-samples", type=int, metavar="N", help="renders averaged over the exposure (8)")
    h.add_argument("--joint-velocities", nargs=4, type=float, metavar=("QD1", "QD2", "QD3", "QD4"),
                   help="joint velocities [deg/s] for --motion-blur (default: still)")  # fmt: skip
    h.add_argument("--drift-gain", type=float, metavar="A", help="lighting drift: gain (1 + A sin(2 pi t / T))")
    h.add_argument("--drift-offset", type=float, metavar="B", help="lighting drift: offset B sin(2 pi t / T)")
    h.add_argument("--drift-period", type=float, metavar="T", help="lighting drift period [s] (60)")
    h.add_argument("--occluder", choices=("none", "disc", "rect"), help="object over the image")
    h.add_argument("--occluder-center", nargs=2, type=float, metavar=("U", "V"), help="its centre [px]")
    h.add_argument("--occluder-size", nargs=2, type=float, metavar=("W", "H"), help="its size [px] (disc: W)")
    h.add_argument("--occluder-angle", type=float, metavar="DEG", help="rect rotation [deg]")
    h.add_argument("--occluder-grey", type=float, metavar="G", help="its grey level (30)")
    p.add_argument("--params", default="", help="robot/camera parameter file (default: the packaged one)")
    p.set_defaults(func=run)


def _error(message: str) -> int:
    print(f"par4 render: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    import json
    import math
    from dataclasses import asdict
    from pathlib import Path

    import cv2
    import numpy as np

    from par4_description.geometry import FGMNotConvergedError, UnreachablePoseError, fgm, igm
    from par4_description.params import ParamError, load_params
    from par4_sim.image_options import ImageOptions, check_image_option
    from par4_sim.render import Renderer, RenderOptions

    try:
        params = load_params(args.params or None)
    except ParamError as exc:
        return _error(str(exc))
    values = [*(args.pose or []), *(args.joints or []), args.noise, args.blur, args.gain, args.offset, args.time]
    if not all(math.isfinite(v) for v in values):
        return _error("every number must be finite")
    try:
        if args.joints is not None:
            q = np.radians(np.array(args.joints, dtype=float))
            X = fgm(params.robot, q, np.asarray(params.start_pose, dtype=float))
        else:
            if args.scenario is not None:
                if args.scenario not in params.scenarios:
                    return _error(f"unknown scenario '{args.scenario}' (known: {', '.join(sorted(params.scenarios))})")
                X = np.asarray(params.scenarios[args.scenario], dtype=float)
            elif args.pose is not None:
                X = np.array([*args.pose[:3], math.radians(args.pose[3])])
            else:
                X = np.asarray(params.start_pose, dtype=float)
            q = igm(params.robot, X)
    except UnreachablePoseError as exc:
        return _error(f"pose not reachable: {exc}")
    except FGMNotConvergedError as exc:
        return _error(f"no pose for these joints: {exc}")
    image_values = {}
    for flag, field in IMAGE_FLAGS.items():
        v = getattr(args, flag)
        if v is None:
            continue
        why = check_image_option(field, v)
        if why is not None:
            return _error(f"--{flag.replace('_', '-')}: {why} (got {v!r})")
        image_values[field] = v
    qdot = None if args.joint_velocities is None else np.radians(np.array(args.joint_velocities, dtype=float))
    if qdot is not None and not np.all(np.isfinite(qdot)):
        return _error("--joint-velocities: every number must be finite")
    image = ImageOptions(**image_values, texture_seed=args.seed if args.seed >= 0 else None)
    try:
        options = RenderOptions(noise_sigma=args.noise, blur_sigma=args.blur, gain=args.gain, offset=args.offset,
                                distractor=args.distractor, seed=args.seed)  # fmt: skip
        res = Renderer(params, options, image=image).render(q, X, args.time, qdot=qdot)
    except ValueError as exc:
        return _error(str(exc))
    out = Path(args.output)
    edges_path = Path(args.edges) if args.edges else out.with_suffix(".json")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        edges_path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(out), res.image):
            return _error(f"cannot write {out} (use a .png name)")
    except OSError as exc:
        return _error(f"cannot write {out}: {exc.strerror or exc}")
    except cv2.error:
        return _error(f"cannot write {out}: unsupported image file type (use .png)")

    edges = []
    for i in range(4):
        for j in range(2):
            seg = res.segments[i, j]
            edges.append({
                "leg": i + 1, "edge": j + 1, "visible": bool(res.visible[i, j]),
                "visible_fraction": float(res.visible_fraction[i, j]),
                "normal_pixel": res.edges_pixel[i, j].tolist(), "normal_camera": res.edges_camera[i, j].tolist(),
                "segment_px": None if np.isnan(seg).any() else seg.tolist(),
            })  # fmt: skip
    doc = {
        "image": str(out),
        "width": int(res.image.shape[1]),
        "height": int(res.image.shape[0]),
        "pose": {"x": float(X[0]), "y": float(X[1]), "z": float(X[2]), "theta_deg": math.degrees(float(X[3]))},
        "joints_deg": np.degrees(q).tolist(),
        "options": {
            "noise_sigma": args.noise,
            "blur_sigma": args.blur,
            "gain": args.gain,
            "offset": args.offset,
            "distractor": bool(args.distractor),
            "time": args.time,
            "seed": args.seed,
            "image": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(image).items()},
            "joint_velocities_deg_s": None if qdot is None else list(args.joint_velocities),
        },  # fmt: skip
        "params_file": str(params.source) if params.source else None,
        "distortion": list(params.camera.distortion),
        "conventions": "model.md: p_n . (u, v, 1) = 0 for a pixel (u, v) on the edge, pixel centres at integer "
        "(u, v); the leg interior is on the negative side; edge 1 has n . n_hat > 0; leg i is its observed leg i1; "
        "with lens distortion, normals and segments are in undistorted pixel coordinates (the image shows them "
        "through the plumb_bob lens of 'distortion')",
        "edges": edges,
    }
    try:
        edges_path.write_text(json.dumps(doc, indent=2) + "\n")
    except OSError as exc:
        return _error(f"cannot write {edges_path}: {exc}")
    n_vis = int(res.visible.sum())
    print(f"wrote {out} ({res.image.shape[1]}x{res.image.shape[0]}) and {edges_path} ({n_vis}/8 edges visible)")
    return 0

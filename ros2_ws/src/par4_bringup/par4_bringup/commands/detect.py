"""`par4 detect`: find the 8 leg edges in an image file, print them as JSON (par4_vision tracker).

    par4 detect IMAGE --joints Q1 Q2 Q3 Q4          (degrees; pose by the FGM from the start pose)
    par4 detect IMAGE --pose X Y Z THETA_DEG        (metres, degrees)
    par4 detect IMAGE --pose ... --draw out.png     (also write the image with the edges drawn)

The prediction (the model's edges at the joints or pose) initialises the tracker, which then locks
onto the legs and fits their edges. Exit code 0 with the JSON on stdout (``valid`` per edge tells
whether it was found), 2 with one line on stderr for an unreadable image, bad parameters or an
unreachable pose.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from par4_bringup.commands._common import add_model_arguments, parse_overrides


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "detect",
        help="detect the 8 leg edges in an image file (PNG/PGM) and print them as JSON",
        description="Detect the leg edges of Par4 in one grey image, initialised from the model's prediction.",
    )
    p.add_argument("image", help="image file (PNG, PGM, ...; colour is converted to grey)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--joints", nargs=4, type=float, metavar=("Q1", "Q2", "Q3", "Q4"), help="joint angles [deg] (pose by the FGM)"
    )
    where.add_argument(
        "--pose", nargs=4, type=float, metavar=("X", "Y", "Z", "THETA_DEG"), help="pose of C4: x y z [m], theta [deg]"
    )
    p.add_argument("--draw", metavar="OUT.png", default=None, help="write the image with the detected edges drawn")
    add_model_arguments(p)
    p.add_argument(
        "--iterations",
        type=int,
        default=3,
        metavar="N",
        help="tracking passes on the image after the first (default 3)",
    )
    p.set_defaults(func=run)


def _error(message: str) -> int:
    print(f"par4 detect: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from par4_description import geometry
    from par4_description.params import ParamError, load_params
    from par4_vision.draw import draw_edges
    from par4_vision.prediction import predict_from_joints, predict_from_pose
    from par4_vision.tracker import Tracker

    if args.iterations < 0:
        return _error("--iterations must be >= 0")
    if args.draw is not None and not _image_writable(cv2, args.draw):
        return _error(f"--draw '{args.draw}': not an image format OpenCV writes (use .png, .jpg, .bmp, ...)")
    try:
        params = load_params(args.params, parse_overrides(args.set or []))
    except (ParamError, ValueError, OSError) as exc:
        return _error(f"bad parameters: {exc}")
    from pathlib import Path

    if not Path(args.image).is_file():
        return _error(f"no such image file '{args.image}'")
    image = cv2.imread(args.image, cv2.IMREAD_UNCHANGED)
    if image is None:
        return _error(f"cannot read image '{args.image}'")
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    cam = params.camera
    if image.shape != (cam.height, cam.width):
        return _error(f"image is {image.shape[1]} x {image.shape[0]}, the camera is {cam.width} x {cam.height}")
    try:
        if args.joints is not None:
            q = np.radians(np.array(args.joints, dtype=float))
            prediction = predict_from_joints(params, q)
        else:
            x, y, z, th = args.pose
            prediction = predict_from_pose(params, np.array([x, y, z, math.radians(th)]))
    except geometry.UnreachablePoseError as exc:
        return _error(f"unreachable pose: {exc}")
    except geometry.FGMNotConvergedError as exc:
        return _error(f"forward geometric model failed: {exc}")
    except ValueError as exc:
        return _error(f"cannot predict the edges: {exc}")
    tracker = Tracker(cam.K, cam.width, cam.height, diagnostics=args.draw is not None,
                      distortion=cam.D if cam.has_distortion else None)
    edges = tracker.track(image, prediction)
    for _ in range(args.iterations):
        edges = tracker.track(image, prediction)
    report = {
        "image": args.image,
        "params_file": str(params.source) if params.source is not None else None,
        "prediction": {
            "joints_deg": [math.degrees(float(v)) for v in prediction.q],
            "pose": {
                "x": float(prediction.X[0]),
                "y": float(prediction.X[1]),
                "z": float(prediction.X[2]),
                "theta_deg": math.degrees(float(prediction.X[3])),
            },
        },
        "valid": int(edges.valid.sum()),
        **edges.to_dict(),
    }
    if args.draw:
        out = draw_edges(image if image.dtype == np.uint8 else (image / 256).astype(np.uint8), edges)
        try:
            written = cv2.imwrite(args.draw, out)
        except cv2.error:
            written = False
        if not written:
            return _error(f"cannot write '{args.draw}'")
        report["drawing"] = args.draw
    print(json.dumps(report, indent=2, allow_nan=False))
    return 0


def _image_writable(cv2, path: str) -> bool:
    """OpenCV has a writer for the file's extension (cv2.imwrite raises cv2.error otherwise)."""
    try:
        return bool(cv2.haveImageWriter(path))
    except cv2.error:
        return False

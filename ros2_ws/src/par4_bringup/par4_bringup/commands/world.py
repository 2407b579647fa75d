"""`par4 world`: draw a perturbed world (the robot and camera the simulator stands for) from a model.

    par4 world --seed 7 -o world7.yaml                       (default magnitudes, packaged model)
    par4 world --seed 7 --model my.yaml --length-mm 2 --k1 0 -o world7.yaml

The file is a parameter file (per-leg ``robot.legs``, ``joint_offsets_deg``, camera pose, K and
``camera.distortion``) under a comment header saying how it was drawn; ``par4 demo --world``, the
sim's ``world_file``, ``par4 model --params`` and ``par4 render --params`` read it. Errors exit 2
with one line on stderr.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

_DEFAULTS = {  # file units; the same as par4_description.world.WorldMagnitudes
    "length_mm": 5.0,
    "point_mm": 5.0,
    "axis_angle_deg": 0.5,
    "joint_offset_deg": 0.5,
    "camera_angle_deg": 1.0,
    "camera_position_mm": 10.0,
    "focal_px": 0.0,
    "principal_px": 0.0,
    "k1": 0.05,
}
_HELP = {
    "length_mm": "arm, forearm, parallelogram and nacelle-rod lengths l_i L_i H_i h [mm]",
    "point_mm": "each coordinate of the motor points P_i and nacelle points b_i [mm]",
    "axis_angle_deg": "motor axis angles alpha_i [deg]",
    "joint_offset_deg": "joint encoder offsets dq_i (true q = reading + dq) [deg]",
    "camera_angle_deg": "camera roll, pitch, yaw [deg]",
    "camera_position_mm": "each coordinate of the camera position [mm]",
    "focal_px": "focal lengths fx, fy [px]",
    "principal_px": "principal point cx, cy [px]",
    "k1": "plumb_bob radial distortion k1 (camera.distortion[0])",
}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "world",
        help="draw a perturbed world (robot and camera unlike the model) and write it as a parameter file",
        description="Draw a world around a model: independent uniform errors in [-m, m] on every "
        "calibrated quantity (per leg, encoders, camera), written as a parameter file.",
    )
    p.add_argument("--seed", type=int, required=True, help="seed of the draw; same seed, same world")
    p.add_argument("--model", metavar="FILE", default=None, help="model file (default: the packaged par4.yaml)")
    p.add_argument("--output", "-o", metavar="FILE", default=None, help="file to write (default: world_<seed>.yaml)")
    for name, default in _DEFAULTS.items():
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, default=default, metavar="M",
                       help=f"+-M on the {_HELP[name]} (default {default:g})")
    p.set_defaults(func=run)


def _error(message: str) -> int:
    print(f"par4 world: error: {message}", file=sys.stderr)
    return 2


def magnitudes_from(args: argparse.Namespace):
    """The WorldMagnitudes of the command-line values (file units -> metres)."""
    from par4_description.world import WorldMagnitudes

    return WorldMagnitudes(
        length=args.length_mm * 1e-3,
        point=args.point_mm * 1e-3,
        axis_angle_deg=args.axis_angle_deg,
        joint_offset_deg=args.joint_offset_deg,
        camera_angle_deg=args.camera_angle_deg,
        camera_position=args.camera_position_mm * 1e-3,
        focal_px=args.focal_px,
        principal_px=args.principal_px,
        k1=args.k1,
    )


def run(args: argparse.Namespace) -> int:
    from par4_description.params import ParamError, default_params_path, load_params
    from par4_description.world import draw_world, world_header, write_world

    try:
        model = load_params(args.model)
        mags = magnitudes_from(args)
        world = draw_world(model, args.seed, mags)
    except (ParamError, ValueError) as exc:
        return _error(str(exc))
    out = args.output or f"world_{args.seed}.yaml"
    model_file = args.model or default_params_path()
    try:
        path = write_world(out, world, world_header(model_file, args.seed, mags))
    except OSError as exc:
        return _error(f"cannot write {out}: {exc.strerror or exc}")
    print(f"wrote {path} (world drawn from {model_file}, seed {args.seed})")
    return 0

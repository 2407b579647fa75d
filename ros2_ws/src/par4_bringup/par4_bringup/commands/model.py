"""`par4 model`: print the model at one pose as JSON (joints, edges, D_inv, interaction matrices).

    par4 model --pose X Y Z THETA_DEG          (metres, degrees)
    par4 model --joints Q1 Q2 Q3 Q4            (degrees; pose by the FGM from the start pose)
    par4 model --params FILE --set camera.fx=900 ...

Exit code 2 with one line on stderr for an unreachable pose, an FGM failure or bad parameters.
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
        "model",
        help="print the Par4 model at a pose (edges, D_inv, interaction matrices) as JSON",
        description="Evaluate the par4_description model at one pose and print it as indented JSON.",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--pose",
        nargs=4,
        type=float,
        metavar=("X", "Y", "Z", "THETA_DEG"),
        help="pose of C4 in F_b: x y z [m], theta [deg] (default: the start pose of the parameter file)",
    )
    where.add_argument(
        "--joints",
        nargs=4,
        type=float,
        metavar=("Q1", "Q2", "Q3", "Q4"),
        help="joint angles [deg]; the pose is found by the FGM from the start pose",
    )
    add_model_arguments(p)
    p.set_defaults(func=run)


def _error(message: str) -> int:
    print(f"par4 model: error: {message}", file=sys.stderr)
    return 2


def _num(v: Any) -> float | None:
    """A JSON number; None (null) for a non-finite value, e.g. the pixel of a point behind the camera."""
    f = float(v)
    return f if math.isfinite(f) else None


def _vec(a: Any) -> list[float | None]:
    return [_num(v) for v in a]


def _matrix(a: Any) -> list[list[float | None]]:
    return [_vec(row) for row in a]


def model_report(params: Any, q: Any, X: Any) -> dict[str, Any]:
    """The JSON-ready dictionary printed by ``par4 model`` for joints q (4,) and pose X (4,)."""
    import numpy as np

    from par4_description import geometry, interaction, lines

    me = lines.model_edges(params, q, X)
    u_b = me.u_c @ params.camera.cRb
    x_e, _, _ = interaction.x_e_from_measurements(params.robot, q, u_b)
    dinv = interaction.D_inv(params.robot, q, u_b, x_e)
    cL = interaction.edge_interaction_camera(params, q, me.A_c, me.u_c, me.n_c, x_e)
    pL = interaction.edge_interaction_pixel(params, cL, me.n_c)
    lo, hi = params.joint_limits
    return {
        "params_file": str(params.source) if params.source is not None else None,
        "joints": {
            "rad": _vec(q),
            "deg": [math.degrees(float(v)) for v in q],
            "within_limits": bool(np.all((q >= lo) & (q <= hi))),
        },
        "pose": {
            "x": float(X[0]),
            "y": float(X[1]),
            "z": float(X[2]),
            "theta_rad": float(X[3]),
            "theta_deg": math.degrees(float(X[3])),
            "in_workspace": geometry.in_workspace(params, X),
        },
        "x_e": _vec(x_e),
        "leg_end_pixels": [
            {
                "leg": i + 1,
                "A_i1": _vec(me.end_pixels[i, 0]),
                "B_i1": _vec(me.end_pixels[i, 1]),
                "visible": bool(me.visible[i]),
            }
            for i in range(4)
        ],
        "edges": [
            {
                "leg": i + 1,
                "edge": j + 1,
                "normal_pixel": _vec(me.n_p[i, j]),
                "normal_camera": _vec(me.n_c[i, j]),
                "L_pixel": _matrix(pL[i, j]),
                "L_camera": _matrix(cL[i, j]),
            }
            for i in range(4)
            for j in range(2)
        ],
        "D_inv": _matrix(dinv),
    }


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from par4_description import geometry
    from par4_description.params import ParamError, load_params

    try:
        params = load_params(args.params, parse_overrides(getattr(args, "set", None) or []))
    except (ParamError, ValueError) as exc:
        return _error(f"bad parameters: {exc}")
    robot = params.robot
    try:
        if args.joints is not None:
            q = np.radians(np.array(args.joints, dtype=float))
            X = geometry.fgm(robot, q, params.start_pose)
        else:
            pose = args.pose if args.pose is not None else [*params.start_pose[:3], math.degrees(params.start_pose[3])]
            X = np.array([pose[0], pose[1], pose[2], math.radians(pose[3])], dtype=float)
            q = geometry.igm(robot, X)
        report = model_report(params, q, X)
    except geometry.UnreachablePoseError as exc:
        return _error(f"unreachable pose: {exc}")
    except geometry.FGMNotConvergedError as exc:
        return _error(str(exc))
    except ValueError as exc:  # degenerate geometry (leg axis through the camera, singular leg)
        return _error(f"cannot evaluate the model: {exc}")
    print(json.dumps(report, indent=2, allow_nan=False))
    return 0

"""The parameter loader's check that the camera can see the robot (no ROS).

A camera pose or intrinsics under which the observed legs are behind the camera, or all outside
the image at the start pose, make every node fail later (the renderer indexed outside its image, the
tracker found nothing); :func:`camera_problem` says so when the file is loaded. The image size is
bounded too (a 1e9-pixel-wide camera is a typo, not a camera).
"""

from __future__ import annotations

import itertools

import numpy as np

from par4_description.params import Par4Params

__all__ = ["MAX_IMAGE_SIDE", "camera_problem"]

MAX_IMAGE_SIDE = 16384  # [px] largest camera.width / camera.height accepted


def _poses(params: Par4Params) -> list[tuple[str, np.ndarray]]:
    ws = params.workspace
    corners = [np.array(c) for c in itertools.product(ws.x, ws.y, ws.z, ws.theta)]
    return [("the start pose", np.asarray(params.start_pose, dtype=float))] + [
        ("a workspace corner " + str(np.round(c[:3], 3).tolist()), c) for c in corners]


def camera_problem(params: Par4Params) -> tuple[str, str] | None:
    """(key, why) if the camera cannot see the robot, else None.

    Refused: a side above MAX_IMAGE_SIDE; a leg end (A_i1, B_i1) behind the camera (z_c <= 0) at the
    start pose or at a reachable corner of the workspace box; no leg end in the image at the start
    pose (a camera that sees part of the robot is allowed: legs out of view are the vision's case).
    """
    from par4_description.geometry import UnreachablePoseError, igm, leg_ends

    cam = params.camera
    for key, side in (("camera.width", cam.width), ("camera.height", cam.height)):
        if side > MAX_IMAGE_SIDE:
            return key, f"{side} px is beyond {MAX_IMAGE_SIDE} px"
    for k, (what, X) in enumerate(_poses(params)):
        try:
            q = igm(params.robot, X)
        except (UnreachablePoseError, ValueError):
            if k == 0:
                return "start_pose", "unreachable"
            continue
        A, B = leg_ends(params.robot, q, X)
        ends = np.concatenate((A[:, 0], B[:, 0])) @ cam.cRb.T + cam.ctb  # (8, 3) in F_c
        if not (ends[:, 2] > 0.0).all():
            return "camera.position", (f"the robot is behind the camera at {what} (leg ends at z_c = "
                                       f"{np.round(ends[:, 2].min(), 3)} m): the camera must see the workspace")
        if k == 0:
            u = cam.fx * ends[:, 0] / ends[:, 2] + cam.cx
            v = cam.fy * ends[:, 1] / ends[:, 2] + cam.cy
            if not ((u >= 0) & (u <= cam.width) & (v >= 0) & (v <= cam.height)).any():
                return "camera", f"no leg end in the {cam.width} x {cam.height} image at the start pose"
    return None

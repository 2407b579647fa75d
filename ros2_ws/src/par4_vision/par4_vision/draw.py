"""Debug drawing: the tracked edges over the image (BGR), coloured by leg, invalid edges omitted."""

from __future__ import annotations

import cv2
import numpy as np

from .edges import EdgeSet

__all__ = ["draw_edges", "LEG_COLOURS"]

# BGR colour per leg 1..4.
LEG_COLOURS = ((0, 0, 255), (0, 200, 0), (255, 80, 0), (0, 200, 255))


def draw_edges(image: np.ndarray, edges: EdgeSet, samples: bool = True) -> np.ndarray:
    """(H, W) grey or (H, W, 3) BGR uint8 image -> new BGR uint8 image with the valid edges drawn.

    Each valid edge is drawn over its sampled extent with a label "i.j"; with ``samples`` the kept
    sites are dots (rejected ones grey). Any numeric type is clipped into 0-255 first.
    """
    a = np.asarray(image)
    if a.dtype != np.uint8:
        a = np.clip(np.nan_to_num(a.astype(float)), 0, 255).astype(np.uint8)
    out = cv2.cvtColor(a, cv2.COLOR_GRAY2BGR) if a.ndim == 2 else a.copy()
    shift = 4  # sub-pixel drawing: coordinates x 16
    scale = float(1 << shift)
    for i in range(4):
        colour = LEG_COLOURS[i]
        for j in range(2):
            if samples and edges.samples is not None and edges.sample_state is not None:
                pts = edges.samples[i, j]
                st = edges.sample_state[i, j]
                for p, s in zip(pts, st, strict=True):
                    if s in (0, 4) and np.all(np.isfinite(p)):
                        c = colour if s == 0 else (128, 128, 128)
                        cv2.circle(out, (int(round(p[0])), int(round(p[1]))), 1, c, -1)
            if not edges.valid[i, j]:
                continue
            seg = edges.segments[i, j]
            if not np.all(np.isfinite(seg)):
                continue
            p0 = tuple(int(round(v * scale)) for v in seg[0])
            p1 = tuple(int(round(v * scale)) for v in seg[1])
            cv2.line(out, p0, p1, colour, 1, cv2.LINE_AA, shift)
            mid = seg.mean(axis=0)
            n = edges.normal_pixel[i, j][:2]
            n = n / max(float(np.linalg.norm(n)), 1e-12)
            tx = mid + 10.0 * n  # label outside the leg
            cv2.putText(
                out, f"{i + 1}.{j + 1}", (int(tx[0]) - 8, int(tx[1]) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, colour, 1
            )
    return out

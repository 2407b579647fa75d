"""sensor_msgs/JointState -> the four joint positions, one rule for every consumer (no rclpy).

The simulator, a robot driver or a bag may send the joints named (in any order, other joints
beside them) or unnamed (exactly four positions, in :data:`par4_description.names.JOINT_NAMES`
order). A non-finite position is refused here with its reason, so no consumer sees a NaN.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from par4_description import names

__all__ = ["NON_FINITE", "joints_from_msg"]

NON_FINITE = "NaN or infinite position"  # how a refusal for a non-finite value starts


def joints_from_msg(msg: Any) -> tuple[np.ndarray | None, str]:
    """JointState (``name``, ``position``) -> (q (4,) [rad] in JOINT_NAMES order, "") or (None, why).

    Named: one position per name and every one of JOINT_NAMES present (reordered to that order).
    Unnamed: exactly 4 positions. Refused: any other size, a missing joint, NaN or inf.
    """
    pos, given = list(msg.position), list(msg.name)
    if given:
        if len(pos) != len(given):
            return None, f"{len(given)} names but {len(pos)} positions"
        index = {n: k for k, n in enumerate(given)}
        missing = [n for n in names.JOINT_NAMES if n not in index]
        if missing:
            return None, f"missing joints {missing}"
        values = [float(pos[index[n]]) for n in names.JOINT_NAMES]
    elif len(pos) == len(names.JOINT_NAMES):
        values = [float(v) for v in pos]
    else:
        return None, f"no names and {len(pos)} positions (needs {len(names.JOINT_NAMES)})"
    bad = [n for n, v in zip(names.JOINT_NAMES, values, strict=True) if not math.isfinite(v)]
    if bad:
        return None, f"{NON_FINITE} of {bad}"
    return np.array(values), ""

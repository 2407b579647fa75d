"""Calibration of the robot and the camera from leg edges (the seed's future work; no rclpy).

The data are, per configuration k, the encoder readings q_read_k and the edge points the tracker
found in the image (raw pixels, where the lens put them), each labelled (leg i, edge j). The
model predicts, from a parameter vector p, the pose X_k by the forward geometric model
(seed eq. 6 closures with leg i's own geometry, q = q_read + dq) and the two silhouette lines of
each observed leg i1 (seed eqs. 3-5, model.md "Edges of a leg"). The residual of a point is its
signed distance [px] to its predicted line, in undistorted pixels: the point is undistorted with
the k1 of p (plumb_bob, model.md), the line is c_n . (x, y, 1) = 0 and the distance is
c_n . x / |(c_n,x / fx, c_n,y / fy)|.

Parameter vector (file units are metres and degrees; p holds metres and radians), :data:`NAMES`:
camera position btc (3) and roll, pitch, yaw (3); per leg P_i (3), alpha_i, l_i, L_i, H_i, b_i (3);
the nacelle rod h; the encoder offsets dq_i (4); k1. The intrinsics fx fy cx cy, k2 p1 p2 k3 and
the leg radius R are held at the model's values (an intrinsic calibration gives them).

Gauge (the base frame is not seen by a fixed camera, model.md "Gauge"): F_b is the frame in which
the centroid of the observed legs' motor points P_i1 = P_i - (H_i/2) z_pi and the sum of their
tangential displacements t_i . (P_i1 - P_i1^0) are the model's (nominal model: the centroid is O,
in the motor plane z = 0, and the motor points keep their azimuths on average), and C4 is the point
for which the centroid of the nacelle points b_i1 = b_i - (H_i/2) z_pi is the model's (nominal:
C4 is the centroid of the ball joints). 7 linear constraints: a translation and a rotation about
z_b of F_b, and a translation of C4, change no image and no reading.

Identifiability is computed: the SVD of the Jacobian of the residuals in the gauge-free
coordinates (parameters scaled to 1 mm, 1 mrad, 0.01 for k1); a singular value below
``RANK_TOL`` of the largest is a combination the data cannot see: its largest parameter is held
at the model's value and reported, and the check is repeated. With one observed leg per forearm
the widths H_i are such combinations (a change of H_i moves A_i1 and B_i1 along z_pi, as a change
of P_i and b_i along z_pi does). The Jacobian is a complex-step derivative of the same code
(exact to rounding; the tests check it against central finite differences).

The code: :mod:`.parameters` (the vector and its conversion), :mod:`.gauge`, :mod:`.observations`
(the data, their file and check, ideal observations), :mod:`.model` (the batched forward model),
:mod:`.problem` (residuals, Jacobian, identifiability), :mod:`.solve` (the solver, residual
statistics, the calibrated file). Everything public is imported here.
"""

from __future__ import annotations

from .gauge import effective_errors, error_summary, gauge_matrix, gauge_params, to_gauge
from .observations import Observations, check_data, ideal_observations
from .parameters import (
    ANGLES,
    IDX,
    K1,
    NAMES,
    NP,
    SCALE,
    CalibrationError,
    matrix_to_rpy,
    params_dict_from_vector,
    params_from_vector,
    vector_from_params,
)
from .problem import Identifiability, Problem
from .solve import (
    Solution,
    calibration_header,
    edge_rms,
    outlier_edges,
    residual_stats,
    solve,
    write_calibrated,
)

__all__ = [
    "ANGLES",
    "IDX",
    "K1",
    "NAMES",
    "NP",
    "SCALE",
    "CalibrationError",
    "Identifiability",
    "Observations",
    "Problem",
    "Solution",
    "calibration_header",
    "check_data",
    "edge_rms",
    "effective_errors",
    "error_summary",
    "gauge_matrix",
    "gauge_params",
    "ideal_observations",
    "matrix_to_rpy",
    "outlier_edges",
    "params_dict_from_vector",
    "params_from_vector",
    "residual_stats",
    "solve",
    "to_gauge",
    "vector_from_params",
    "write_calibrated",
]

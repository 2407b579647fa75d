"""Par4 geometry, parameters, kinematics and interaction matrices (numpy, no ROS).

Modules: :mod:`.params` (the one parameter file), :mod:`.geometry` (frames, IGM, FGM),
:mod:`.camera` (pinhole model, image lines), :mod:`.lines` (leg axes and cylinder edges),
:mod:`.interaction` (D_inv, M_i, edge interaction matrices, errors). The model is
docs/model.md; equation numbers cite the seed paper (Dallej, Andreff, Martinet,
"Visual Servoing of Par4 using Leg Observation").
"""

from .camera import CameraModel
from .geometry import FGMNotConvergedError, UnreachablePoseError, fgm, igm
from .lines import ModelEdges, model_edges
from .params import Par4Params, ParamError, default_params_path, load_params, params_to_dict

__all__ = [
    "CameraModel",
    "FGMNotConvergedError",
    "ModelEdges",
    "Par4Params",
    "ParamError",
    "UnreachablePoseError",
    "default_params_path",
    "fgm",
    "igm",
    "load_params",
    "model_edges",
    "params_to_dict",
]

"""Safety campaign, the parameter file (hypothesis): any file or override is loaded or refused with a
ParamError naming the key, never another exception; a loaded camera sees the robot."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from par4_description.params import ParamError, default_params_path, load_params

BASE = yaml.safe_load(default_params_path().read_text())
LEAVES = [f"{sec}.{k}" for sec, v in BASE.items() if isinstance(v, dict) and sec != "scenarios" for k in v] + [
    k for k, v in BASE.items() if not isinstance(v, dict)]
CAMPAIGN = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
leaf = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12), st.booleans(),
                 st.text(max_size=5), st.none(), st.lists(st.floats(-10, 10), max_size=6),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@CAMPAIGN
@given(overrides=st.dictionaries(st.sampled_from(LEAVES), leaf, min_size=1, max_size=3))
def test_random_overrides_load_or_raise_param_error(overrides):
    try:
        p = load_params(overrides=overrides)
    except ParamError as exc:
        assert str(exc).split(":")[0]
        return
    cam = p.camera
    assert cam.width <= 16384 and cam.height <= 16384 and math.isfinite(cam.fx)
    assert np.isfinite(cam.cRb).all()


@CAMPAIGN
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_random_file_text_loads_or_raises_param_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("p") / "p.yaml"
    path.write_text(text, encoding="utf-8")
    with contextlib.suppress(ParamError):
        load_params(path)


@CAMPAIGN
@given(position=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
       rpy=st.lists(st.floats(-180, 180), min_size=3, max_size=3))
def test_random_camera_poses_see_the_robot_or_are_refused(position, rpy):
    try:
        p = load_params(overrides={"camera.position": position, "camera.rpy_deg": rpy})
    except ParamError as exc:
        assert str(exc).startswith(("camera", "start_pose")), exc
        return
    from par4_description.geometry import igm, leg_ends

    q = igm(p.robot, p.start_pose)
    A, B = leg_ends(p.robot, q, p.start_pose)
    ends = np.concatenate((A[:, 0], B[:, 0])) @ p.camera.cRb.T + p.camera.ctb
    assert (ends[:, 2] > 0).all()

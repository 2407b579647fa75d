"""The harder-image options as sim_node parameters: at start-up, changed at runtime, refused when bad."""

import threading

import numpy as np

from par4_description import igm, load_params
from par4_runtime.processes import wait_for
from par4_sim.image_options import ImageOptions
from par4_sim.render import Renderer
from par4_sim.testing import start_sim, wait_images

PARAMS = load_params()
X0 = np.asarray(PARAMS.start_pose, dtype=float)


def test_image_parameters_shape_the_published_image_and_change_at_runtime(tmp_path, probe):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    still = Renderer(PARAMS).render(igm(PARAMS.robot, X0), X0)
    p0, p1 = still.segments[0, 0]
    centre = [float(c) for c in 0.5 * (p0 + p1)]
    frames: list[np.ndarray] = []
    lock = threading.Lock()

    def keep(t, msg) -> None:
        with lock:
            frames.append(np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.width).copy())

    probe.on_image = keep
    sim = start_sim(tmp_path, camera_rate=20.0, shading=0.5, occluder="disc", occluder_center=centre,
                    occluder_size=[30.0, 30.0], occluder_grey=10.0)  # fmt: skip
    try:
        assert wait_images(probe, 3, 30.0, sim), sim.log_text()
        image = ImageOptions(shading=0.5, occluder="disc", occluder_center=tuple(centre), occluder_size=(30.0, 30.0),
                             occluder_grey=10.0)  # fmt: skip
        expected = Renderer(PARAMS, image=image).render(igm(PARAMS.robot, X0), X0).image.astype(int)
        with lock:
            got = frames[-1].astype(int)
        n = still.edges_pixel[0, 0] / np.hypot(*still.edges_pixel[0, 0, :2])
        cu, cv = (int(round(c)) for c in np.array(centre) - 3.0 * n[:2])  # 3 px into leg 1
        assert got[cv, cu] == 10 and still.image[cv, cu] > 150  # the occluder over the leg
        assert np.abs(got - expected).max() <= 1 and np.count_nonzero(got != expected) < 100

        client = AsyncParameterClient(probe.node, "par4_sim")
        assert client.wait_for_services(10.0)

        def set_(name, value):
            future = client.set_parameters([Parameter(name, value=value)])
            assert wait_for(future.done, 10.0)
            return future.result().results[0]

        bad = set_("occluder_grey", 300.0)
        assert not bad.successful and "occluder_grey" in bad.reason
        assert set_("occluder", "none").successful

        def cleared() -> bool:
            with lock:
                return frames[-1][cv, cu] > 150

        assert wait_for(cleared, 10.0)  # the leg is seen again, still shaded
        with lock:
            last = frames[-1].astype(int)
        shaded = Renderer(PARAMS, image=ImageOptions(shading=0.5)).render(igm(PARAMS.robot, X0), X0).image
        assert np.abs(last - shaded.astype(int)).max() <= 1
    finally:
        assert sim.stop() == 0, sim.log_text()


def test_a_bad_image_parameter_stops_the_node_naming_it(tmp_path):
    sim = start_sim(tmp_path, shading=2.0)
    assert wait_for(lambda: not sim.alive(), 30.0)
    assert sim.stop() == 2
    log = sim.log_text()
    assert "shading" in log and "Traceback" not in log, log

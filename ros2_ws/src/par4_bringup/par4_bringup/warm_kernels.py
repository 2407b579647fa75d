"""Compile the numba kernels (renderer, simulator, tracker) into numba's cache, once per install.

    python -m par4_bringup.warm_kernels

Compiling takes 15-20 s on a 2-core machine; loading from the cache about 0.2 s. `scripts/setup.sh`
and the Docker image run this so that no node start pays for the compilation. The cache lives next
to the sources (``__pycache__``), or in ``NUMBA_CACHE_DIR`` when that is set (read-only installs).
"""

from __future__ import annotations


def main() -> None:
    from par4_description import load_params
    from par4_description.geometry import igm
    from par4_sim.render import Renderer
    from par4_sim.simulation import Simulation
    from par4_vision.tracker import Tracker

    params = load_params(None)
    q = igm(params.robot, params.start_pose)
    Renderer(params).render(q, params.start_pose)
    lens = load_params(None, overrides={"camera.distortion": [-0.05, 0.0, 0.0, 0.0, 0.0]})
    Renderer(lens).render(q, params.start_pose)  # the lens kernels
    Simulation(params, params.start_pose)  # its constructor loads the Newton kernel
    Tracker(params.camera.K, params.camera.width, params.camera.height)  # its constructor compiles


if __name__ == "__main__":
    main()

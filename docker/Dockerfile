# Par4 leg-observation visual servoing on the official ROS 2 Jazzy image.
#   docker build -f docker/Dockerfile -t par4 .      (from the repository root)
#   docker run --rm --shm-size=512m -v "$PWD/runs:/par4/runs" par4    (the demo; run folder in ./runs;
#   --shm-size: Fast DDS's 128 MB shared-memory segment does not fit Docker's default 64 MB /dev/shm)
# Not built in this project's CI (no Docker engine there): see README, "What was not tested".
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
       python3-pip python3-numpy python3-opencv python3-yaml python3-matplotlib python3-zstandard \
       python3-pytest python3-websockets ros-jazzy-std-srvs ros-jazzy-rmw-fastrtps-cpp ros-jazzy-rosbag2-storage-mcap \
       ros-jazzy-foxglove-msgs \
    && rm -rf /var/lib/apt/lists/*
# The MCAP writer library and the peer bag reader used by the tests are not packaged for Ubuntu 24.04;
# numba (the renderer's compiled rasterisation) is pinned to the version it was checked with.
# foxglove-sdk: the live view's WebSocket server (par4 demo --view, par4 view BAG).
# mcap-ros2-support: bags of an older message layout, decoded by the schema stored in them.
RUN pip3 install --no-cache-dir --break-system-packages mcap==1.6.0 mcap-ros2-support==0.6.0 rosbags==0.11.9 \
    numba==0.68.1 llvmlite==0.50.0 foxglove-sdk==0.30.3

WORKDIR /par4
COPY ros2_ws/src ros2_ws/src
RUN source /opt/ros/jazzy/setup.bash \
    && cd ros2_ws \
    && colcon build --merge-install --cmake-args -DBUILD_TESTING=OFF
# numba compiles the renderer's and the tracker's kernels once, here, into this cache.
ENV NUMBA_CACHE_DIR=/par4/numba_cache
RUN source /opt/ros/jazzy/setup.bash && source ros2_ws/install/setup.bash \
    && python3 -m par4_bringup.warm_kernels

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "run", "par4_bringup", "par4", "demo", "--scenario", "general", "--output", "/par4/runs"]

#!/usr/bin/env bash
# One-command set-up: a venv with ROS 2 Jazzy from PyPI wheels, the interfaces built with
# colcon, and the project's packages installed in editable mode.
# Idempotent: when nothing it depends on changed, it returns at once.
#
#   scripts/setup.sh            set up (or check) .venv
#   PAR4_VENV=/path scripts/setup.sh    use another venv location
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${PAR4_VENV:-$ROOT/.venv}
BUILD=$ROOT/build
PKGS=(par4_description par4_runtime par4_sim par4_vision par4_servo par4_bag par4_bringup)

log() { printf '[setup] %s\n' "$*" >&2; }

# Everything whose change must re-run the set-up.
fingerprint() {
  (
    cd "$ROOT"
    cat requirements.txt scripts/setup.sh scripts/install_data_files.py
    find ros2_ws/src/par4_interfaces scripts/compat -type f | sort | xargs cat
    for p in "${PKGS[@]}"; do cat "ros2_ws/src/$p/setup.py" "ros2_ws/src/$p/package.xml"; done
  ) | sha256sum | cut -d' ' -f1
}

# The numba kernels (renderer, tracker) compile once, 15-20 s on these machines, into numba's
# cache next to their sources; do it here so no node start pays for it (about 1 s when cached).
warm_kernels() {
  "$VENV/bin/python" -m par4_bringup.warm_kernels || { log "error: the numba kernels do not compile"; exit 1; }
}

STAMP=$VENV/.par4-setup-stamp
WANT=$(fingerprint)
if [[ -f $STAMP && $(cat "$STAMP") == "$WANT" && -x $VENV/bin/par4 ]]; then
  warm_kernels
  log "up to date ($VENV)"
  exit 0
fi

# --- system tools: Python 3.11 with headers and venv, a C/C++ toolchain and CMake ---------
PY=$(command -v python3.11 || command -v python3)
if ! "$PY" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null; then
  log "error: the ros-jazzy-* wheels need Python 3.11; found $("$PY" --version 2>&1)"
  exit 1
fi
PY_INCLUDE=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
missing=()
command -v cmake >/dev/null || missing+=(cmake)
command -v g++ >/dev/null || missing+=(g++)
[[ -f $PY_INCLUDE/Python.h ]] || missing+=(python3.11-dev)
"$PY" -c 'import ensurepip' 2>/dev/null || missing+=(python3.11-venv)
if ((${#missing[@]})); then
  log "installing system packages: ${missing[*]}"
  if [[ $(id -u) -ne 0 ]]; then log "error: need root (or install ${missing[*]} yourself)"; exit 1; fi
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  PY_INCLUDE=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
fi

# --- the venv and the wheels ------------------------------------------------------------
if [[ ! -x $VENV/bin/python ]]; then
  log "creating $VENV"
  "$PY" -m venv "$VENV"
fi
log "installing requirements (pip)"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$ROOT/requirements.txt" 2>&1 \
  | { grep -v "^WARNING: Location" || true; } >&2

# --- make the wheels' CMake exports resolve ----------------------------------------------
# The wheels were built under /opt/python/cp311-cp311; point their exported include paths at
# this interpreter's headers and this venv's numpy.
NUMPY_INCLUDE=$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')
mapfile -t stale < <(grep -rl --include='*.cmake' '/opt/python/cp311-cp311' "$VENV/share" 2>/dev/null || true)
if ((${#stale[@]})); then
  log "patching ${#stale[@]} CMake exports"
  sed -i \
    -e "s#/opt/python/cp311-cp311/include/python3.11#$PY_INCLUDE#g" \
    -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$NUMPY_INCLUDE#g" \
    "${stale[@]}"
fi

# --- par4_interfaces: rosidl with colcon, installed into the venv prefix -------------------
# Installing into the venv puts the libraries in $VENV/lib, which the wheels' bootstrapper adds
# to LD_LIBRARY_PATH, so plain `python` and console scripts find them with no sourcing.
mkdir -p "$BUILD"
# tf2_msgs (the /tf and /tf_static type) has no wheel: its TFMessage is built here when missing.
interfaces=(src/par4_interfaces)
"$VENV/bin/python" -c 'import tf2_msgs.msg' 2>/dev/null || interfaces+=("$ROOT/scripts/compat/tf2_msgs")
log "building ${interfaces[*]##*/} (colcon)"
(
  export PATH=$VENV/bin:$PATH AMENT_PREFIX_PATH=$VENV CMAKE_PREFIX_PATH=$VENV
  cd "$ROOT/ros2_ws"
  "$VENV/bin/colcon" --log-base "$BUILD/log" build --merge-install \
    --base-paths "${interfaces[@]}" --build-base "$BUILD/colcon" --install-base "$VENV" \
    --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$VENV/bin/python" >"$BUILD/colcon.out" 2>&1 \
    || { tail -40 "$BUILD/colcon.out" >&2; log "error: colcon build failed (full log: $BUILD/colcon.out)"; exit 1; }
)

# --- the project's Python packages, editable ---------------------------------------------
log "installing the project's packages (editable)"
args=()
for p in "${PKGS[@]}"; do args+=(-e "$ROOT/ros2_ws/src/$p"); done
"$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation "${args[@]}" 2>&1 \
  | { grep -v "^WARNING: Location" || true; } >&2

# setup.cfg puts each executable in lib/<package>/ (where `ros2 run` looks); register the
# packages in the venv's ament index and put the executables on the venv's PATH as well.
# Their data_files (package.xml, ament index marker, share/<pkg>/config and launch) are linked
# where colcon installs them (an editable install leaves them out).
"$VENV/bin/python" "$ROOT/scripts/install_data_files.py" "$VENV" "$ROOT/ros2_ws/src" "${PKGS[@]}"
for p in "${PKGS[@]}"; do
  for exe in "$VENV/lib/$p"/*; do
    [[ -f $exe ]] && ln -sf "$exe" "$VENV/bin/$(basename "$exe")"
  done
done

"$VENV/bin/python" -c 'import rclpy, par4_interfaces.msg, tf2_msgs.msg, par4_description, par4_runtime' \
  || { log "error: the environment does not import"; exit 1; }
log "compiling the numba kernels (once; cached next to their sources)"
warm_kernels
echo "$WANT" >"$STAMP"
log "ready: $VENV"

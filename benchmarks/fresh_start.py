"""Start-up in fresh processes, with numba's cache empty and then filled (shared by the benchmarks)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from tempfile import TemporaryDirectory


def startup_runs(script: str) -> dict:
    """Run ``python -c script`` twice in fresh processes with one new ``NUMBA_CACHE_DIR``: the first
    compiles the kernels, the second loads them. ``script`` prints one JSON object as its last line."""
    out = {}
    with TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for name in ("empty cache (compiles)", "cache present (loads)"):
            run = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
            out[name] = json.loads(run.stdout.strip().splitlines()[-1])
    return out

"""`par4 doctor`: time each node's per-frame path on this machine and say which camera rate it holds."""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "doctor",
        help="time each node's per-frame path here; say whether a camera rate fits this machine",
        description="Times the per-frame path of the loop's four processes (the sim's simulate, render "
        "and publish, the vision's decode, prediction, tracking and encode, the servo's decode, control "
        "and encode, the recorder's write) on frames of a closed-loop approach, in this process, and "
        "says whether --rate fits this machine and which rate is the highest that does "
        "(par4_bringup.doctor explains the budget). Exit code 0 when the rate fits, 1 when it does not.",
    )
    p.add_argument("--rate", type=float, default=250.0, help="camera rate to judge [Hz] (default 250)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="image noise sigma [grey levels]")
    p.add_argument("--frames", type=int, default=200, help="frames timed (default 200)")
    p.add_argument("--params", default="", help="robot/camera parameter file (default: the packaged one)")
    p.add_argument("--view", action="store_true",
                   help="budget the live view too (par4 demo --view): its per-frame path timed and counted")
    p.add_argument("--json", default="", metavar="FILE", help="also write the measurements as JSON")
    p.set_defaults(func=run)


def _error(message: str) -> int:
    print(f"par4 doctor: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    import json
    import math
    from pathlib import Path

    from par4_bringup.doctor import PROCESS_OF, assess, machine_info, measure_stage_costs, report
    from par4_description.params import ParamError, load_params

    if not (args.rate > 0.0 and math.isfinite(args.rate)):
        return _error(f"--rate must be a positive number of Hz, got {args.rate}")
    if not (args.noise >= 0.0 and math.isfinite(args.noise)):
        return _error(f"--noise must be >= 0, got {args.noise}")
    if not 10 <= args.frames <= 100_000:
        return _error(f"--frames must be 10..100000, got {args.frames}")
    try:
        params = load_params(args.params or None)
    except ParamError as exc:
        return _error(str(exc))
    m = machine_info()
    load = m["load_average"]
    print(f"par4 doctor: {m['cpu_model']}, {m['cpu_mhz'] or '?'} MHz, {m['cores']} cores, "
          f"load {load[0]:.2f} (1 min)" if load else "")
    costs = measure_stage_costs(params, noise=args.noise, frames=args.frames, view=args.view)
    print(f"  {'stage':<8} {'process':<9} {'mean':>8} {'median':>8} {'p90':>8}   [ms of CPU per frame]")
    for c in costs.values():
        print(f"  {c.name:<8} {PROCESS_OF[c.name]:<9} {c.mean_ms:8.3f} {c.median_ms:8.3f} {c.p90_ms:8.3f}")
    a = assess(costs, args.rate)
    print(a.text())
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(report(costs, a), indent=1))
        except OSError as exc:
            return _error(f"cannot write {args.json}: {exc.strerror or exc}")
    return 0 if a.fits else 1

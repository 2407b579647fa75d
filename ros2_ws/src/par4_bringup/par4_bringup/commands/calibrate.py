"""`par4 calibrate`: calibrate the robot and the camera from leg edges (collect, solve, check).

    par4 calibrate collect --world world7.yaml -o obs.npz          (60 configurations, D-optimal)
    par4 calibrate collect --world world7.yaml --selection random --configs 10 --seed 1 -o held.npz
    par4 calibrate collect --ros --world world7.yaml -o obs.npz    (the simulator driven over ROS)
    par4 calibrate collect --ros --params robot.yaml -o obs.npz    (the robot publishing the topics)
    par4 calibrate solve obs.npz -o calibrated.yaml [--k1] [--figure residuals.png] [--report r.json]
    par4 calibrate check held.npz --params calibrated.yaml [--world world7.yaml]
    par4 calibrate collect --world world7.yaml --params calibrated.yaml --configs-from obs.npz \
        --part-clearance 4 -o obs2.npz                         (a second pass: the same readings)

collect renders the world and tracks it with the model's vision in this process (the sim's
renderer and the vision's tracker, par4_bringup.calibration_collect), configuration k of M, and
writes the observations (encoder readings, the tracked edge points in raw pixels, the true poses)
to an .npz file; with --ros it drives the robot (or the simulator started on --world) over
servo/commands and tracks the still images it receives (par4_bringup.calibration_collect_ros).
solve estimates the observable parameters (par4_description.calibration) and writes a parameter
file of the packaged layout; check prints the edge residuals of held-out data under the start
model and under a calibrated file and, given the world, each parameter's error.
Errors: one line on stderr, exit 2, nothing half-written.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

CONFIGURATIONS = 60
"""Configurations ``collect`` chooses by default (D-optimal). On 10 drawn worlds, two passes,
noise-free, with 60: leg-edge servoing to a goal computed by the calibrated model within 0.5 mm /
0.05 deg in 10 of 10 worlds (30: 9 of 10), the camera within 0.0061 deg; collecting takes twice as
long (docs/results.md, "Calibration from leg edges")."""


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate robot and camera from leg edges: collect observations, solve, check",
        description="Calibration from leg observation: collect edge observations over configurations chosen "
        "for identifiability, estimate the observable parameters by robust least squares, check on held-out data.",
    )
    sub = p.add_subparsers(dest="calibrate_command", metavar="STEP")
    c = sub.add_parser("collect", help="drive through configurations, record joints and tracked edges")
    c.add_argument("--world", metavar="FILE", default=None,
                   help="parameter file of the simulated robot and camera (required without --ros; with --ros the "
                        "simulator is started on it, without it the robot publishing the topics is driven)")
    c.add_argument("--params", metavar="FILE", default=None, help="the model (default: the packaged par4.yaml)")
    c.add_argument("--output", "-o", metavar="FILE", required=True, help="observation file to write (.npz)")
    c.add_argument("--configs", type=int, default=CONFIGURATIONS, metavar="M",
                   help=f"number of configurations (default {CONFIGURATIONS})")
    given = c.add_mutually_exclusive_group()
    given.add_argument("--configs-file", metavar="FILE", default=None,
                       help="joint configurations to use instead, one per line: q1 q2 q3 q4 [deg] (the model's angles)")
    given.add_argument("--configs-from", metavar="OBS", default=None,
                       help="the configurations of an earlier collection (its .npz): the same encoder readings, so "
                            "that a second pass with --params calibrated.yaml tracks the very same robot poses")
    c.add_argument("--selection", choices=("dopt", "random"), default="dopt",
                   help="dopt: greedy D-optimal from random candidates (default); random: the candidates as drawn")
    c.add_argument("--candidates", type=int, default=300, help="candidate configurations for dopt (default 300)")
    c.add_argument("--seed", type=int, default=0, help="seed of the candidates and the image noise (default 0)")
    c.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="image noise sigma [grey levels]")
    c.add_argument("--k1", action="store_true", help="choose the configurations for estimating k1 as well")
    c.add_argument("--images", metavar="FILE", default=None,
                   help="also write the still images tracked, with their joint readings (.npz: images, q_read)")
    c.add_argument("--part-clearance", type=float, default=0.0, metavar="PX",
                   help="leave out the edge sites within PX px of another part's outline as the model predicts "
                        "it (an arm, a crossbar, the twin leg, the nacelle: they bias the located edge); for a "
                        "second pass with --params calibrated.yaml, 4 px (default 0: every site)")
    c.add_argument("--ros", action="store_true",
                   help="collect over ROS topics: drive the robot by servo/commands, take joint_states and "
                        "camera/image_raw (par4_bringup.calibration_collect_ros)")
    c.add_argument("--settle", type=float, default=0.5, metavar="S",
                   help="--ros: hold each configuration still this long before the image [s] (default 0.5)")
    c.add_argument("--max-velocity", type=float, default=0.5, metavar="RAD_S",
                   help="--ros: largest joint velocity commanded [rad/s] (default 0.5)")
    c.add_argument("--camera-rate", type=float, default=10.0, metavar="HZ",
                   help="--ros --world: the simulator's camera rate [Hz] (default 10)")
    c.add_argument("--config-timeout", type=float, default=120.0, metavar="S",
                   help="--ros: reach and hold one configuration within this [s] (default 120)")
    c.set_defaults(func=run_collect)
    s = sub.add_parser("solve", help="estimate the observable parameters, write a calibrated parameter file")
    s.add_argument("data", metavar="BAG", help="observation file from `par4 calibrate collect`")
    s.add_argument("--params", metavar="FILE", default=None, help="start model (default: the packaged par4.yaml)")
    s.add_argument("--output", "-o", metavar="FILE", required=True, help="calibrated parameter file to write")
    s.add_argument("--k1", action="store_true", help="estimate the radial distortion k1 as well")
    s.add_argument("--fix", action="append", default=[], metavar="NAME",
                   help="hold a parameter at the model's value (e.g. h, dq1, camera.z; repeatable)")
    s.add_argument("--loss", default="huber", choices=("linear", "huber", "soft_l1", "cauchy", "arctan"),
                   help="robust loss of least_squares (default huber)")
    s.add_argument("--f-scale", type=float, default=1.0, help="the loss's inlier scale [px] (default 1)")
    s.add_argument("--figure", metavar="PNG", default=None, help="write a figure of the residuals before and after")
    s.add_argument("--report", metavar="JSON", default=None, help="write the identifiability and solve report")
    s.add_argument("--quiet", action="store_true", help="no progress display")
    s.set_defaults(func=run_solve)
    k = sub.add_parser("check", help="edge residuals of held-out data before and after; parameter errors in the sim")
    k.add_argument("data", metavar="BAG", help="observation file (held out: not the one solved on)")
    k.add_argument("--params", metavar="FILE", required=True, help="calibrated parameter file")
    k.add_argument("--before", metavar="FILE", default=None, help="the model before (default: the packaged par4.yaml)")
    k.add_argument("--world", metavar="FILE", default=None, help="the world (sim): print each parameter's error")
    k.add_argument("--gauged-world", metavar="FILE", default=None,
                   help="with --world: write the world expressed in the calibration's gauge (the same robot; its "
                        "F_b and C4 placed by the calibration's convention), to compare goals given in numbers")
    k.add_argument("--json", action="store_true", help="print JSON instead of text")
    k.set_defaults(func=run_check)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _error(message: str) -> int:
    print(f"par4 calibrate: error: {message}", file=sys.stderr)
    return 2


def _load(path: str | None):
    from par4_description.params import load_params

    return load_params(path)


def run_collect(args: argparse.Namespace) -> int:
    import numpy as np

    from par4_bringup.calibration_collect import (
        candidate_configurations,
        checked_part_clearance,
        collect_in_process,
        select_configurations,
    )
    from par4_description.calibration import CalibrationError, Observations
    from par4_description.params import ParamError

    try:
        if args.world is None and not args.ros:
            raise ValueError("--world FILE is needed (or --ros, to drive the robot publishing the topics)")
        try:  # before the selection, which takes a while
            clearance = checked_part_clearance(args.part_clearance)
        except ValueError as exc:
            raise ValueError(f"--part-clearance: {exc}") from None
        model = _load(args.params)
        world = _load(args.world) if args.world else None
        if args.configs < 1:
            raise ValueError(f"--configs must be >= 1, got {args.configs}")
        if args.configs_file:
            try:
                q = np.radians(np.loadtxt(args.configs_file, ndmin=2))
            except (OSError, ValueError) as exc:
                raise ValueError(f"{args.configs_file}: cannot read configurations ({exc})") from None
            if q.shape[1:] != (4,) or not np.isfinite(q).all():
                raise ValueError(f"{args.configs_file}: expected rows of 4 joint angles [deg], got shape {q.shape}")
        elif args.configs_from:
            # the recorded readings, in this model's joint angles: its encoder offsets differ from the
            # first pass's model, the poses must not
            q = model.joints_from_encoders(Observations.load(args.configs_from).q_read)
        elif args.selection == "random":
            q = candidate_configurations(model, args.configs, args.seed)
        else:
            print(f"choosing {args.configs} configurations from {args.candidates} candidates (D-optimal) ...",
                  flush=True)
            q = select_configurations(model, args.configs, args.candidates, args.seed, estimate_k1=args.k1)

        def progress(k: int, m: int, what: str) -> None:
            print(f"configuration {k} of {m}: {what}", flush=True)

        if args.ros:
            obs = _collect_ros(args, model, q, progress, clearance)
        else:
            obs = collect_in_process(world, model, q, noise=args.noise, seed=args.seed, progress=progress,
                                     images=args.images, part_clearance=clearance)
        obs.meta.update({"world": str(args.world), "model": str(args.params or "packaged par4.yaml"),
                         "part_clearance_px": clearance,
                         "selection": ("file" if args.configs_file else
                                       f"from {args.configs_from}" if args.configs_from else args.selection)})
        if len(obs.points) == 0:
            raise CalibrationError("no edge was found in any configuration")
        tmp = args.output + ".tmp"
        obs.save(tmp)
        import os

        os.replace(tmp, args.output)
    except (ParamError, CalibrationError, ValueError, OSError, RuntimeError) as exc:
        return _error(str(exc))
    except KeyboardInterrupt:
        return _error("interrupted: the robot was sent zero velocity, nothing written")
    print(f"wrote {args.output}: {obs.num_configs} configurations, {len(obs.points)} edge points")
    return 0


def _collect_ros(args: argparse.Namespace, model: Any, q: Any, progress: Any, clearance: float) -> Any:
    from par4_bringup.calibration_collect_mover import MoverSettings
    from par4_bringup.calibration_collect_ros import RosCollectConfig, collect_over_ros

    mover = MoverSettings(max_velocity=args.max_velocity, settle_time=args.settle)
    config = RosCollectConfig(mover=mover, world_file=args.world, params_file=args.params,
                              camera_rate=args.camera_rate, config_timeout=args.config_timeout,
                              part_clearance=clearance,
                              sim={"noise_sigma": args.noise, "seed": args.seed} if args.world else {})
    where = f"the simulator on {args.world}" if args.world else "the robot on the ROS topics"
    print(f"driving {where} through {len(q)} configurations (at most {args.max_velocity:g} rad/s, "
          f"held {args.settle:g} s) ...", flush=True)

    import signal
    import threading

    from par4_bringup.calibration_collect_ros import CollectionInterruptedError

    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        # The first signal only asks: the driver checks between its spins and sends zero velocity
        # on the way out. Raised from here, a KeyboardInterrupt could land inside rclpy's C++ calling
        # back into Python (pybind11 then turns it into another error). A second signal raises.
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return collect_over_ros(model, q, config, progress=progress, images=args.images, stop=stop)
    except CollectionInterruptedError:
        raise KeyboardInterrupt from None
    except Exception as exc:
        if stop.is_set():  # whatever ended it after a stop was asked: the stop
            raise KeyboardInterrupt from exc
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _figure(path: str, sol: Any, obs: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    hi = max(1e-3, float(np.percentile(np.abs(sol.residual_before), 99)))
    ax[0].hist(sol.residual_before, bins=80, range=(-hi, hi), alpha=0.6, label=f"before ({sol.rms_before:.3f} px RMS)")
    ax[0].hist(sol.residual_after[sol.used], bins=80, range=(-hi, hi), alpha=0.6,
               label=f"after ({sol.rms_after:.4f} px RMS)")
    ax[0].set_xlabel("edge point residual [px]")
    ax[0].set_ylabel("points")
    ax[0].legend()
    M = obs.num_configs
    rb, ra = np.zeros(M), np.zeros(M)
    cnt = np.bincount(obs.config, minlength=M).clip(min=1)
    cnt_used = np.bincount(obs.config[sol.used], minlength=M).clip(min=1)
    np.add.at(rb, obs.config, sol.residual_before ** 2)
    np.add.at(ra, obs.config[sol.used], sol.residual_after[sol.used] ** 2)
    x = np.arange(1, M + 1)
    ax[1].bar(x - 0.2, np.sqrt(rb / cnt), 0.4, label="before")
    ax[1].bar(x + 0.2, np.sqrt(ra / cnt_used), 0.4, label="after (edges used)")
    ax[1].set_yscale("log")
    ax[1].set_xlabel("configuration")
    ax[1].set_ylabel("RMS residual [px]")
    ax[1].legend()
    fig.suptitle("par4 calibrate solve: edge residuals before and after")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def single_threaded_blas() -> None:
    """One BLAS thread for this process, when numpy is not loaded yet: least_squares' SVD of the
    13000 x 41 Jacobian takes 0.1 s on one thread and 1.2 s on two contended ones (2-core host)."""
    import os

    if "numpy" not in sys.modules:
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")


def run_solve(args: argparse.Namespace) -> int:
    single_threaded_blas()
    from par4_description.calibration import (
        ANGLES,
        IDX,
        CalibrationError,
        Observations,
        calibration_header,
        solve,
        write_calibrated,
    )
    from par4_description.params import ParamError, default_params_path

    log = None if args.quiet else (lambda m: print(m, flush=True))
    try:
        model = _load(args.params)
        obs = Observations.load(args.data)
        sol = solve(obs, model, estimate_k1=args.k1, fixed=tuple(args.fix), loss=args.loss, f_scale=args.f_scale,
                    log=log)
        header = calibration_header(sol, args.data, str(args.params or default_params_path()))
        write_calibrated(args.output, sol, header)
        if args.report:
            with open(args.report, "w", encoding="utf-8") as f:
                json.dump(sol.report(), f, indent=1)
        if args.figure:
            _figure(args.figure, sol, obs)
    except (ParamError, CalibrationError, ValueError, OSError) as exc:
        return _error(str(exc))
    if log:
        s = sol.ident.singular_values
        log(f"singular values (px per mm / mrad): {s[0]:.3g} .. {s[-1]:.3g}, "
            f"condition number {sol.ident.condition:.3g}")
        held = [u["fixed"] for u in sol.ident.unobservable]
        log(f"not observable, held at the model's values: {', '.join(held) or 'none'}")
        for name in ("camera.x", "camera.roll", "P1.x", "l1", "L1", "dq1", "h", "k1"):
            if name in sol.std:
                unit = "deg" if IDX[name] in ANGLES else ("" if name == "k1" else "mm")
                val = sol.std[name] * (180.0 / math.pi if unit == "deg" else (1e3 if unit == "mm" else 1.0))
                log(f"  std {name}: {val:.3g} {unit}")
    print(f"wrote {args.output}")
    return 0


def run_check(args: argparse.Namespace) -> int:
    from par4_description.calibration import (
        CalibrationError,
        Observations,
        effective_errors,
        error_summary,
        outlier_edges,
        residual_stats,
        vector_from_params,
    )
    from par4_description.params import ParamError

    try:
        obs = Observations.load(args.data)
        before, after = _load(args.before), _load(args.params)
        bad = outlier_edges(obs, after)  # edges on the wrong bar (over 1 px after): out of both, counted
        sb, sa = residual_stats(obs, before, bad), residual_stats(obs, after, bad)
        out: dict[str, Any] = {
            "configurations": obs.num_configs, "points": len(obs.points), "points_left_out": int(bad.sum()),
            "before": {k: sb[k] for k in ("point_rms_px", "line_rms_px", "line_max_px")},
            "after": {k: sa[k] for k in ("point_rms_px", "line_rms_px", "line_max_px")},
        }
        if args.world:
            world = _load(args.world)
            vw, v0 = vector_from_params(world), vector_from_params(before)
            eb = effective_errors(vector_from_params(before), vw, v0)
            ea = effective_errors(vector_from_params(after), vw, v0)
            out["errors_before"], out["errors_after"] = error_summary(eb), error_summary(ea)
            out["errors_after_each"] = ea
            if args.gauged_world:
                from par4_description.calibration import gauge_params
                from par4_description.world import write_world

                ref = args.before or "the packaged model"
                header = (f"# The world {args.world} expressed in the calibration gauge of {ref} "
                          "(par4 calibrate check): the same robot and camera, F_b and C4 moved.\n")
                write_world(args.gauged_world, gauge_params(world, before), header)
        elif args.gauged_world:
            raise ValueError("--gauged-world needs --world")
    except (ParamError, CalibrationError, ValueError, OSError) as exc:
        return _error(str(exc))
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"{obs.num_configs} held-out configurations, {len(obs.points)} edge points "
          f"({out['points_left_out']} left out: edges over 1 px RMS under --params, a tracker on the wrong bar)")
    print("| | point RMS [px] | line RMS [px] | line max [px] |\n|---|---|---|---|")
    for k in ("before", "after"):
        r = out[k]
        print(f"| {k} | {r['point_rms_px']:.4f} | {r['line_rms_px']:.4f} | {r['line_max_px']:.4f} |")
    if "errors_after" in out:
        print("\nworst error against the world (gauge of the model; P_i1, b_i1 are the observed legs' points):")
        print("| | lengths, points [mm] | camera [mm] | camera [deg] | motor axes [deg] | joint offsets [deg] | k1 |")
        print("|---|---|---|---|---|---|---|")
        for k in ("before", "after"):
            e = out[f"errors_{k}"]
            print(f"| {k} | {e['lengths_points_mm']:.4f} | {e['camera_position_mm']:.4f} | {e['camera_angle_deg']:.5f} "
                  f"| {e['axis_angle_deg']:.5f} | {e['joint_offset_deg']:.5f} | {e['k1']:.2g} |")
        each = ", ".join(f"{k} {v:+.4f}" for k, v in out["errors_after_each"].items())
        print("\neach parameter after [mm, deg]: " + each)
    return 0

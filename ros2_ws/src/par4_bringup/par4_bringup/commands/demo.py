"""`par4 demo`: the whole loop on a scenario, recorded to a bag, with a report."""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="run sim, vision, servo and recorder on a scenario, record a bag and write a report",
        description="Closed-loop visual servoing demo. Prints progress, stops when the servo reports "
        "converged (or at --timeout, or on Ctrl-C, which stops the robot and keeps the bag).",
    )
    p.add_argument("--scenario", default="general", help="scenario of the parameter file: rotation | general")
    p.add_argument("--goal", nargs=4, type=float, metavar=("X", "Y", "Z", "THETA_DEG"), help="any other goal pose")
    p.add_argument("--start", nargs=4, type=float, metavar=("X", "Y", "Z", "THETA_DEG"), help="start pose")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--camera-rate", type=float, default=None,
                   help="camera rate [Hz] (default: 250 in lockstep; in realtime the highest rate this machine "
                        "holds by par4 doctor's budget, with --view the view's process in it, at most 250)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="image noise sigma [grey levels]")
    p.add_argument("--feature-space", choices=("camera", "pixel"), default="camera")
    p.add_argument("--goal-source", choices=("model", "image"), default="image",
                   help="desired edges: detected in the image at the goal (teach by showing, default) or the model's")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="realtime mode: SCHED_FIFO priority of sim and vision (1-99; 0: normal "
                        "scheduling; default 10, normal scheduling where not permitted); the servo runs 10 "
                        "above them (at most 99), so that its watchdog runs while they are busy")
    p.add_argument("--timeout", type=float, default=120.0, help="wall-clock limit [s]")
    p.add_argument("--params", default="", help="robot/camera parameter file (default: the packaged one)")
    p.add_argument("--world", default="", metavar="FILE",
                   help="parameter file of the simulated robot and camera (e.g. from par4 world); default: the model")
    p.add_argument("--world-seed", type=int, default=None, metavar="N",
                   help="draw the world with par4 world's default magnitudes and seed N into the run folder")
    p.add_argument("--teach", choices=("pose", "joint"), default=None,
                   help="teach by showing in the world through the servo's capture_goal, the robot placed at "
                        "the goal pose (pose, the default with a world) or at the model's IGM of it (joint)")
    p.add_argument("--output", default="runs", help="folder for run folders (default: ./runs)")
    p.add_argument("--no-report", action="store_true", help="do not write the report")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--record-image-every", type=int, default=1, metavar="N",
                   help="the bag holds one camera image in N (default 1: all; the bag metadata says N); "
                        "every other topic at its full rate")
    p.add_argument("--view", action="store_true",
                   help="serve the loop to Foxglove (WebSocket on 127.0.0.1, see --view-port) while it runs")
    p.add_argument("--view-port", type=int, default=8765, help="port of the --view server (default 8765)")
    p.add_argument("--view-image-every", type=int, default=None, metavar="N",
                   help="--view sends one camera image in N (default: every image in lockstep and up to "
                        "100 Hz in realtime, ceil(rate / 100) above); the small messages always at the full rate")
    p.add_argument("--view-image-scale", type=int, default=1, metavar="N",
                   help="--view divides each side of the images it sends by N (default 1: full size)")
    p.add_argument("--view-niceness", type=int, default=None, metavar="N",
                   help="nice value of the --view node (default: 0 in realtime with --rt-priority > 0, "
                        "which puts the loop above it anyway; 10 otherwise)")
    p.add_argument("--view-rt-priority", type=int, default=None, metavar="N",
                   help="SCHED_FIFO priority of the --view node (default: 1 in realtime with --rt-priority > 0, "
                        "below the loop and above the recorder; 0: normal scheduling at --view-niceness)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from par4_bringup.demo import LOOP_RT_PRIORITY, DemoConfig, main_exit_code, run_demo
    from par4_description.params import ParamError

    config = DemoConfig(
        scenario=args.scenario, goal=tuple(args.goal) if args.goal else None,
        start=tuple(args.start) if args.start else None, mode=args.mode,
        camera_rate=250.0 if args.camera_rate is None else args.camera_rate,
        auto_rate=args.camera_rate is None and args.mode == "realtime",
        noise=args.noise, feature_space=args.feature_space,
        goal_source=args.goal_source, timeout=args.timeout, params_file=args.params,
        output=args.output, report=not args.no_report, quiet=args.quiet,
        rt_priority=LOOP_RT_PRIORITY if args.rt_priority is None else args.rt_priority,
        world_file=args.world, world_seed=args.world_seed, teach=args.teach,
        record_image_every=args.record_image_every,
    )  # fmt: skip
    if args.view:
        config.view_port = args.view_port
        config.view_image_every, config.view_image_scale = args.view_image_every, args.view_image_scale
        config.view_niceness, config.view_rt_priority = args.view_niceness, args.view_rt_priority
    try:
        result = run_demo(config)
    except (ParamError, ValueError, FileNotFoundError) as exc:
        print(f"par4 demo: error: {exc}", file=sys.stderr)
        return 2
    return _with_bag_check(result.run_dir, main_exit_code(result))


def _with_bag_check(run_dir: str, code: int) -> int:
    """Print each problem of the run's bag on a prominent line; exit code 3 when only the bag failed."""
    from par4_bringup.bag_health import BAG_INCOMPLETE_EXIT, bag_problems

    problems = bag_problems(run_dir)
    for p in problems:
        print(f"par4 demo: BAG INCOMPLETE: {p}", file=sys.stderr)
    return code or (BAG_INCOMPLETE_EXIT if problems else 0)

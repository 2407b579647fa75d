"""``par4 reprocess BAG --stage vision|servo``: run the vision or control core over a bag, without
ROS, and compare its output with what was recorded (Markdown table, JSON)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from par4_bringup.commands._common import parse_overrides


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("reprocess", help="re-run the vision or control core over a bag and compare")
    p.add_argument("bag", help="bag folder or .mcap file")
    p.add_argument("--stage", required=True, choices=["vision", "servo"])
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting of the stage (vision: a TrackerConfig field, servo: a servo node parameter)")
    p.add_argument("--goal", nargs=4, type=float, metavar=("X", "Y", "Z", "THETA_DEG"),
                   help="servo goal pose (default: the recorded servo/desired_edges, servo/goal_edges, "
                   "servo/goal_pose or metadata)")
    p.add_argument("--params-file", help="robot/camera model (default: the one stored in the bag)")
    p.add_argument("--impl", metavar="MODULE:FACTORY", help="another implementation of the stage")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many images / edges")
    p.add_argument("--output", "-o", help="folder for reprocess_<stage>.md/.json (default: <bag folder>/report)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from par4_bag.reader import BagError, open_bag
    from par4_bag.report import ReportError
    from par4_bringup.reprocess import ReprocessError, write_outputs
    from par4_bringup.reprocess import run as reprocess

    try:
        options = parse_overrides(args.set)
        bag = open_bag(args.bag)
        result = reprocess(bag, args.stage, params_file=args.params_file, impl=args.impl, options=options,
                           goal=args.goal, max_frames=args.max_frames)
        folder = bag.path if bag.path.is_dir() else bag.path.parent
        md, js = write_outputs(result, Path(args.output) if args.output else folder / "report")
    except (BagError, ReprocessError, ReportError, ValueError, TypeError) as exc:
        print(f"par4 reprocess: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"par4 reprocess: error: cannot write the comparison: {exc}", file=sys.stderr)
        return 2
    print(result.markdown().rstrip())
    print(f"\nwritten: {md}, {js}")
    return 0

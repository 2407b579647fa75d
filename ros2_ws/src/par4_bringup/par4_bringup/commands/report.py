"""``par4 report BAG``: the run's figures (PNG) and summary table (Markdown and JSON)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("report", help="figures and a summary table of a recorded run")
    p.add_argument("bag", help="bag folder or .mcap file")
    p.add_argument("--output", "-o", help="folder for the figures and tables (default: <bag folder>/report)")
    p.add_argument("--goal", nargs=4, type=float, metavar=("X", "Y", "Z", "THETA_DEG"),
                   help="goal pose of the true-pose error (default: the bag metadata 'goal', a run.json "
                        "beside the bag, or servo/goal_pose)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from par4_bag.reader import BagError, open_bag
    from par4_bag.report import ReportError, make_report

    try:
        bag = open_bag(args.bag)
        folder = bag.path if bag.path.is_dir() else bag.path.parent
        out = Path(args.output) if args.output else folder / "report"
        result = make_report(bag, out, args.goal)
    except (BagError, ReportError) as exc:
        print(f"par4 report: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"par4 report: error: cannot write the report: {exc}", file=sys.stderr)
        return 2
    print(result.markdown_path.read_text(encoding="utf-8").split("\n![", 1)[0].rstrip())
    print(f"\nreport written to {result.out_dir} ({len(result.figures)} figures, summary.md, summary.json)")
    return 0

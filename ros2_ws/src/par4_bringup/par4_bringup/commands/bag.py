"""``par4 bag info BAG`` (topics, types, counts, rates, duration, size) and ``par4 bag recover BAG``."""

from __future__ import annotations

import argparse
import json
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bag", help="inspect or repair a bag (info, recover)")
    verbs = parser.add_subparsers(dest="bag_command", metavar="VERB")
    info = verbs.add_parser("info", help="topics, types, counts, rates, duration, size (like `ros2 bag info`)")
    info.add_argument("bag", help="bag folder (metadata.yaml + .mcap) or .mcap file")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.set_defaults(func=run_info)
    rec = verbs.add_parser("recover", help="rebuild an indexed, readable bag from a killed recording")
    rec.add_argument("bag", help="bag folder or .mcap file")
    rec.add_argument("--output", "-o", help="write the recovered bag to this new folder (default: in place, "
                     "the damaged file kept as <name>.mcap.truncated)")
    rec.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    rec.set_defaults(func=run_recover)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def _error(message: str) -> int:
    print(f"par4 bag: error: {message}", file=sys.stderr)
    return 2


def run_info(args: argparse.Namespace) -> int:
    from par4_bag.info import format_summary, summarize, summary_dict
    from par4_bag.reader import BagError, open_bag

    try:
        summary = summarize(open_bag(args.bag))
    except BagError as exc:
        return _error(str(exc))
    if args.json:
        print(json.dumps(summary_dict(summary), indent=2))
    else:
        print(format_summary(summary))
        for problem in summary.problems:
            print(f"warning: {problem}", file=sys.stderr)
    return 0


def run_recover(args: argparse.Namespace) -> int:
    from par4_bag.mcap_writer import BagWriteError
    from par4_bag.reader import BagError
    from par4_bag.recover import recover

    try:
        result = recover(args.bag, args.output, args.compression)
    except (BagError, BagWriteError) as exc:
        return _error(str(exc))
    except OSError as exc:
        return _error(f"cannot write the recovered bag: {exc}")
    if result.action == "nothing":
        print(f"{result.bag_dir}: the bag is complete, nothing to recover ({result.messages} messages)")
    elif result.action == "metadata":
        print(f"{result.bag_dir}: the file was complete; metadata.yaml rebuilt ({result.messages} messages)")
    else:
        print(f"{result.bag_dir}: recovered {result.messages} messages on {result.topics} topics")
    for problem in result.problems:
        print(f"note: {problem}", file=sys.stderr)
    return 0


run = run_info

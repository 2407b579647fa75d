"""``par4 replay BAG``: republish a bag's messages with their recorded timing and types.

Rate factor, loop, start offset and duration, topic list or include/exclude regexes, remapping,
optional ``/clock``; SIGUSR1 (or the space bar in a terminal) toggles pause. At the end the
publish-time jitter (publish time minus due time) is printed, and written with ``--stats-json``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("replay", help="republish a bag with its original timing")
    p.add_argument("bag", help="bag folder or .mcap file")
    p.add_argument("--rate", "-r", type=float, default=1.0, help="speed factor (2 = twice as fast)")
    p.add_argument("--loop", "-l", action="store_true", help="start again at the end")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S", help="skip the first S seconds")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="play S seconds of the bag")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (each must be in the bag)")
    p.add_argument("--include", metavar="REGEX", help="only topics matching (re.search)")
    p.add_argument("--exclude", metavar="REGEX", help="not the topics matching (re.search)")
    p.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO", help="publish FROM under the name TO")
    p.add_argument("--clock", type=float, nargs="?", const=100.0, default=0.0, metavar="HZ",
                   help="publish /clock with the bag time (default 100 Hz when given without a value)")
    p.add_argument("--delay", type=float, default=1.0, metavar="S",
                   help="wait S seconds after creating the publishers (discovery) [default 1]")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                   help="then wait up to S seconds for a subscriber on every replayed topic")
    p.add_argument("--no-keys", action="store_true", help="do not read the space bar from the terminal")
    p.add_argument("--stats-json", metavar="FILE", help="write counts and jitter as JSON")
    p.add_argument("--domain", type=int, default=None, help="ROS domain id (default: ROS_DOMAIN_ID)")
    p.set_defaults(func=run)


def _error(message: str) -> int:
    print(f"par4 replay: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    import os

    from par4_bag.reader import BagError, open_bag
    from par4_bag.schedule import SelectionError, parse_remaps

    if not args.rate > 0:
        return _error(f"--rate must be > 0, not {args.rate}")
    if args.start_offset < 0 or (args.duration is not None and args.duration <= 0):
        return _error("--start-offset must be >= 0 and --duration > 0")
    try:
        bag = open_bag(args.bag)
        remap = parse_remaps(args.remap)
    except (BagError, SelectionError) as exc:
        return _error(str(exc))

    from par4_runtime.ros_env import ros_env

    os.environ.update(ros_env(domain_id=args.domain))
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from par4_bag.player import Player, PlayOptions

    opts = PlayOptions(rate=args.rate, loop=args.loop, start_offset=args.start_offset, duration=args.duration,
                       topics=args.topics, include=args.include, exclude=args.exclude, remap=remap,
                       clock_hz=args.clock or 0.0, delay=args.delay, keys=not args.no_keys,
                       wait_subscribers=args.wait_subscribers)
    rclpy.init(args=[sys.argv[0]], signal_handler_options=SignalHandlerOptions.NO)  # our argv is not ROS's
    node = rclpy.create_node("par4_replay")
    try:
        try:
            player = Player(bag, node, opts, log=lambda s: print(s, file=sys.stderr))
        except SelectionError as exc:
            return _error(str(exc))

        def stop(_signum: int, _frame: object) -> None:
            player.stop_requested = True

        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGUSR1, lambda _s, _f: player.request_toggle())
        for topic, why in player.result.skipped.items():
            print(f"warning: not replaying {topic}: {why}", file=sys.stderr)
        result = player.run()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    total = sum(result.published.values())
    j = result.jitter
    print(f"published {total} messages on {len(result.published)} topics in {result.loops} loop(s)"
          + (" (interrupted)" if result.interrupted else ""))
    for topic, n in sorted(result.published.items()):
        print(f"  {topic}: {n}")
    if j.get("count"):
        print(f"timing jitter |publish - due| [ms]: mean {j['mean_ms']:.3f}, p50 {j['p50_ms']:.3f}, "
              f"p99 {j['p99_ms']:.3f}, max {j['max_ms']:.3f}")
    for problem in result.problems:
        print(f"note: {problem}", file=sys.stderr)
    if args.stats_json:
        doc = {"published": dict(result.published), "skipped": result.skipped, "loops": result.loops,
               "clock_messages": result.clock_messages, "interrupted": result.interrupted, "jitter": j}
        with open(args.stats_json, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2)
    return 0 if total or not bag.topics else 1

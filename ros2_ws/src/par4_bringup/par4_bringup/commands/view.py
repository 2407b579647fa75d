"""`par4 view BAG`: serve a recorded run to Foxglove (WebSocket, localhost)."""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "view",
        help="serve a bag to Foxglove over its WebSocket protocol (image with edges, plots, 3D, state)",
        description="Plays the bag to a Foxglove WebSocket server on 127.0.0.1:PORT; open "
        "ws://localhost:PORT in Foxglove with docs/foxglove/par4_layout.json. Ctrl-C stops.",
    )
    p.add_argument("bag", help="bag folder or .mcap file")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765; 0: any free one)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (1: as recorded; 0: as fast as possible)")
    p.add_argument("--loop", action="store_true", help="play again from the start until Ctrl-C")
    p.add_argument("--wait", type=float, default=0.0, metavar="S",
                   help="seconds to wait for a client before playing (default 0)")
    p.add_argument("--image-every", type=int, default=1, metavar="N", help="send one camera image in N (default 1)")
    p.add_argument("--image-scale", type=int, default=1, metavar="N",
                   help="divide each side of the images sent by N (default 1: full size)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    from par4_bag.reader import BagError, open_bag
    from par4_bringup.foxglove_view import ImagePolicy, LoopView
    from par4_bringup.view_bag import play

    if args.speed < 0 or not 0 <= args.port <= 65535:
        print("par4 view: error: --speed must be >= 0 and --port in [0, 65535]", file=sys.stderr)
        return 2
    try:
        policy = ImagePolicy(every=args.image_every, scale=args.image_scale)
    except ValueError as exc:
        print(f"par4 view: error: {exc}", file=sys.stderr)
        return 2
    try:
        bag = open_bag(args.bag)
    except BagError as exc:
        print(f"par4 view: error: {exc}", file=sys.stderr)
        return 2
    try:
        view = LoopView(port=args.port, playback_range=(bag.start_ns or 0, bag.end_ns or 0), policy=policy)
    except Exception as exc:  # the port is taken, for one
        print(f"par4 view: error: cannot start the server on port {args.port}: {exc}", file=sys.stderr)
        return 2
    print(f"par4 view: {args.bag} on ws://127.0.0.1:{view.port} (Ctrl-C stops)", flush=True)
    try:
        time.sleep(max(0.0, args.wait))
        while True:
            n = play(args.bag, view, args.speed)
            print(f"par4 view: {n} messages sent", flush=True)
            if not args.loop:
                break
    except KeyboardInterrupt:
        pass
    finally:
        view.stop()
    return 0

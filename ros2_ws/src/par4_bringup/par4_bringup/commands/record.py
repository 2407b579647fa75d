"""``par4 record``: run the recorder node in this process (``recorder_node`` with these options).

Stop it with Ctrl-C (or SIGTERM): the bag is finished and its ``metadata.yaml`` written.
"""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("record", help="record topics to an MCAP bag (Ctrl-C to stop)")
    p.add_argument("--output", "-o", default="", help="bag folder to create (default ./par4_bag_<UTC time>)")
    p.add_argument("--include", default="", metavar="REGEX", help="record only topics matching (re.search)")
    p.add_argument("--exclude", default="", metavar="REGEX", help="do not record topics matching (re.search)")
    p.add_argument("--include-hidden", action="store_true", help="also record hidden topics")
    p.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    p.add_argument("--chunk-size", type=int, default=4 * 1024 * 1024, metavar="BYTES")
    p.add_argument("--flush-period", type=float, default=0.2, metavar="S",
                   help="longest time data stays in memory before being written [s]")
    p.add_argument("--custom-data", default="", metavar="K=V;K=V", help="stored in the bag metadata")
    p.add_argument("--image-every", type=int, default=1, metavar="N",
                   help="record one message in N of each sensor_msgs/msg/Image topic (default 1: all)")
    p.add_argument("--queue-depth", type=int, default=1000, metavar="N",
                   help="messages per topic the middleware holds while the recorder is behind (default 1000)")
    p.add_argument("--domain", type=int, default=None, help="ROS domain id (default: ROS_DOMAIN_ID)")
    p.set_defaults(func=run)


def recorder_parameters(args: argparse.Namespace) -> dict[str, object]:
    return {
        "output_dir": args.output,
        "include_regex": args.include,
        "exclude_regex": args.exclude,
        "include_hidden": args.include_hidden,
        "compression": args.compression,
        "chunk_size": args.chunk_size,
        "flush_period": args.flush_period,
        "custom_data": args.custom_data,
        "image_every": args.image_every,
        "queue_depth": args.queue_depth,
    }


def _yaml_arg(value: object) -> str:
    """A ``-p name:=value`` value rcl reads back as the same type (strings single-quoted: a regex
    such as ``[ab]`` or ``a: b`` would otherwise be read as YAML list or map)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return repr(value)


def recorder_ros_args(params: dict[str, object]) -> list[str]:
    args = ["--ros-args"]
    for key, value in params.items():
        args += ["-p", f"{key}:={_yaml_arg(value)}"]
    return args


def run(args: argparse.Namespace) -> int:
    import os

    from par4_runtime.ros_env import ros_env

    os.environ.update(ros_env(domain_id=args.domain))
    from par4_bag import recorder_node

    return recorder_node.main(recorder_ros_args(recorder_parameters(args)))

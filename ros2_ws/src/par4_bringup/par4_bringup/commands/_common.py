"""Helpers shared by several `par4` subcommands (not a subcommand: the name starts with '_')."""

from __future__ import annotations

import argparse
from typing import Any


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--params FILE`` and ``--set KEY=VALUE`` (repeatable): the model a subcommand loads."""
    p.add_argument("--params", metavar="FILE", default=None, help="parameter file (default: the packaged par4.yaml)")
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a robot/camera parameter, dotted key and YAML value, e.g. camera.fx=900 (repeatable)",
    )


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``--set KEY=VALUE`` items -> {dotted key: YAML value} for ``load_params(overrides=...)``."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ValueError(f"--set {key}: value {text!r} is not valid YAML") from None
    return out

"""Subcommands of `par4` (one module each, discovered by par4_bringup.cli)."""

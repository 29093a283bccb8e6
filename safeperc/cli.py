"""Subcommands of the `rulebook` command that need the simulator or the detector.

Registered as the entry point `safeperc` of the group `rulebook.commands` (pyproject.toml): rulebook/cli.py
loads it for any command that is not the language's own, and calls `register`, which hands the argparse
sub-parsers to each safeperc sub-package in turn. The language never names safeperc.
"""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add every safeperc subcommand (sim, pretrain, detect, train, eval) to `subparsers`."""
    from safeperc.detector.cli import register as register_detector

    register_detector(subparsers)
    from safeperc.world.cli import register as register_world

    register_world(subparsers)
    from safeperc.rl.cli import register as register_rl

    register_rl(subparsers)

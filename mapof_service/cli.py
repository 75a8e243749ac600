"""The ``mapof-service`` command line: one sub-command per module in ``mapof_service.commands``.

Each command module exposes ``HELP`` (one line), ``configure(parser)`` to add its arguments, and
``run(args) -> int`` (the exit code). Modules keep heavy imports (MAVSDK, Zenoh, matplotlib)
inside ``run`` so that ``mapof-service --help`` and light commands start fast on a Pi.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Protocol, cast

#: (sub-command, module under ``mapof_service.commands``). Add new commands here.
COMMANDS: tuple[tuple[str, str], ...] = (
    ("simulate", "simulate"),
    ("health", "health"),
    ("sim-vehicle", "sim_vehicle"),
    ("run", "run"),
    ("check-config", "check_config"),
    ("schema", "schema"),
    ("plot", "plot"),
    ("demo", "demo"),
)


class _CommandModule(Protocol):
    HELP: str

    def configure(self, parser: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every registered sub-command."""
    parser = argparse.ArgumentParser(
        prog="mapof-service",
        description="MAPOF collision avoidance for ArduPilot drones (MAVSDK + Zenoh).",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS:
        module = cast(
            _CommandModule, importlib.import_module(f"mapof_service.commands.{module_name}")
        )
        sub = subparsers.add_parser(name, help=module.HELP, description=module.HELP)
        module.configure(sub)
        sub.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mapof-service`` console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

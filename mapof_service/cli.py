"""The ``mapof-service`` command line: one sub-command per module in ``mapof_service.commands``.

Each command module exposes ``HELP`` (one line), ``configure(parser)`` to add its arguments, and
``run(args) -> int`` (the exit code). Modules keep heavy imports (MAVSDK, Zenoh, matplotlib)
inside ``run`` so that ``mapof-service --help`` and light commands start fast on a Pi.
"""

from __future__ import annotations

import argparse
import importlib
import re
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
    ("export", "export"),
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


#: A value that starts like a negative number and goes on as a list: ``-35.36,149.16,584``.
_NEGATIVE_LIST = re.compile(r"^-\d[\d.]*[,:]")


def join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--opt -35.36,149.16,584`` → ``--opt=-35.36,149.16,584``.

    argparse takes a separate word that starts with ``-`` for an option unless it is a plain
    negative number, so ``--home -35.36,149.16,584`` (as the help shows it) failed with
    "expected one argument". No option of ours starts with a digit, so joining is unambiguous.
    """
    words = list(argv)
    out: list[str] = []
    index = 0
    while index < len(words):
        word = words[index]
        following = words[index + 1] if index + 1 < len(words) else ""
        if word.startswith("--") and "=" not in word and _NEGATIVE_LIST.match(following):
            out.append(f"{word}={following}")
            index += 2
        else:
            out.append(word)
            index += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mapof-service`` console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        return int(args._run(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

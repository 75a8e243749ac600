"""Print, check or write the mission state diagram generated from ``mission.machine.TABLE``.

    python scripts/state_diagram.py            # print the mermaid diagram
    python scripts/state_diagram.py --check    # exit 1 if docs/service.md's diagram differs
    python scripts/state_diagram.py --write    # replace the diagram in docs/service.md

The diagram in docs/service.md is the first fenced ``mermaid`` block starting with
``stateDiagram-v2``; ``tests/mission/test_machine.py`` fails when it is out of date.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from mapof_service.mission.machine import mermaid_diagram

DOC = Path(__file__).resolve().parents[1] / "docs" / "service.md"
_BLOCK = re.compile(r"(```mermaid\n)stateDiagram-v2\n.*?(```)", re.DOTALL)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="compare with docs/service.md")
    mode.add_argument("--write", action="store_true", help="update docs/service.md")
    args = parser.parse_args(argv)
    diagram = mermaid_diagram()
    if not (args.check or args.write):
        print(diagram, end="")
        return 0
    text = DOC.read_text(encoding="utf-8")
    if not _BLOCK.search(text):
        print(f"{DOC}: no ```mermaid stateDiagram-v2 block", file=sys.stderr)
        return 2
    updated = _BLOCK.sub(lambda m: m.group(1) + diagram + m.group(2), text, count=1)
    if args.check:
        if updated != text:
            print(f"{DOC}: the state diagram is out of date (run with --write)", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(updated, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

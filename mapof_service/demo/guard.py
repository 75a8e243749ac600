"""Exec a command that gets SIGTERM when the demo dies: ``python -m mapof_service.demo.guard``.

Usage: ``python -m mapof_service.demo.guard PARENT_PID COMMAND [ARGS...]``. On Linux it sets
``PR_SET_PDEATHSIG`` (kept across ``execve``) so that the service processes the demo starts are
told to stop even if the demo itself is SIGKILLed; it exits 1 at once if the parent is already
gone. Elsewhere it just execs the command.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Sequence

_PR_SET_PDEATHSIG = 1


def main(argv: Sequence[str]) -> int:
    """Arm the parent-death signal, check the parent, exec the command (returns only on error)."""
    if len(argv) < 2 or not argv[0].isdigit():
        print("usage: python -m mapof_service.demo.guard PARENT_PID COMMAND [ARGS...]",
              file=sys.stderr)
        return 2
    parent_pid = int(argv[0])
    command = list(argv[1:])
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            print(f"guard: prctl failed (errno {ctypes.get_errno()})", file=sys.stderr)
        if os.getppid() != parent_pid:
            return 1
    os.execv(command[0], command)
    return 1  # not reached


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

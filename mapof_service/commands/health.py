"""``mapof-service health``: exit 0 only while the running service's control loop ticks.

Reads the health file the service refreshes (see :mod:`mapof_service.mission.health`) and
prints one line. Used as the Docker ``HEALTHCHECK`` and by hand on the companion computer.
Exit codes: 0 healthy, 1 unhealthy (missing, stale, stopped or unreadable file), 2 bad
arguments.
"""

from __future__ import annotations

import argparse

HELP = "Check that a running mapof-service loop is ticking (exit 0 if healthy, 1 if not)."


def configure(parser: argparse.ArgumentParser) -> None:
    """Add ``--file`` and ``--max-age-s``."""
    parser.add_argument(
        "--file",
        metavar="PATH",
        default=None,
        help="health file written by the service (default: $MAPOF_HEALTH_FILE or "
        "/run/mapof-service/health.json)",
    )
    parser.add_argument(
        "--max-age-s",
        metavar="S",
        type=float,
        default=None,
        help="fail if the loop has not refreshed the file for longer than S seconds (default 5)",
    )


def run(args: argparse.Namespace) -> int:
    """Check the health file; print the verdict; return 0 if healthy, else 1."""
    from mapof_service.mission.health import (  # keep `--help` light
        DEFAULT_MAX_AGE_S,
        check_health,
        default_health_path,
    )

    path = default_health_path() if args.file is None else args.file
    max_age_s = DEFAULT_MAX_AGE_S if args.max_age_s is None else float(args.max_age_s)
    if not max_age_s > 0:
        print(f"mapof-service health: --max-age-s={max_age_s!r} must be > 0")
        return 2
    ok, message = check_health(path, max_age_s)
    print(message)
    return 0 if ok else 1

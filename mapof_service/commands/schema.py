"""``mapof-service schema``: print the JSON Schema of the service config."""

from __future__ import annotations

import argparse

HELP = "Print the JSON Schema of the service config."


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument("--indent", type=int, default=2, help="JSON indentation")


def run(args: argparse.Namespace) -> int:
    """Print the schema; exit 0."""
    import json

    from mapof_service.config import ServiceConfig

    print(json.dumps(ServiceConfig.model_json_schema(), indent=args.indent))
    return 0

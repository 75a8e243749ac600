"""Turning pydantic validation errors into one readable message that names keys and values."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError


def describe_validation_error(error: ValidationError, source: str) -> str:
    """Render ``error`` as ``source: path.to.key: message (got value)`` lines, no traceback."""
    lines = [f"{source}: {error.error_count()} error(s)"]
    for item in error.errors(include_url=False):
        path = ".".join(str(part) for part in item["loc"]) or "(top level)"
        message = item["msg"]
        if item["type"] == "missing":
            lines.append(f"  {path}: {message}")
        else:
            lines.append(f"  {path}: {message} (got {item.get('input')!r})")
    return "\n".join(lines)


class InputFileError(ValueError):
    """A YAML input file cannot be read, is not YAML, or is not a mapping; names the file."""


def read_yaml_mapping(path: Path, *, empty_ok: bool = False) -> dict[str, Any]:
    """Read ``path`` as YAML and return its top-level mapping.

    Raises ``InputFileError`` (or the subclass the caller catches) naming the file and what is
    wrong. An empty file is an empty mapping when ``empty_ok`` (a config made of defaults and
    environment overrides), else an error.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise InputFileError(f"{path}: cannot read: {error.strerror}") from error
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise InputFileError(f"{path}: not valid YAML: {error}") from error
    if data is None and empty_ok:
        return {}
    if not isinstance(data, dict):
        kind = type(data).__name__
        raise InputFileError(f"{path}: expected a mapping at the top level, got {kind}")
    return data

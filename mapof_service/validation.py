"""Turning pydantic validation errors into one readable message that names keys and values."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

_FIELD_FIRST = re.compile(
    r"^(?:Value error, )?(?P<field>[a-z_]+(?:\.[a-z_0-9]+)+) = (?P<value>\S+)"
)
"""Whole-model checks name their field first: ``control.max_speed_m_s = 4.0 m/s ...``."""


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def describe_validation_error(error: ValidationError, source: str) -> str:
    """Render ``error`` as one ``source: path.to.key: message (value: ...)`` line per error.

    Errors raised by a whole-model validator carry no location; when their message starts with
    ``field.path = value`` that path is used, so every line names the key. No traceback.
    """
    lines = [f"{source}: {error.error_count()} error(s)"]
    for item in error.errors(include_url=False):
        location = ".".join(str(part) for part in item["loc"])
        message = item["msg"]
        if not location:
            match = _FIELD_FIRST.match(message)
            if match is None:
                lines.append(f"  (top level): {message.removeprefix('Value error, ')}")
                continue
            location, value = match.group("field"), match.group("value")
            lines.append(f"  {location}: {message.removeprefix('Value error, ')} (value: {value})")
        elif item["type"] == "missing":
            lines.append(f"  {location}: {message}")
        else:
            lines.append(f"  {location}: {message} (value: {_shown(item.get('input'))})")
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

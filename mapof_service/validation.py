"""Turning pydantic validation errors into one readable message that names keys and values."""

from __future__ import annotations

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

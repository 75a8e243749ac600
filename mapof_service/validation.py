"""Reading input files safely, and turning validation errors into one readable message.

Every YAML file the project reads (service configs, scenarios, fleet files, GCS settings and
obstacle files) goes through :func:`read_yaml_document`: at most :data:`MAX_YAML_BYTES`, UTF-8,
no aliases (a "billion laughs" document expands a few hundred bytes into gigabytes), no
duplicate keys (YAML would keep the last one silently). Each refusal is one
:class:`InputFileError` naming the file, and the key or line where it applies.
"""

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


#: Largest YAML input file read, bytes (the shipped configs are ~3 KiB).
MAX_YAML_BYTES = 1 << 20


class _RefusedYaml(yaml.YAMLError):
    """A construct the strict loader refuses (alias, duplicate key)."""


class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses aliases and duplicate mapping keys."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()  # type: ignore[no-untyped-call]
            raise _RefusedYaml(
                f"line {event.start_mark.line + 1}: alias *{event.anchor} refused "
                "(aliases are not allowed: they can expand a small file without bound)"
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node: Any, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:  # unhashable key: let PyYAML report it
                continue
            line = key_node.start_mark.line + 1
            if first is not None:
                raise _RefusedYaml(
                    f"line {line}: duplicate key {key!r} (first at line {first})"
                )
            seen[key] = line
        mapping: dict[Any, Any] = super().construct_mapping(node, deep=deep)
        return mapping


def read_input_bytes(path: Path, *, max_bytes: int, what: str) -> bytes:
    """The bytes of ``path``, at most ``max_bytes`` (:class:`InputFileError` naming the file)."""
    try:
        with path.open("rb") as stream:
            raw = stream.read(max_bytes + 1)
    except OSError as error:
        raise InputFileError(f"{path}: cannot read: {error.strerror or error}") from error
    if len(raw) > max_bytes:
        raise InputFileError(f"{path}: larger than the {max_bytes} bytes allowed for {what}")
    return raw


def read_yaml_document(path: Path, *, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """Read ``path`` as one YAML document, strictly (see the module docstring).

    Raises :class:`InputFileError` naming the file for an unreadable, too large, non-UTF-8 or
    invalid file, an alias or a duplicate key. An empty document is ``None``.
    """
    raw = read_input_bytes(path, max_bytes=max_bytes, what="a YAML file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise InputFileError(
            f"{path}: not UTF-8 text (byte 0x{raw[error.start]:02x} at offset {error.start})"
        ) from error
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except _RefusedYaml as error:
        raise InputFileError(f"{path}: {error}") from error
    except yaml.YAMLError as error:
        raise InputFileError(f"{path}: not valid YAML: {error}") from error
    except RecursionError as error:
        raise InputFileError(f"{path}: nested too deeply") from error


def read_yaml_mapping(path: Path, *, empty_ok: bool = False) -> dict[str, Any]:
    """Read ``path`` as YAML and return its top-level mapping.

    Raises ``InputFileError`` (or the subclass the caller catches) naming the file and what is
    wrong. An empty file is an empty mapping when ``empty_ok`` (a config made of defaults and
    environment overrides), else an error.
    """
    data = read_yaml_document(path)
    if data is None and empty_ok:
        return {}
    if not isinstance(data, dict):
        kind = type(data).__name__
        raise InputFileError(f"{path}: expected a mapping at the top level, got {kind}")
    return data

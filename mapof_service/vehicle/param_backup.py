"""The FCU parameters' original values, persisted before the service changes them.

The service writes a few ArduCopter parameters at start-up (speed, GUIDED timeout, RTL altitude,
optionally the acceleration and jerk limits) and restores them at a clean shutdown. The value a
parameter had *before the first change* is written to a small JSON file first, so a service that
crashed and was restarted finds its own values on the FCU and still restores the operator's:
an entry already in the file is never replaced by what the FCU shows now.

File format (atomic writes; the file is removed once everything is restored)::

    {"system_id": 1, "params": {"WPNAV_SPEED": {"value": 1000.0, "is_int": false}, ...}}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from peers.signing import atomic_write_json


class OriginalParamsError(ValueError):
    """The originals file cannot be read or belongs to another vehicle (the message says which)."""


@dataclass(frozen=True, slots=True)
class OriginalParam:
    """One parameter's value before the service changed it, in the autopilot's own units."""

    name: str
    value: float
    is_int: bool


class OriginalParams:
    """Original values of the parameters this service changed on one FCU.

    ``path=None`` keeps them in memory only (tests, benches without a state directory).
    """

    def __init__(self, path: Path | None, system_id: int) -> None:
        """Load ``path`` if it exists; raise ``OriginalParamsError`` when it is unusable."""
        self.path = path
        self.system_id = system_id
        self._params: dict[str, OriginalParam] = {}
        if path is not None and path.exists():
            self._params = _load(path, system_id)

    @property
    def recovered(self) -> bool:
        """Whether originals from an earlier run (not restored then) are held."""
        return bool(self._params)

    def get(self, name: str) -> OriginalParam | None:
        """The original of ``name``, if the service changed it."""
        return self._params.get(name)

    def remember(self, name: str, value: float, *, is_int: bool) -> OriginalParam:
        """Record ``value`` as the original of ``name`` unless one is already held; persist it.

        Returns the original now held (the earlier one when there was one).
        """
        held = self._params.get(name)
        if held is not None:
            return held
        if not math.isfinite(value):
            raise ValueError(f"original value of {name} must be finite, got {value!r}")
        entry = OriginalParam(name, float(value), is_int)
        params = {**self._params, name: entry}
        self._save(params)
        self._params = params
        return entry

    def forget(self, name: str) -> None:
        """Drop ``name`` (it was restored); the file goes when nothing is left."""
        if name not in self._params:
            return
        params = {k: v for k, v in self._params.items() if k != name}
        self._save(params)
        self._params = params

    def all(self) -> list[OriginalParam]:
        """Every held original, in the order they were recorded."""
        return list(self._params.values())

    def _save(self, params: dict[str, OriginalParam]) -> None:
        if self.path is None:
            return
        if not params:
            self.path.unlink(missing_ok=True)
            return
        data = {
            "system_id": self.system_id,
            "params": {p.name: {"value": p.value, "is_int": p.is_int} for p in params.values()},
        }
        atomic_write_json(self.path, data)


def _load(path: Path, system_id: int) -> dict[str, OriginalParam]:
    try:
        data: Any = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not isinstance(data.get("params"), dict):
            raise ValueError('expected {"system_id": N, "params": {NAME: {"value", "is_int"}}}')
        params: dict[str, OriginalParam] = {}
        for name, entry in data["params"].items():
            if not (
                isinstance(entry, dict)
                and isinstance(entry.get("value"), int | float)
                and not isinstance(entry.get("value"), bool)
                and math.isfinite(entry["value"])
                and isinstance(entry.get("is_int"), bool)
            ):
                raise ValueError(f"entry {name!r} is not {{'value': number, 'is_int': bool}}")
            params[str(name)] = OriginalParam(str(name), float(entry["value"]), entry["is_int"])
    except (OSError, ValueError) as exc:
        raise OriginalParamsError(
            f"original_params_path={str(path)!r} is unreadable ({exc}); the FCU may still carry "
            "the service's values: check them, then delete the file"
        ) from exc
    if data.get("system_id") != system_id:
        raise OriginalParamsError(
            f"original_params_path={str(path)!r} holds system_id={data.get('system_id')!r}, "
            f"this FCU is {system_id}"
        )
    return params


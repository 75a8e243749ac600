"""Every Zenoh key expression of the fleet bus: the one module that builds or parses them.

Layout (``<fleet>``, ``<id>`` and ``<gcs id>`` are single key chunks matching
:data:`peers.wire.ID_PATTERN`)::

    mapof/<fleet>/uav/<id>/state        put       UavState JSON (drone -> everyone)
    mapof/<fleet>/uav/<id>/status       put       UavStatus JSON, <= 2 Hz (display only)
    mapof/<fleet>/uav/<id>/cmd          queryable MissionCommand query -> CommandAck reply
    mapof/<fleet>/obstacles             put       ObstacleMap JSON (GCS -> everyone, informational)
    mapof/<fleet>/alive/<id>            liveliness token of a drone
    mapof/<fleet>/alive/gcs/<gcs id>    liveliness token of a *supervising* GCS process

``gcs`` is reserved and cannot be a drone id, so ``alive/<id>`` and ``alive/gcs/<gcs id>`` never
collide (they also differ in chunk count).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from peers.wire import ID_PATTERN

ROOT = "mapof"
RESERVED_UAV_IDS = frozenset({"gcs"})
_ID_RE = re.compile(ID_PATTERN)


class InvalidIdError(ValueError):
    """An identifier that cannot be used as a key chunk (the message names field and value)."""


def validate_id(field: str, value: str) -> str:
    """Return ``value`` if it is a valid fleet/UAV/GCS id, else raise naming ``field``.

    Ids are 1-64 characters of ``A-Z a-z 0-9 _ -``, starting with a letter or digit, so they
    contain no key-expression syntax (``*``, ``/``, ``$``, ``?``, ``#``).
    """
    if not isinstance(value, str) or not _ID_RE.fullmatch(value):
        raise InvalidIdError(
            f"{field}={value!r} is not a valid id (1-64 chars of A-Z a-z 0-9 _ -, "
            "starting with a letter or digit)"
        )
    return value


def validate_uav_id(value: str, field: str = "uav_id") -> str:
    """Validate a drone id (also refusing the reserved ``gcs``)."""
    validate_id(field, value)
    if value in RESERVED_UAV_IDS:
        raise InvalidIdError(f"{field}={value!r} is reserved")
    return value


def uav_state(fleet: str, uav_id: str) -> str:
    """Key a drone publishes its :class:`~peers.wire.UavState` on."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/uav/{validate_uav_id(uav_id)}/state"


def uav_status(fleet: str, uav_id: str) -> str:
    """Key a drone publishes its display-only :class:`~peers.wire.UavStatus` on."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/uav/{validate_uav_id(uav_id)}/status"


def all_uav_statuses(fleet: str) -> str:
    """Key expression matching every drone's status in ``fleet``."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/uav/*/status"


def all_uav_states(fleet: str) -> str:
    """Key expression matching every drone's state in ``fleet``."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/uav/*/state"


def uav_cmd(fleet: str, uav_id: str) -> str:
    """Key of a drone's command queryable."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/uav/{validate_uav_id(uav_id)}/cmd"


def all_uav_cmds(fleet: str) -> str:
    """Key expression addressing every drone's command queryable in ``fleet``."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/uav/*/cmd"


def obstacles(fleet: str) -> str:
    """Key of the fleet-wide obstacle map."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/obstacles"


def uav_alive(fleet: str, uav_id: str) -> str:
    """Liveliness token key of a drone."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/alive/{validate_uav_id(uav_id)}"


def gcs_alive(fleet: str, gcs_id: str) -> str:
    """Liveliness token key of a GCS process."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/alive/gcs/{validate_id('gcs_id', gcs_id)}"


def all_alive(fleet: str) -> str:
    """Key expression matching every liveliness token (drones and GCS) of ``fleet``."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/alive/**"


def all_uavs_alive(fleet: str) -> str:
    """Key expression matching every drone's liveliness token (not the GCS ones)."""
    return f"{ROOT}/{validate_id('fleet', fleet)}/alive/*"


@dataclass(frozen=True, slots=True)
class AliveKey:
    """A parsed liveliness key: who holds the token."""

    kind: Literal["uav", "gcs"]
    id: str


def parse_alive(fleet: str, key: str) -> AliveKey | None:
    """Parse a liveliness key of ``fleet``; ``None`` if it is not one of ours."""
    parts = key.split("/")
    if len(parts) < 4 or parts[:3] != [ROOT, fleet, "alive"]:
        return None
    rest = parts[3:]
    if len(rest) == 1 and _ID_RE.fullmatch(rest[0]) and rest[0] not in RESERVED_UAV_IDS:
        return AliveKey("uav", rest[0])
    if len(rest) == 2 and rest[0] == "gcs" and _ID_RE.fullmatch(rest[1]):
        return AliveKey("gcs", rest[1])
    return None


def parse_uav_key(
    fleet: str, key: str, leaf: Literal["state", "cmd", "status"]
) -> str | None:
    """Return the drone id of ``mapof/<fleet>/uav/<id>/<leaf>``, ``None`` if ``key`` is not one."""
    parts = key.split("/")
    if len(parts) != 5 or parts[:3] != [ROOT, fleet, "uav"] or parts[4] != leaf:
        return None
    uav_id = parts[3]
    if not _ID_RE.fullmatch(uav_id) or uav_id in RESERVED_UAV_IDS:
        return None
    return uav_id

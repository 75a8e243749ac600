"""The static checks ``run`` needs before it starts, shared with ``check-config``.

:func:`static_check_errors` looks at everything a config names that can be checked without the
network or the flight controller: the GCS public key loads, the replay counter store (if it
exists) parses, every TLS / usrpwd / ACL file is readable, Zenoh accepts the whole session
configuration, and the goal is not inside a static obstacle's security circle (the one goal
check, :func:`mapof_service.core.goals.check_goal`). ``check-config`` prints every error and
exits 2; ``run`` does the same before it opens anything, so a config fault never becomes a
traceback.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import NamedTuple

from mapof_service.config import PointConfig, ServiceConfig
from mapof_service.core.frames import LocalFrame
from mapof_service.core.goals import check_goal


def _readable(field: str, path: Path | None) -> str | None:
    if path is None:
        return None
    try:
        with path.open("rb") as stream:
            stream.read(1)
    except OSError as exc:
        return f"{field}: {str(path)!r}: cannot read: {exc.strerror or exc}"
    return None


def _local(frame: LocalFrame, point: PointConfig) -> tuple[float, float]:
    if point.x_m is not None and point.y_m is not None:
        return (point.x_m, point.y_m)
    assert point.lat_deg is not None and point.lon_deg is not None  # PointConfig checks it
    return frame.to_local(point.lat_deg, point.lon_deg)


def static_check_errors(config: ServiceConfig) -> list[str]:
    """Every static problem of ``config`` as ``field: message`` lines (empty: ready to run)."""
    from peers.config import ZenohConfigError
    from peers.signing import CounterStore, load_public_key

    errors: list[str] = []
    signing = config.signing
    if not signing.insecure:
        try:
            assert signing.gcs_public_key_path is not None  # SigningConfig requires it
            load_public_key(signing.gcs_public_key_path)
        except ValueError as exc:
            errors.append(f"signing.{exc}")
        store = signing.counter_store_path
        if store is not None and store.exists():
            try:
                CounterStore(store)
            except (OSError, ValueError) as exc:
                errors.append(f"signing.counter_store_path: {str(store)!r}: {exc}")
    zenoh = config.zenoh
    files: list[tuple[str, Path | None]] = [
        ("zenoh.config_file", zenoh.config_file),
        ("zenoh.acl_file_path", zenoh.acl_file_path),
    ]
    if zenoh.tls is not None:
        files += [
            ("zenoh.tls.root_ca_certificate_path", zenoh.tls.root_ca_certificate_path),
            ("zenoh.tls.certificate_path", zenoh.tls.certificate_path),
            ("zenoh.tls.private_key_path", zenoh.tls.private_key_path),
        ]
    if zenoh.usrpwd is not None:
        files += [
            ("zenoh.usrpwd.password_file_path", zenoh.usrpwd.password_file_path),
            ("zenoh.usrpwd.dictionary_file_path", zenoh.usrpwd.dictionary_file_path),
        ]
    file_errors = [error for field, path in files if (error := _readable(field, path))]
    errors += file_errors
    if not file_errors:
        try:
            zenoh.to_zenoh_config()
        except ZenohConfigError as exc:
            errors.append(f"zenoh.{exc}")
    if config.goal is not None:
        frame = LocalFrame(config.origin.lat_deg, config.origin.lon_deg, config.origin.alt_amsl_m)
        own_m = config.control.vehicle_radius_m
        obstacles = [(*_local(frame, o), o.radius_m + own_m) for o in config.obstacles]
        verdict = check_goal(
            _local(frame, config.goal),
            obstacles,
            config.mapof.r_m,
            config.failsafe.geofence_max_distance_m,
        )
        if not verdict:
            errors.append(f"goal: {verdict.reason}")
    return errors


class _Collect(logging.Handler):
    """Keeps the messages logged while a config is validated (they become notes)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


class CheckedConfig(NamedTuple):
    """What :func:`load_checked_config` found: the config (``None`` on errors), errors, notes."""

    config: ServiceConfig | None
    errors: str
    """Every error as printed text (empty when the config is usable)."""
    notes: list[str]
    """Things worth knowing that are not faults (e.g. the paper's condition on the targets)."""


def load_checked_config(path: Path) -> CheckedConfig:
    """Load ``path`` and run every static check; never raises for a config fault.

    Warnings raised while validating (a :class:`~mapof_service.core.law.PaperConditionWarning`)
    become notes, so they are printed as one line naming the doc instead of a raw Python
    warnings line.
    """
    from pydantic import ValidationError

    from mapof_service.config import ConfigFileError, load_config
    from mapof_service.core.law import PaperConditionWarning
    from mapof_service.validation import describe_validation_error

    logged = _Collect()
    config_logger = logging.getLogger("peers.config")  # e.g. "insecure" warnings of validators
    config_logger.addHandler(logged)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                config = load_config(path)
            except ConfigFileError as exc:
                return CheckedConfig(None, f"error: {exc}", [])
            except ValidationError as exc:
                return CheckedConfig(None, describe_validation_error(exc, str(path)), [])
    finally:
        config_logger.removeHandler(logged)
    notes = list(dict.fromkeys(logged.messages))
    for warning in caught:
        text = str(warning.message)
        if issubclass(warning.category, PaperConditionWarning):
            text += " (a documented choice, see docs/mapof-law.md, parameters)"
        notes.append(text)
    errors = static_check_errors(config)
    if errors:
        lines = [f"{path}: {len(errors)} error(s)", *(f"  {error}" for error in errors)]
        return CheckedConfig(None, "\n".join(lines), notes)
    return CheckedConfig(config, "", notes)

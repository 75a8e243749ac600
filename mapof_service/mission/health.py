"""A liveness file the running control loop refreshes, and the check that reads it.

The service's loop calls :meth:`HealthFile.update` every tick; the file is rewritten at most
every ``min_interval_s`` (and at once when the state changes), atomically (write a temporary
file in the same directory, then ``rename``), so a reader never sees a half-written record.
The stamp is ``CLOCK_MONOTONIC``, which is system-wide (the same clock in every process and
container on the host) and immune to wall-clock steps such as an NTP or GPS time fix.

:func:`check_health` (used by ``mapof-service health``, the Docker ``HEALTHCHECK``) passes only
while the writer process is alive and its stamp is younger than ``max_age_s``: a stalled or
dead loop fails the check even though the file is still there. Keep the file on a tmpfs
(``/run``): it is rewritten every ``min_interval_s`` and need not survive a reboot.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Final

from pydantic import BaseModel, ConfigDict, Field, ValidationError

_LOG = logging.getLogger(__name__)

#: Environment variable that overrides the default health-file path.
HEALTH_FILE_ENV: Final = "MAPOF_HEALTH_FILE"
#: Default path: the systemd unit's ``RuntimeDirectory`` (a tmpfs), also created in the image.
DEFAULT_HEALTH_FILE: Final = Path("/run/mapof-service/health.json")
#: Default age limit for :func:`check_health`, seconds.
DEFAULT_MAX_AGE_S: Final = 5.0
#: State written by :meth:`HealthFile.mark_stopped`; :func:`check_health` fails on it.
STOPPED_STATE: Final = "stopped"
#: Least time between two log lines about failed writes, seconds.
_FAILURE_LOG_INTERVAL_S: Final = 10.0


def default_health_path() -> Path:
    """``$MAPOF_HEALTH_FILE`` if set, else :data:`DEFAULT_HEALTH_FILE`."""
    override = os.environ.get(HEALTH_FILE_ENV)
    return Path(override) if override else DEFAULT_HEALTH_FILE


class HealthRecord(BaseModel):
    """One health-file record, written by the running service."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    pid: int = Field(gt=0, description="Process id of the service that wrote the record.")
    monotonic_s: float = Field(
        ge=0.0, description="CLOCK_MONOTONIC time of the write, seconds (system-wide)."
    )
    wall_time_unix_s: float = Field(
        description="Wall-clock time of the write, seconds since the Unix epoch (for humans)."
    )
    state: str = Field(min_length=1, description="The service's state name at the write.")
    tick: int = Field(ge=0, description="Control-loop ticks completed at the write.")
    counters: dict[str, int] = Field(
        default_factory=dict,
        description="The fleet bus counters at the write (received, accepted, each refusal).",
    )


class HealthFile:
    """Writer side: the control loop reports ``(state, tick)``, the file follows.

    Writes are small (about 150 bytes) and rate-limited (1 Hz by default: a check's age limit
    is 5 s, and each write costs ~0.3-0.5 ms of a cold loop on the test VM); an error
    (directory missing, disk full, permissions) is counted in :attr:`write_failure_count` and
    logged (at most every 10 s), never raised, so a broken health file can never stop the
    control loop. A failed write is retried at the normal rate, not on every tick.
    """

    def __init__(self, path: Path | str, *, min_interval_s: float = 1.0) -> None:
        """Write to ``path`` at most every ``min_interval_s`` seconds (0: every update)."""
        if min_interval_s < 0:
            raise ValueError(f"min_interval_s={min_interval_s!r} must be >= 0")
        self.path = Path(path)
        self._tmp_path = self.path.with_name(f".{self.path.name}.tmp")
        self._parent_ready = False
        self.min_interval_s = min_interval_s
        self._last_attempt_s: float | None = None
        self._last_attempt_state: str | None = None
        self._last_failure_log_s: float | None = None
        #: Records written successfully.
        self.write_count = 0
        #: Writes that failed.
        self.write_failure_count = 0

    def update(
        self, state: str, tick: int, counters: Callable[[], dict[str, int]] | None = None
    ) -> bool:
        """Record that the loop is alive in ``state`` after ``tick`` ticks; True if written.

        Writes when the state changed or ``min_interval_s`` has passed since the last write.
        ``counters`` (called only when a record is written) adds e.g. the bus counters.
        """
        now_s = time.monotonic()
        if (
            state == self._last_attempt_state
            and self._last_attempt_s is not None
            and now_s - self._last_attempt_s < self.min_interval_s
        ):
            return False
        return self._write(
            HealthRecord(
                pid=os.getpid(),
                monotonic_s=now_s,
                wall_time_unix_s=time.time(),
                state=state,
                tick=tick,
                counters=counters() if counters is not None else {},
            )
        )

    def mark_stopped(self, tick: int) -> bool:
        """Write the final :data:`STOPPED_STATE` record on a clean shutdown."""
        self._last_attempt_state = None  # force the write
        return self.update(STOPPED_STATE, tick)

    def _write(self, record: HealthRecord) -> bool:
        payload = record.model_dump_json().encode()
        self._last_attempt_s = record.monotonic_s
        self._last_attempt_state = record.state
        tmp_name: str | None = None
        try:
            if not self._parent_ready:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._parent_ready = True
            # One writer per health file (one service per path): a fixed temporary name saves
            # mkstemp's random names and O_EXCL retries; 0o644 so a health check run as another
            # user can read it (os.open's mode is filtered by the umask, hence the fchmod).
            tmp_name = str(self._tmp_path)
            fd = os.open(tmp_name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                os.fchmod(fd, 0o644)
                os.write(fd, payload)
            finally:
                os.close(fd)
            os.replace(tmp_name, self.path)
        except OSError as error:
            self.write_failure_count += 1
            if (
                self._last_failure_log_s is None
                or record.monotonic_s - self._last_failure_log_s >= _FAILURE_LOG_INTERVAL_S
            ):
                self._last_failure_log_s = record.monotonic_s
                _LOG.warning(
                    "health file %s not written (%s); %d failure(s) so far",
                    self.path,
                    error,
                    self.write_failure_count,
                )
            self._parent_ready = False  # the folder may have gone: recreate it on the next write
            if tmp_name is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp_name)
            return False
        self.write_count += 1
        return True


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def check_health(path: Path | str, max_age_s: float = DEFAULT_MAX_AGE_S) -> tuple[bool, str]:
    """Judge the health file at ``path``: ``(ok, one-line message)``.

    ``ok`` only if the file holds a valid record, its writer process is alive, its state is
    not :data:`STOPPED_STATE`, and its monotonic stamp is at most ``max_age_s`` old.
    """
    if max_age_s <= 0:
        raise ValueError(f"max_age_s={max_age_s!r} must be > 0")
    health_path = Path(path)
    try:
        raw = health_path.read_bytes()
    except FileNotFoundError:
        return False, f"{health_path}: no health file (service not running?)"
    except OSError as error:
        return False, f"{health_path}: cannot read health file ({error})"
    try:
        record = HealthRecord.model_validate_json(raw)
    except ValidationError as error:
        problems = "; ".join(
            f"{'.'.join(str(part) for part in item['loc']) or '<file>'}: {item['msg']}"
            for item in error.errors()
        )
        return False, f"{health_path}: invalid health record ({problems})"
    age_s = time.monotonic() - record.monotonic_s
    summary = f"pid {record.pid}, state {record.state}, tick {record.tick}, age {age_s:.2f} s"
    refused = {
        name: value
        for name, value in record.counters.items()
        if value and name not in ("state_received", "table_accepted", "state_published")
        and (name.startswith(("state_", "cmd_rejected", "table_boot", "table_unparsable")))
    }
    if record.counters:
        summary += (
            f", bus received {record.counters.get('state_received', 0)} accepted "
            f"{record.counters.get('table_accepted', 0)}"
            + "".join(f" {name} {value}" for name, value in sorted(refused.items()))
        )
    if not _pid_alive(record.pid):
        return False, f"{health_path}: writer is gone ({summary})"
    if record.state == STOPPED_STATE:
        return False, f"{health_path}: service stopped ({summary})"
    if age_s < -1.0:
        # A stamp from the future: written before a reboot (the monotonic clock restarted).
        return False, f"{health_path}: stamp is from another boot ({summary})"
    if age_s > max_age_s:
        return False, f"{health_path}: loop stalled, older than {max_age_s:g} s ({summary})"
    return True, f"ok: {summary}"

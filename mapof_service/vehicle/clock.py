"""``FcuWallClock``: UNIX time from the flight controller (GPS time), else the system clock.

A Raspberry Pi has no real-time clock and the field may have no NTP, so its ``time.time()`` can
be hours off after boot. ArduPilot knows UNIX time from GPS and reports it in MAVLink
``SYSTEM_TIME.time_unix_usec`` (0 before GPS lock). The vehicle adapter caches that value with
the monotonic time it arrived (``Telemetry.fcu_unix_time_s`` / ``fcu_unix_time_stamp_s``); this
clock extrapolates it with the monotonic clock. Pass an instance as the fleet bus's
``wall_clock`` (command age checks, docs/security.md "Clocks").

Pure: no I/O besides reading the clocks it is given and logging source changes.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Literal

from mapof_service.vehicle.protocol import Telemetry

_log = logging.getLogger(__name__)

#: 2020-01-01T00:00:00Z: an FCU time before this is not a GPS time (ArduPilot sends 0 before
#: GPS lock; a board without RTC may count from 1970 or from its build date).
PLAUSIBLE_AFTER_UNIX_S = 1_577_836_800.0

ClockSource = Literal["fcu", "system"]


class FcuWallClock:
    """Callable ``() -> float``: seconds since the UNIX epoch, from the FCU when possible.

    Returns ``fcu_unix_time_s + (monotonic() - fcu_unix_time_stamp_s)`` when the latest
    telemetry holds an FCU time that is plausible (after 2020-01-01) and younger than
    ``max_age_s``; otherwise ``system_clock()`` (``time.time()``). ``source`` says which one
    answered the last call. Each change of source is logged once (with the reason) and counted
    in ``source_changes`` (a switch away from the FCU is a warning, the initial system-clock
    answer before GPS lock only info); ``fallback_reads`` counts calls answered by the system
    clock.

    ``telemetry``: returns the latest cached snapshot without waiting (``Vehicle.telemetry``).
    ``monotonic`` must be the clock the adapter stamps telemetry with. Safe to call from any
    thread.
    """

    def __init__(
        self,
        telemetry: Callable[[], Telemetry],
        *,
        max_age_s: float = 10.0,
        monotonic: Callable[[], float] = time.monotonic,
        system_clock: Callable[[], float] = time.time,
    ) -> None:
        """Build the clock; ``max_age_s`` must be a positive number of seconds."""
        if not (math.isfinite(max_age_s) and max_age_s > 0.0):
            raise ValueError(f"max_age_s={max_age_s!r} must be a positive number of seconds")
        self._telemetry = telemetry
        self.max_age_s = max_age_s
        self._monotonic = monotonic
        self._system_clock = system_clock
        self._lock = threading.Lock()
        self._source: ClockSource | None = None
        self.source_changes = 0
        """How often the answering source changed (the first answer counts as one)."""
        self.fallback_reads = 0
        """Calls answered by the system clock."""
        self.last_fallback_reason: str | None = None
        """Why the last system-clock answer was given (``None`` before any)."""

    @property
    def source(self) -> ClockSource:
        """Which clock answered the last call: ``"fcu"`` or ``"system"`` (before any call)."""
        return self._source or "system"

    def __call__(self) -> float:
        """Return seconds since the UNIX epoch (FCU time when fresh and plausible)."""
        fcu_time_s, reason = self._fcu_time()
        with self._lock:
            if fcu_time_s is not None:
                self._set_source("fcu", "FCU time fresh and plausible")
                return fcu_time_s
            self.fallback_reads += 1
            self.last_fallback_reason = reason
            self._set_source("system", reason)
        return self._system_clock()

    def _fcu_time(self) -> tuple[float | None, str]:
        """The extrapolated FCU time, or ``None`` and why it cannot be used."""
        try:
            snapshot = self._telemetry()
        except Exception as exc:  # a cached read; never let it break a command check
            return None, f"telemetry getter failed: {exc!r}"
        fcu_s, stamp_s = snapshot.fcu_unix_time_s, snapshot.fcu_unix_time_stamp_s
        if fcu_s is None or stamp_s is None:
            return None, "no FCU time received yet"
        if not (math.isfinite(fcu_s) and math.isfinite(stamp_s)):
            return None, f"FCU time not finite ({fcu_s!r} at {stamp_s!r})"
        if fcu_s < PLAUSIBLE_AFTER_UNIX_S:
            return None, f"FCU time {fcu_s:.0f} s is before 2020-01-01 (no GPS time yet)"
        age_s = self._monotonic() - stamp_s
        if age_s < 0.0:
            return None, f"FCU time stamped {-age_s:.3f} s in the future (wrong monotonic clock?)"
        if age_s > self.max_age_s:
            return None, f"FCU time is {age_s:.1f} s old (max_age_s={self.max_age_s:g})"
        return fcu_s + age_s, ""

    def _set_source(self, source: ClockSource, reason: str) -> None:
        """Record the answering source; log and count only when it changes (lock held)."""
        if source == self._source:
            return
        previous = self._source
        self._source = source
        self.source_changes += 1
        if source == "fcu":
            _log.info("wall clock: using FCU (GPS) time (was %s)", previous or "unset")
        else:
            # Losing FCU time is worth a warning; starting without it (before GPS lock) is not.
            _log.log(
                logging.WARNING if previous == "fcu" else logging.INFO,
                "wall clock: falling back to the system clock (%s); was %s",
                reason,
                previous or "unset",
            )

"""The loop-stall watchdog: its own thread, independent of the event loop.

The control loop calls ``kick()`` every tick. While armed, if no kick arrives for
``timeout_s``, the thread calls ``on_stall()`` once (the vehicle's synchronous
``emergency_hold_sync``: zero the streamed setpoint and hold) and sets ``fired``; the loop, once it
runs again, sees ``fired`` and moves the mission to a hold.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from mapof_service.logs import log_event

_log = logging.getLogger(__name__)


class StallWatchdog:
    """Calls ``on_stall`` from its own thread when the loop stops kicking for ``timeout_s``."""

    def __init__(self, timeout_s: float, on_stall: Callable[[], None]) -> None:
        self.timeout_s = timeout_s
        self._on_stall = on_stall
        self._last_kick_s = time.monotonic()
        self._armed = False
        self._fired = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.fire_count = 0
        self._thread = threading.Thread(target=self._run, name="stall-watchdog", daemon=True)

    def start(self) -> None:
        """Start the thread (idempotent)."""
        if not self._thread.is_alive():
            self._thread.start()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop the thread and wait for it (bounded)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def kick(self) -> None:
        """The loop is alive (call every tick)."""
        self._last_kick_s = time.monotonic()

    def arm(self) -> None:
        """Watch from now on (the service is commanding the vehicle)."""
        with self._lock:
            self._last_kick_s = time.monotonic()
            self._armed = True

    def disarm(self) -> None:
        """Stop watching (nothing of ours is streaming to the vehicle)."""
        with self._lock:
            self._armed = False

    @property
    def armed(self) -> bool:
        """Whether the watchdog is watching."""
        return self._armed

    @property
    def fired(self) -> bool:
        """Whether it fired since the last ``acknowledge``."""
        return self._fired.is_set()

    def acknowledge(self) -> None:
        """The loop has handled the stall."""
        self._fired.clear()

    def _run(self) -> None:
        # Sleep until the current deadline (last kick + timeout), not on a fixed poll: the loop
        # kicks every tick, so the thread wakes about once per timeout_s instead of at 20 Hz,
        # and fires at the deadline itself. Disarmed, it rechecks every timeout_s (arm() resets
        # the kick time, so a deadline is never missed by more than one wait).
        wait_s = self.timeout_s
        while not self._stop.wait(wait_s):
            with self._lock:
                remaining_s = self._last_kick_s + self.timeout_s - time.monotonic()
                stalled = self._armed and remaining_s <= 0.0
                if stalled:
                    self._armed = False
                wait_s = remaining_s if self._armed and remaining_s > 0.0 else self.timeout_s
            if stalled:
                self.fire_count += 1
                log_event(
                    _log,
                    "loop_stall",
                    logging.ERROR,
                    timeout_s=self.timeout_s,
                    action="emergency_hold_sync",
                )
                try:
                    self._on_stall()
                except Exception:
                    _log.exception("emergency hold from the watchdog failed")
                self._fired.set()

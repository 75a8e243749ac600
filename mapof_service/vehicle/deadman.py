"""The setpoint deadman: a thread that ends a setpoint when its validity lapses.

Every setpoint a ``Vehicle`` streams carries a validity (``valid_for_s``, seconds from the moment
the adapter received it). :class:`SetpointDeadman` keeps the deadline of the newest one and runs
its own thread (never an asyncio task): when the deadline passes without a newer setpoint it calls
``on_expiry`` once, on that thread. The adapter's ``on_expiry`` zeroes the streamed setpoint and
stops the stream (BRAKE), with no liveness gate, so a stalled event loop, a half-dead link or a
confused state machine cannot leave MAVSDK re-sending the last velocity for ever.

The deadline is kept on ``clock`` (``time.monotonic`` in production); the thread sleeps until it,
re-checking at least every :data:`MAX_SLEEP_S` so a test's fake clock is honoured too.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

_log = logging.getLogger(__name__)

#: The validity a setpoint gets when the caller does not say (s): six ticks of a 20 Hz loop.
DEFAULT_SETPOINT_VALID_FOR_S = 0.3
#: Longest sleep of the deadman thread between checks of the deadline, s.
MAX_SLEEP_S = 0.1


def check_valid_for_s(valid_for_s: float) -> float:
    """Return ``valid_for_s`` if it is a positive finite number of seconds, else ValueError."""
    if not (
        isinstance(valid_for_s, int | float) and math.isfinite(valid_for_s) and valid_for_s > 0
    ):
        raise ValueError(f"valid_for_s={valid_for_s!r} must be a positive number of seconds")
    return float(valid_for_s)


class SetpointDeadman:
    """Calls ``on_expiry()`` on its own thread when the armed setpoint's validity lapses.

    ``arm(valid_for_s)`` on every streamed setpoint, ``disarm()`` when the adapter itself ends
    the stream (hold, land, rtl, close), ``expire_now()`` to end it at once. Thread-safe; the
    calls never block on ``on_expiry`` (which may wait for a round trip).
    """

    def __init__(
        self,
        on_expiry: Callable[[float], None],
        *,
        clock: Callable[[], float] = time.monotonic,
        name: str = "setpoint-deadman",
    ) -> None:
        """``on_expiry(age_s)`` runs on the deadman thread; ``clock`` is monotonic seconds.

        ``age_s`` is how old the expired setpoint was when the deadman acted.
        """
        self._on_expiry = on_expiry
        self._clock = clock
        self._name = name
        self._cond = threading.Condition()
        self._deadline_s: float | None = None
        self._armed_at_s = math.nan
        self._stopping = False
        self._thread: threading.Thread | None = None
        self.trips = 0
        """How many times a setpoint expired and ``on_expiry`` was called."""

    def start(self) -> None:
        """Start the thread (idempotent)."""
        with self._cond:
            if self._thread is not None and self._thread.is_alive():
                return
            self._stopping = False
            self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
            self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Disarm and join the thread (idempotent; an ``on_expiry`` in progress finishes first)."""
        with self._cond:
            self._stopping = True
            self._deadline_s = None
            self._cond.notify_all()
            thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)

    @property
    def armed(self) -> bool:
        """A setpoint is in force (its deadline not yet passed)."""
        with self._cond:
            return self._deadline_s is not None

    def arm(self, valid_for_s: float) -> None:
        """A new setpoint was sent: it is valid for ``valid_for_s`` seconds from now."""
        valid = check_valid_for_s(valid_for_s)
        with self._cond:
            now = self._clock()
            before = self._deadline_s
            self._deadline_s = now + valid
            self._armed_at_s = now
            if before is None or self._deadline_s < before:
                # A later deadline needs no wake-up: the thread, sleeping towards the earlier
                # one (at most MAX_SLEEP_S), re-reads it then. At 20 setpoints a second this
                # saves 20 thread wake-ups (and GIL hand-overs) a second.
                self._cond.notify_all()

    def disarm(self) -> None:
        """No setpoint is in force any more (the adapter ended the stream itself)."""
        with self._cond:
            self._deadline_s = None
            self._cond.notify_all()

    def expire_now(self) -> bool:
        """End the setpoint in force at once (the thread runs ``on_expiry``); False if none."""
        with self._cond:
            if self._deadline_s is None:
                return False
            self._deadline_s = -math.inf
            self._cond.notify_all()
            return True

    def _run(self) -> None:
        while True:
            with self._cond:
                while True:
                    if self._stopping:
                        return
                    deadline = self._deadline_s
                    if deadline is None:
                        self._cond.wait()
                        continue
                    now = self._clock()
                    if now >= deadline:
                        break
                    self._cond.wait(min(deadline - now, MAX_SLEEP_S))
                self._deadline_s = None
                self.trips += 1
                age_s = now - self._armed_at_s
            try:
                self._on_expiry(age_s)
            except Exception:  # the deadman must survive whatever the stop path raises
                _log.exception("setpoint deadman: the expiry action failed")

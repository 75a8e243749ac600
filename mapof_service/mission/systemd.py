"""systemd service notifications (``sd_notify``): READY, WATCHDOG, STOPPING and STATUS.

The protocol is small enough to speak directly: one ``KEY=VALUE`` line per field, newline
separated, in a single datagram sent to the Unix socket named by ``$NOTIFY_SOCKET`` (a leading
``@`` means a Linux abstract-namespace socket). ``$WATCHDOG_USEC`` is the unit's ``WatchdogSec``
in microseconds; systemd recommends pinging at half that interval. ``$WATCHDOG_PID``, when set,
names the one process the watchdog belongs to.

Without ``$NOTIFY_SOCKET`` (started from a shell, in a container, in tests) every call is a
cheap no-op, so the service calls these unconditionally. Sending never blocks the event loop:
the socket is non-blocking and a datagram the manager cannot take right now is counted and
logged, never retried or raised, because the control loop must keep running.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Mapping

_LOG = logging.getLogger(__name__)

#: Environment variable naming the manager's notification socket.
NOTIFY_SOCKET_ENV = "NOTIFY_SOCKET"
#: Environment variable with the watchdog timeout in microseconds.
WATCHDOG_USEC_ENV = "WATCHDOG_USEC"
#: Environment variable with the pid the watchdog applies to (optional).
WATCHDOG_PID_ENV = "WATCHDOG_PID"
#: Least time between two log lines about failed sends, seconds.
_FAILURE_LOG_INTERVAL_S = 10.0


def _socket_address(notify_socket: str) -> str | bytes:
    """Map ``$NOTIFY_SOCKET`` to an ``AF_UNIX`` address; ``@name`` is abstract (leading NUL)."""
    if notify_socket.startswith("@"):
        return b"\0" + notify_socket[1:].encode()
    if notify_socket.startswith("/"):
        return notify_socket
    raise ValueError(
        f"{NOTIFY_SOCKET_ENV}={notify_socket!r}: only absolute paths and '@abstract' "
        "Unix sockets are supported"
    )


def _watchdog_interval_s(environ: Mapping[str, str]) -> float | None:
    """Recommended ping interval (half of ``$WATCHDOG_USEC``) or None when no watchdog is ours."""
    raw_usec = environ.get(WATCHDOG_USEC_ENV)
    if raw_usec is None:
        return None
    try:
        timeout_usec = int(raw_usec)
    except ValueError:
        raise ValueError(f"{WATCHDOG_USEC_ENV}={raw_usec!r} is not an integer") from None
    if timeout_usec <= 0:
        raise ValueError(f"{WATCHDOG_USEC_ENV}={raw_usec!r} must be > 0")
    raw_pid = environ.get(WATCHDOG_PID_ENV)
    if raw_pid is not None:
        try:
            watchdog_pid = int(raw_pid)
        except ValueError:
            raise ValueError(f"{WATCHDOG_PID_ENV}={raw_pid!r} is not an integer") from None
        if watchdog_pid != os.getpid():
            # Inherited by a child of the supervised process: the watchdog is not ours.
            return None
    return timeout_usec / 2_000_000.0


class SystemdNotifier:
    """Sends service-state notifications to systemd; a no-op when not run under systemd.

    Build it once at start-up (``SystemdNotifier()`` reads the environment). Call
    :meth:`ready` once the service is operational, :meth:`watchdog` (or
    :meth:`watchdog_if_due`) from the control loop's tick so that a stalled loop stops the
    pings and systemd restarts the unit, :meth:`status` for the one-line state shown by
    ``systemctl status``, and :meth:`stopping` when shutdown begins.
    """

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        """Read ``NOTIFY_SOCKET``/``WATCHDOG_USEC``/``WATCHDOG_PID`` from ``environ``.

        ``environ`` defaults to :data:`os.environ`. Raises :class:`ValueError` naming the
        variable and its value when one is malformed (a unit-file mistake worth failing on).
        """
        env = os.environ if environ is None else environ
        notify_socket = env.get(NOTIFY_SOCKET_ENV) or None
        self._address: str | bytes | None = (
            None if notify_socket is None else _socket_address(notify_socket)
        )
        self._notify_socket = notify_socket
        self._watchdog_interval_s = _watchdog_interval_s(env) if notify_socket is not None else None
        self._sock: socket.socket | None = None
        self._last_watchdog_s: float | None = None
        self._last_failure_log_s: float | None = None
        #: Datagrams handed to the kernel.
        self.sent_count = 0
        #: Datagrams that could not be sent (counted and logged, never raised).
        self.send_failure_count = 0

    @property
    def enabled(self) -> bool:
        """True when running under a service manager that listens for notifications."""
        return self._address is not None

    @property
    def notify_socket(self) -> str | None:
        """The ``$NOTIFY_SOCKET`` value in use, or None."""
        return self._notify_socket

    @property
    def watchdog_interval_s(self) -> float | None:
        """Recommended seconds between :meth:`watchdog` pings, or None when no watchdog is set."""
        return self._watchdog_interval_s

    def notify(self, *fields: str) -> bool:
        """Send ``KEY=VALUE`` fields in one datagram; True if handed to the kernel.

        A no-op returning False when not under systemd. Errors are counted in
        :attr:`send_failure_count` and logged (at most every 10 s), never raised.
        """
        if self._address is None:
            return False
        for field in fields:
            if "=" not in field or "\n" in field:
                raise ValueError(f"sd_notify field {field!r} must be one KEY=VALUE line")
        payload = "\n".join(fields).encode()
        try:
            if self._sock is None:
                self._sock = socket.socket(
                    socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC | socket.SOCK_NONBLOCK
                )
            self._sock.sendto(payload, self._address)
        except OSError as error:
            self.send_failure_count += 1
            now_s = time.monotonic()
            if (
                self._last_failure_log_s is None
                or now_s - self._last_failure_log_s >= _FAILURE_LOG_INTERVAL_S
            ):
                self._last_failure_log_s = now_s
                _LOG.warning(
                    "sd_notify %s to %s failed (%s); %d failure(s) so far",
                    fields[0] if fields else "",
                    self._notify_socket,
                    error,
                    self.send_failure_count,
                )
            return False
        self.sent_count += 1
        return True

    def ready(self) -> bool:
        """Tell systemd start-up is complete (``READY=1``): ``systemctl start`` returns."""
        return self.notify("READY=1")

    def watchdog(self) -> bool:
        """Keep-alive ping (``WATCHDOG=1``); sent only when a watchdog is configured for us."""
        if self._watchdog_interval_s is None:
            return False
        self._last_watchdog_s = time.monotonic()
        return self.notify("WATCHDOG=1")

    def watchdog_if_due(self, now_s: float | None = None) -> bool:
        """Ping only if :attr:`watchdog_interval_s` has passed since the last ping.

        For a control loop ticking faster than the ping interval. ``now_s`` is a
        :func:`time.monotonic` reading (taken when omitted). True if a ping was sent.
        """
        if self._watchdog_interval_s is None:
            return False
        now = time.monotonic() if now_s is None else now_s
        if (
            self._last_watchdog_s is not None
            and now - self._last_watchdog_s < self._watchdog_interval_s
        ):
            return False
        sent = self.watchdog()
        self._last_watchdog_s = now
        return sent

    def stopping(self) -> bool:
        """Tell systemd shutdown has begun (``STOPPING=1``)."""
        return self.notify("STOPPING=1")

    def status(self, text: str) -> bool:
        """Set the free-form one-line status shown by ``systemctl status`` (``STATUS=...``)."""
        return self.notify("STATUS=" + " ".join(text.splitlines()))

    def extend_timeout(self, duration_s: float) -> bool:
        """Ask for ``duration_s`` more seconds before the start/stop timeout fires."""
        if duration_s <= 0:
            raise ValueError(f"duration_s={duration_s!r} must be > 0")
        return self.notify(f"EXTEND_TIMEOUT_USEC={round(duration_s * 1_000_000)}")

    def close(self) -> None:
        """Close the socket (later calls reopen it)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

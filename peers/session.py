"""Zenoh session plumbing shared by the drone bus and the GCS client.

- :func:`open_session` / :func:`close_session`: blocking Zenoh calls run in a worker thread with
  a timeout (close can block ~10 s under packet loss, zenoh #2675), so the event loop never waits
  on the network and shutdown is bounded.
- :class:`DropOldestInbox`: the hand-over from Zenoh's callback threads to the event loop. The
  callback only appends (under a short lock) and, at most once per batch, schedules a wake-up
  with ``loop.call_soon_threadsafe``; it never blocks and never calls Zenoh. When full the oldest
  item is evicted and counted, so a telemetry burst can neither grow memory nor stall Zenoh's
  receive thread (which would delay every other key from that peer).
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

import zenoh

_log = logging.getLogger(__name__)

T = TypeVar("T")


class SessionOpenError(RuntimeError):
    """The Zenoh session could not be opened (bad config, unreachable endpoint, auth refused)."""


async def open_session(config: zenoh.Config, *, timeout_s: float) -> zenoh.Session:
    """Open a session in a worker thread; raise :class:`SessionOpenError` on failure/timeout.

    If the open outlives ``timeout_s`` the late session is closed as soon as it appears, so it
    cannot keep the process alive at exit.
    """
    loop = asyncio.get_running_loop()
    future = loop.run_in_executor(None, zenoh.open, config)
    try:
        return await asyncio.wait_for(asyncio.shield(future), timeout_s)
    except TimeoutError:
        def _close_late(done: asyncio.Future[zenoh.Session]) -> None:
            if not done.cancelled() and done.exception() is None:
                done.result().close()  # type: ignore[no-untyped-call]

        future.add_done_callback(_close_late)
        raise SessionOpenError(f"zenoh.open did not finish within {timeout_s:.1f} s") from None
    except Exception as exc:
        raise SessionOpenError(f"zenoh.open failed: {exc}") from exc


async def close_session(session: zenoh.Session, *, timeout_s: float) -> bool:
    """Close ``session`` in a worker thread; ``False`` (logged) if it failed or timed out."""
    if session.is_closed():
        return True
    started = time.monotonic()
    try:
        await asyncio.wait_for(asyncio.to_thread(session.close), timeout_s)
    except TimeoutError:
        _log.error("zenoh session close timed out after %.1f s; abandoning it", timeout_s)
        return False
    except Exception as exc:  # close raises ZError("close operation timed out") under loss
        _log.error("zenoh session close failed: %s", exc)
        return False
    _log.debug("zenoh session closed in %.1f ms", (time.monotonic() - started) * 1e3)
    return True


def link_summary(session: zenoh.Session) -> str:
    """One line naming the session's id and the peers and routers it is connected to."""
    info = session.info
    return (
        f"zid={session.zid()} peers={len(list(info.peers_zid()))} "
        f"routers={len(list(info.routers_zid()))}"
    )


class DropOldestInbox(Generic[T]):
    """Bounded, thread-safe inbox from Zenoh callback threads to one asyncio consumer.

    ``on_evicted`` (if given) is called *on the loop* with each evicted item, e.g. to answer an
    evicted query.

    Two ways to consume: a task awaiting :meth:`get_batch`, or ``deliver``: a plain function run
    *on the loop* (scheduled with ``call_soon_threadsafe``) with every batch. ``deliver`` saves
    the task wake-up (an ``asyncio.Event`` costs one more loop iteration: ~0.1 ms of the 20 Hz
    hop on the test VM) and suits non-blocking handlers; it must not raise (an exception is
    counted in :attr:`deliver_errors` and logged, never propagated into the loop).

    With ``poll_interval_s`` (``deliver`` mode only) a push does not wake the loop at all: the
    consumer calls :meth:`flush` when it wants the items (the service: at the start of every
    tick), and a loop timer delivers whatever is queued at most ``poll_interval_s`` after the
    last flush, for when nobody flushes. At 20 Hz per peer the wake-ups cost more CPU than the
    decoding (~0.1 ms each on the test VM); the items keep the stamps taken at their arrival.
    """

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        maxsize: int,
        *,
        name: str,
        on_evicted: Callable[[T], None] | None = None,
        deliver: Callable[[list[T]], None] | None = None,
        poll_interval_s: float | None = None,
    ) -> None:
        if maxsize < 1:
            raise ValueError(f"{name} queue size {maxsize!r} must be >= 1")
        if poll_interval_s is not None and (deliver is None or not poll_interval_s > 0.0):
            raise ValueError(f"{name}: poll_interval_s needs deliver and a positive interval")
        self.name = name
        self.maxsize = maxsize
        self._loop = loop
        self._items: deque[T] = deque()
        self._lock = threading.Lock()
        self._wake = asyncio.Event()
        self._wake_pending = False
        self._on_evicted = on_evicted
        self._deliver = deliver
        self._closed = False
        self._poll_interval_s = poll_interval_s
        self._fallback: asyncio.TimerHandle | None = None
        if poll_interval_s is not None:
            self._fallback = loop.call_later(poll_interval_s, self._on_fallback)
        self.deliver_errors = 0
        """Batches whose ``deliver`` call raised (logged; the items are lost)."""
        self.received = 0
        """Items pushed (including later-evicted ones)."""
        self.dropped = 0
        """Items evicted because the inbox was full."""
        self.lost_at_shutdown = 0
        """Items pushed after the loop closed (could not be handed over)."""
        self._last_drop_log_s = 0.0

    def push(self, item: T) -> None:
        """Append ``item`` (any thread); never blocks beyond a short lock, never raises."""
        evicted: T | None = None
        has_evicted = False
        with self._lock:
            self.received += 1
            if len(self._items) >= self.maxsize:
                evicted = self._items.popleft()
                has_evicted = True
                self.dropped += 1
            self._items.append(item)
            wake = not self._wake_pending and self._poll_interval_s is None
            self._wake_pending = True
        try:
            if wake:
                self._loop.call_soon_threadsafe(
                    self._wake.set if self._deliver is None else self._deliver_pending
                )
            if has_evicted:
                self._loop.call_soon_threadsafe(self._evicted, evicted)
        except RuntimeError:  # loop closed during shutdown
            with self._lock:
                self.lost_at_shutdown += 1

    def _deliver_pending(self) -> None:
        """Loop thread: hand every queued item to ``deliver`` (unless closed)."""
        items = self.drain_nowait()
        if not items or self._closed or self._deliver is None:
            return
        try:
            self._deliver(items)
        except Exception:
            self.deliver_errors += 1
            _log.exception("%s inbox: deliver raised; %d items lost", self.name, len(items))

    def flush(self) -> None:
        """Loop thread: deliver what is queued now (poll mode: and re-arm the fallback timer)."""
        if self._poll_interval_s is not None and not self._closed:
            if self._fallback is not None:
                self._fallback.cancel()
            self._fallback = self._loop.call_later(self._poll_interval_s, self._on_fallback)
        self._deliver_pending()

    def _on_fallback(self) -> None:
        self._fallback = None
        self.flush()

    def close(self) -> None:
        """Stop delivering (loop thread): later batches, already scheduled or not, are dropped."""
        self._closed = True
        if self._fallback is not None:
            self._fallback.cancel()
            self._fallback = None

    def _evicted(self, item: T | None) -> None:
        now_s = time.monotonic()
        if now_s - self._last_drop_log_s > 5.0:
            self._last_drop_log_s = now_s
            _log.warning(
                "%s inbox full (%d): dropped oldest, %d dropped so far",
                self.name, self.maxsize, self.dropped,
            )
        if self._on_evicted is not None and item is not None:
            self._on_evicted(item)

    def drain_nowait(self) -> list[T]:
        """Take every queued item now (loop thread)."""
        with self._lock:
            items = list(self._items)
            self._items.clear()
            self._wake_pending = False
        return items

    async def get_batch(self) -> list[T]:
        """Wait until at least one item is queued, then take them all (oldest first)."""
        while True:
            await self._wake.wait()
            self._wake.clear()
            items = self.drain_nowait()
            if items:
                return items

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

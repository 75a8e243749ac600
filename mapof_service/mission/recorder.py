"""The JSONL flight recorder: one file per mission, one JSON object per tick or event.

Writing happens on its own thread (a bounded deque in between: an append, no lock or condition
on the loop's side) so a slow SD card never blocks the loop; ``record`` only enqueues a dict.
``record_deferred`` enqueues a function and its (immutable) arguments instead: the writer thread
builds the dict, in batches every ``flush_interval_s``, so the 20 Hz loop does not pay for it
(each tick's code runs cold after 50 ms of sleep: building the tick record there cost ~0.1 ms on
the test VM). Dropped records (queue full) are counted and logged.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mapof_service.logs import log_event

_log = logging.getLogger(__name__)

_STOP = object()


class _Deferred:
    """A record the writer thread builds: ``build(*args)`` -> the record's dict."""

    __slots__ = ("args", "build", "kwargs")

    def __init__(
        self,
        build: Callable[..., dict[str, Any]],
        args: tuple[Any, ...],
        kwargs: dict[str, Any],
    ) -> None:
        self.build = build
        self.args = args
        self.kwargs = kwargs


class FlightRecorder:
    """Write records to ``folder/<uav_id>-<UTC time>-<n>.jsonl`` from a writer thread."""

    def __init__(
        self, folder: Path, uav_id: str, *, max_queue: int = 10_000, flush_interval_s: float = 0.5
    ) -> None:
        self.folder = folder
        self.flush_interval_s = flush_interval_s
        self._wake = threading.Event()
        self.uav_id = uav_id
        self._max_queue = max_queue
        self._queue: collections.deque[object] = collections.deque()
        self._thread: threading.Thread | None = None
        self._missions = 0
        self.path: Path | None = None
        self.dropped = 0
        self.written = 0
        self.build_errors = 0
        """Deferred records whose builder raised (logged; the record is lost)."""

    def open_mission(self) -> Path:
        """Start a new file for a new mission (closing any previous one); return its path."""
        self.close()
        self._missions += 1
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / f"{self.uav_id}-{stamp}-{self._missions}.jsonl"
        self._queue = collections.deque()
        self._wake = threading.Event()
        self._thread = threading.Thread(
            target=self._write,
            args=(self.path, self._queue, self._wake),
            name="flight-recorder",
            daemon=True,
        )
        self._thread.start()
        log_event(_log, "recorder_open", path=str(self.path))
        return self.path

    def record(self, entry: dict[str, Any]) -> None:
        """Enqueue one record (no-op without an open mission)."""
        self._enqueue(entry)

    def record_deferred(
        self, build: Callable[..., dict[str, Any]], *args: Any, **kwargs: Any
    ) -> None:
        """Enqueue ``build(*args, **kwargs)``, run on the writer thread (no-op when not open).

        The arguments must not change afterwards: pass immutable snapshots.
        """
        self._enqueue(_Deferred(build, args, kwargs))

    def _enqueue(self, entry: object) -> None:
        if self._thread is None:
            return
        # deque.append is atomic under the GIL; the writer only pops from the other end.
        if len(self._queue) >= self._max_queue:
            self.dropped += 1
            if self.dropped == 1 or self.dropped % 1000 == 0:
                log_event(_log, "recorder_drop", logging.WARNING, dropped=self.dropped)
            return
        self._queue.append(entry)

    def close(self, timeout_s: float = 2.0) -> None:
        """Flush and close the current file (bounded wait)."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._queue.append(_STOP)  # past the bound: the stop is never dropped
        self._wake.set()
        thread.join(timeout_s)

    def _write(
        self, path: Path, source: collections.deque[object], wake: threading.Event
    ) -> None:
        # Drain in batches every flush_interval_s: two wake-ups a second instead of one per tick.
        with path.open("a", encoding="utf-8") as handle:
            while True:
                while source:
                    item = source.popleft()
                    if item is _STOP:
                        handle.flush()
                        return
                    if isinstance(item, _Deferred):
                        try:
                            item = item.build(*item.args, **item.kwargs)
                        except Exception:
                            self.build_errors += 1
                            _log.exception("flight recorder: building a record failed")
                            continue
                    try:
                        handle.write(json.dumps(item, allow_nan=False, default=str) + "\n")
                    except ValueError:
                        handle.write(json.dumps(_finite(item), default=str) + "\n")
                    self.written += 1
                handle.flush()
                wake.wait(self.flush_interval_s)


def _finite(item: object) -> object:
    # NaN/inf are not JSON: write them as null.
    if isinstance(item, float):
        return item if math.isfinite(item) else None
    if isinstance(item, dict):
        return {key: _finite(value) for key, value in item.items()}
    if isinstance(item, list | tuple):
        return [_finite(value) for value in item]
    return item


def read_records(path: Path) -> list[dict[str, Any]]:
    """Read a flight log back (skips blank lines; raises ``ValueError`` naming a bad line)."""
    records: list[dict[str, Any]] = []
    with path.open(encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            if not line.strip():
                continue
            try:
                value = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{number}: not JSON: {exc}") from exc
            if isinstance(value, dict):
                records.append(value)
    return records

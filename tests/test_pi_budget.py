"""The Pi budget changes keep their contracts: lazy peer-state delivery, deferred tick records."""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import pytest

from mapof_service.mission.recorder import FlightRecorder, read_records
from peers.session import DropOldestInbox


async def test_poll_mode_inbox_delivers_on_flush_or_by_the_fallback_timer() -> None:
    """Pushes from a thread do not deliver by themselves; flush() does, the timer catches up."""
    loop = asyncio.get_running_loop()
    batches: list[list[int]] = []
    inbox: DropOldestInbox[int] = DropOldestInbox(
        loop, 100, name="t", deliver=batches.append, poll_interval_s=0.2
    )
    thread = threading.Thread(target=lambda: [inbox.push(i) for i in range(5)])
    thread.start()
    thread.join(5)
    await asyncio.sleep(0.05)
    assert batches == []  # no loop wake-up per push
    inbox.flush()
    assert batches == [[0, 1, 2, 3, 4]]
    inbox.push(5)
    started = time.monotonic()
    while not batches[1:] and time.monotonic() - started < 2.0:  # noqa: ASYNC110 - polling
        await asyncio.sleep(0.01)
    assert batches[1:] == [[5]] and 0.1 < time.monotonic() - started < 1.0  # the fallback
    inbox.close()
    inbox.push(6)
    await asyncio.sleep(0.3)
    assert len(batches) == 2


async def test_poll_mode_needs_a_deliver_function() -> None:
    """poll_interval_s without deliver (or not positive) is refused naming the inbox."""
    loop = asyncio.get_running_loop()
    with pytest.raises(ValueError, match="t: poll_interval_s"):
        DropOldestInbox(loop, 10, name="t", poll_interval_s=0.1)
    with pytest.raises(ValueError, match="t: poll_interval_s"):
        DropOldestInbox(loop, 10, name="t", deliver=print, poll_interval_s=0.0)


def test_deferred_records_are_built_on_the_writer_thread_in_order(tmp_path: Path) -> None:
    """record_deferred's builder runs on the recorder's thread; a raising one is counted."""
    recorder = FlightRecorder(tmp_path, "uav1", flush_interval_s=0.05)
    path = recorder.open_mission()
    threads: list[str] = []

    def build(number: int, *, kind: str) -> dict[str, object]:
        threads.append(threading.current_thread().name)
        if number == 2:
            raise RuntimeError("builder bug")
        return {"type": kind, "n": number}

    recorder.record({"type": "mission"})
    for number in range(4):
        recorder.record_deferred(build, number, kind="tick")
    recorder.close()
    records = read_records(path)
    assert records == [{"type": "mission"}, {"type": "tick", "n": 0}, {"type": "tick", "n": 1},
                       {"type": "tick", "n": 3}]
    assert set(threads) == {"flight-recorder"} and recorder.build_errors == 1


def test_recorder_bound_drops_and_counts_the_newest(tmp_path: Path) -> None:
    """Past max_queue unwritten records the newest are dropped, counted; close writes the rest."""
    recorder = FlightRecorder(tmp_path, "uav1", max_queue=3, flush_interval_s=30.0)
    path = recorder.open_mission()
    time.sleep(0.2)  # the writer has drained the empty queue and sleeps its 30 s
    for number in range(5):
        recorder.record({"type": "tick", "n": number})
    assert recorder.dropped == 2
    recorder.close()
    assert [r["n"] for r in read_records(path)] == [0, 1, 2]

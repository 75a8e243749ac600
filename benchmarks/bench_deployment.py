"""Cost of the deployment hooks the control loop calls every tick: health-file writes, sd_notify.

Prints microseconds per call (median / p99 / max over N calls) for:
- ``HealthFile.update`` with ``min_interval_s=0`` (a real write + rename each call), on a tmp dir
  (and on /dev/shm, a tmpfs like /run, when present);
- ``HealthFile.update`` rate-limited (the normal case: most ticks do not write);
- ``SystemdNotifier.watchdog`` to a bound fake NOTIFY_SOCKET;
- ``check_health`` (what ``mapof-service health`` does after start-up).

Usage: python benchmarks/bench_deployment.py [N]   (default N = 2000)
"""

from __future__ import annotations

import socket
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mapof_service.mission.health import HealthFile, check_health
from mapof_service.mission.systemd import SystemdNotifier


def _measure(label: str, call: Callable[[int], object], count: int) -> None:
    samples_us: list[float] = []
    for i in range(count):
        start = time.perf_counter_ns()
        call(i)
        samples_us.append((time.perf_counter_ns() - start) / 1000.0)
    samples_us.sort()
    p99 = samples_us[min(len(samples_us) - 1, int(0.99 * len(samples_us)))]
    print(
        f"{label:<48} median {statistics.median(samples_us):7.1f} µs   "
        f"p99 {p99:7.1f} µs   max {samples_us[-1]:8.1f} µs   (n={count})"
    )


def main() -> None:
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    with tempfile.TemporaryDirectory() as tmp:
        dirs = [("tmp dir", Path(tmp))]
        shm = Path("/dev/shm")
        if shm.is_dir():
            dirs.append(("/dev/shm (tmpfs)", Path(tempfile.mkdtemp(dir=shm))))
        for name, folder in dirs:
            every = HealthFile(folder / "health.json", min_interval_s=0.0)
            _measure(
                f"HealthFile.update, write every call, {name}",
                lambda i, h=every: h.update("flying", i),
                count,
            )
            limited = HealthFile(folder / "limited.json", min_interval_s=0.5)
            _measure(
                f"HealthFile.update, rate-limited 0.5 s, {name}",
                lambda i, h=limited: h.update("flying", i),
                count,
            )
            _measure(
                f"check_health, {name}", lambda _i, f=folder: check_health(f / "health.json"), count
            )

        sock_path = Path(tmp) / "notify.sock"
        manager = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        manager.bind(str(sock_path))
        manager.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        notifier = SystemdNotifier({"NOTIFY_SOCKET": str(sock_path), "WATCHDOG_USEC": "5000000"})

        def ping(_i: int) -> None:
            notifier.watchdog()
            manager.recv(64)  # drain so the queue never fills

        _measure("SystemdNotifier.watchdog (+ fake manager recv)", ping, count)
        idle = SystemdNotifier({})
        _measure("SystemdNotifier.watchdog, not under systemd", lambda _i: idle.watchdog(), count)
        print(f"notify failures: {notifier.send_failure_count}")
        manager.close()


if __name__ == "__main__":
    main()

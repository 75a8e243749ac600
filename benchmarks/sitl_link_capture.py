"""Capture the MAVLink that ArduCopter SITL sends to the services, with kernel timestamps.

Why: a service declares the FCU link lost when its newest position is older than
``fcu.telemetry_max_age_s``. When that happens on SITL, three things can be to blame and this
capture tells them apart, per packet, on the very link the service listens on:

- **SITL stalled** (the simulator was not scheduled): packets stop *and* SITL's own clock
  (``time_boot_ms`` of GLOBAL_POSITION_INT) falls behind the wall clock -- its real-time slip.
- **SITL sent no position** while its clock ran on: packets arrive but no GLOBAL_POSITION_INT,
  its ``time_boot_ms`` jumps with the wall clock.
- **The service was late** (its process or MAVSDK's thread not scheduled): the kernel received
  the positions on time, the service still saw them old.

It reads the loopback interface with an ``AF_PACKET`` socket (root) and a classic BPF filter
(IPv4, UDP, payload starting with a MAVLink magic byte), so nothing else reaches Python. Every
GLOBAL_POSITION_INT (33) and HEARTBEAT (0) becomes one JSON line with the kernel receive time
(``SO_TIMESTAMPNS``, CLOCK_REALTIME) and, every 0.5 s, a line with the load average, the CPU
pressure (``/proc/pressure/cpu``) and each SITL / service process's run-queue wait
(``/proc/PID/schedstat``: time it was runnable but not running).

    sudo python benchmarks/sitl_link_capture.py --out capture.jsonl --seconds 400

Loopback only: it opens no socket that sends anything.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import select
import socket
import struct
import time
from pathlib import Path

ETH_P_ALL = 0x0003
SO_ATTACH_FILTER = 26
SO_TIMESTAMPNS = 35
PACKET_OUTGOING = 4
MSG_GLOBAL_POSITION_INT = 33
MSG_HEARTBEAT = 0
MSG_SYSTEM_TIME = 2

# ldh [12]; jeq 0x800; ldb [23]; jeq 17 (UDP); ldb [42]; jeq 0xfd / 0xfe -> accept, else drop.
_BPF = (
    (0x28, 0, 0, 12),
    (0x15, 0, 6, 0x0800),
    (0x30, 0, 0, 23),
    (0x15, 0, 4, 17),
    (0x30, 0, 0, 42),
    (0x15, 1, 0, 0xFD),
    (0x15, 0, 1, 0xFE),
    (0x06, 0, 0, 0xFFFF),
    (0x06, 0, 0, 0),
)


class _SockFilter(ctypes.Structure):
    _fields_ = (
        ("code", ctypes.c_uint16),
        ("jt", ctypes.c_uint8),
        ("jf", ctypes.c_uint8),
        ("k", ctypes.c_uint32),
    )


class _SockFprog(ctypes.Structure):
    _fields_ = (("len", ctypes.c_uint16), ("filter", ctypes.POINTER(_SockFilter)))


def open_capture() -> tuple[socket.socket, object]:
    """A packet socket on ``lo`` that passes only IPv4 UDP datagrams carrying MAVLink."""
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    program = (_SockFilter * len(_BPF))(*(_SockFilter(*i) for i in _BPF))
    fprog = _SockFprog(len(_BPF), program)
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, bytes(fprog))
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.bind(("lo", 0))
    return sock, (program, fprog)  # keep the filter's memory alive with the socket


def mavlink_messages(payload: bytes) -> list[tuple[int, int, int, bytes]]:
    """(sysid, compid, msgid, message payload) of every MAVLink v1/v2 packet in a datagram."""
    out: list[tuple[int, int, int, bytes]] = []
    i = 0
    while i + 8 <= len(payload):
        magic = payload[i]
        if magic == 0xFD and i + 12 <= len(payload):
            length, incompat = payload[i + 1], payload[i + 2]
            sysid, compid = payload[i + 5], payload[i + 6]
            msgid = payload[i + 7] | payload[i + 8] << 8 | payload[i + 9] << 16
            body = payload[i + 10 : i + 10 + length]
            i += 10 + length + 2 + (13 if incompat & 1 else 0)
        elif magic == 0xFE:
            length = payload[i + 1]
            sysid, compid, msgid = payload[i + 3], payload[i + 4], payload[i + 5]
            body = payload[i + 6 : i + 6 + length]
            i += 6 + length + 2
        else:
            break
        out.append((sysid, compid, msgid, body))
    return out


def _u32(body: bytes, offset: int) -> int:
    # MAVLink v2 truncates trailing zero bytes: pad before unpacking.
    return int(struct.unpack_from("<I", body.ljust(offset + 4, b"\0"), offset)[0])


def _watched_pids() -> dict[int, str]:
    """SITL and service processes by pid (``arducopter`` / ``python -m mapof_service run``)."""
    found: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        text = b" ".join(argv).decode(errors="replace")
        if "arducopter" in argv[0].decode(errors="replace"):
            instance = argv[argv.index(b"-I") + 1].decode() if b"-I" in argv else "?"
            found[int(entry.name)] = f"sitl-I{instance}"
        elif "mapof_service" in text and b"run" in argv and b"--config" in argv:
            config = next((a.decode() for a in argv if a.endswith(b".yaml")), "?")
            found[int(entry.name)] = f"service:{config}"
    return found


def _schedstat(pid: int) -> tuple[int, int] | None:
    """(CPU time, run-queue wait) of all the process's threads so far, ns."""
    run_total = wait_total = 0
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return None
    for task in tasks:
        try:
            run_ns, wait_ns, _slices = (task / "schedstat").read_text().split()
        except (OSError, ValueError):
            continue
        run_total += int(run_ns)
        wait_total += int(wait_ns)
    return run_total, wait_total


def _nice_and_policy(pid: int) -> tuple[int | None, int | None]:
    """(niceness, scheduling policy: 0 normal, 2 SCHED_RR, ...) from ``/proc/PID/stat``."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[16]), int(fields[38])
    except (OSError, ValueError, IndexError):
        return None, None


def _pressure() -> float | None:
    try:
        first = Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except OSError:
        return None
    return float(first.split()[1].split("=")[1])


def _cpu_times() -> dict[str, int]:
    """Machine-wide CPU time so far from ``/proc/stat`` (USER_HZ ticks): busy, iowait, steal.

    ``steal`` is time the hypervisor ran something else while this (virtual) machine wanted
    its CPUs: a stall no priority inside the machine can prevent.
    """
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return {}
    user, nice, system, _idle, iowait, irq, softirq, steal = (int(f) for f in fields[:8])
    return {"busy": user + nice + system + irq + softirq, "iowait": iowait, "steal": steal}


def capture(out: Path, seconds: float) -> None:
    """Write the capture to ``out`` for ``seconds`` (JSON lines, see the module docstring)."""
    sock, _keep = open_capture()
    deadline = time.monotonic() + seconds
    next_sample = 0.0
    pids: dict[int, str] = {}
    next_scan = 0.0
    last_stat: dict[int, tuple[int, int]] = {}
    with out.open("w", encoding="utf-8") as sink:
        sink.write(json.dumps({"type": "clock", "mono_s": time.monotonic(), "real_s": time.time()}))
        sink.write("\n")
        while (now := time.monotonic()) < deadline:
            if now >= next_scan:
                pids = _watched_pids()
                next_scan = now + 2.0
            if now >= next_sample:
                next_sample = now + 0.5
                procs = {}
                for pid, name in pids.items():
                    stat = _schedstat(pid)
                    if stat is None:
                        continue
                    before = last_stat.get(pid, stat)
                    last_stat[pid] = stat
                    nice, policy = _nice_and_policy(pid)
                    procs[name] = {
                        "pid": pid,
                        "nice": nice,
                        "policy": policy,
                        "run_ms": (stat[0] - before[0]) / 1e6,
                        "wait_ms": (stat[1] - before[1]) / 1e6,
                    }
                sink.write(
                    json.dumps(
                        {
                            "type": "load",
                            "mono_s": now,
                            "real_s": time.time(),
                            "loadavg": os.getloadavg(),
                            "cpu_some_avg10": _pressure(),
                            "cpu_ticks": _cpu_times(),
                            "procs": procs,
                        }
                    )
                    + "\n"
                )
            ready, _, _ = select.select([sock], [], [], 0.1)
            if not ready:
                continue
            data, ancillary, _flags, address = sock.recvmsg(65535, 64)
            if address[2] == PACKET_OUTGOING:  # loopback shows every packet twice
                continue
            stamp_s = time.time()
            for level, kind, value in ancillary:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = struct.unpack("qq", value[:16])
                    stamp_s = sec + nsec / 1e9
            ihl = (data[14] & 0x0F) * 4
            src_port, dst_port = struct.unpack_from("!HH", data, 14 + ihl)
            for sysid, compid, msgid, body in mavlink_messages(data[14 + ihl + 8 :]):
                if compid != 1 or msgid not in (MSG_GLOBAL_POSITION_INT, MSG_HEARTBEAT):
                    continue
                record: dict[str, object] = {
                    "type": "pos" if msgid == MSG_GLOBAL_POSITION_INT else "hb",
                    "kernel_s": stamp_s,
                    "sysid": sysid,
                    "src": src_port,
                    "dst": dst_port,
                }
                if msgid == MSG_GLOBAL_POSITION_INT:
                    record["boot_ms"] = _u32(body, 0)
                sink.write(json.dumps(record) + "\n")


def main() -> None:
    """Command line: ``--out FILE --seconds S``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="JSON-lines file to write")
    parser.add_argument("--seconds", type=float, default=600.0, help="capture duration, s")
    args = parser.parse_args()
    capture(args.out, args.seconds)


if __name__ == "__main__":
    main()

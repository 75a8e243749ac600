"""The floor under the service's CPU: the same MAVSDK link and Zenoh topology, none of its logic.

``bench_loop.py --vehicle mavlink`` measures ``mapof-service run``. This benchmark measures a
process (the *floor* process) that holds what the service holds outside its tick and nothing
else:

- ``--parts mavsdk``: a ``MavsdkVehicle`` (the service's adapter, real mavsdk) connected to
  ``mapof-service sim-vehicle`` over UDP on loopback, ready, armed, taken off, then flying
  offboard velocity at 20 Hz (``send_setpoint`` each tick, as the service's executor does);
- ``--parts zenoh``: a Zenoh session built from the service's ``ZenohConfig`` (listening, and
  connecting to the GCS and 2 peers, as in ``bench_loop``) with the service's declarations (state
  and status publishers, the state subscriber, the command queryable, the liveliness subscriber
  and token); it puts one pre-encoded state at 20 Hz (and a status at 2 Hz) and receives the 2
  peers' states at 20 Hz each (the callback appends the bytes; the tick drops them);
- ``--parts mavsdk,zenoh`` (default): both, on one asyncio loop with one 20 Hz timer.

The GCS and the 2 peers run in this (parent) process, as in ``bench_loop``. Over ``--seconds``
the parent reads every thread of the floor process from /proc (CPU, voluntary context switches
= wake-ups) and prints them by name: the floor process names its threads after setup (``comm``,
15 characters): Python threads by their Python name, the threads MAVSDK's C++ core started by
the phase that started them, Zenoh's runtime threads keep their own names (``rx-0`` …).

Usage: ``python benchmarks/bench_floor.py [--seconds 30] [--parts mavsdk,zenoh]
[--py-spy-dump FILE]``; the last line printed is JSON.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import signal
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_loop import (  # noqa: E402
    FLEET,
    free_udp_port,
    peer_sessions,
    publish_peer,
    spawn_sim_vehicle,
    stop_simulator,
)

from peers.testing import free_tcp_port, loopback_zenoh_config, make_state  # noqa: E402
from peers.wire import MissionState  # noqa: E402

CONTROL_PERIOD_S = 0.05


# ---------------------------------------------------------------------- the floor process


def _tids() -> set[int]:
    return {int(t) for t in os.listdir("/proc/self/task")}


def _name_thread(tid: int, name: str) -> None:
    """Set a thread's ``comm`` (what /proc, top -H and bench_loop show); best effort."""
    with contextlib.suppress(OSError):
        Path(f"/proc/self/task/{tid}/comm").write_text(name[:15])


def _python_names() -> dict[int, str]:
    return {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}


def _label(new: set[int], prefix: str) -> dict[int, str]:
    """Name the threads in ``new``: Python threads by their name, the others ``prefix-N``."""
    python = _python_names()
    labels: dict[int, str] = {}
    for index, tid in enumerate(sorted(new)):
        comm = Path(f"/proc/self/task/{tid}/comm").read_text().strip()
        if tid in python:
            name = python[tid].replace(" (pyo3-closure)", "").replace("Thread-", "pyo3-")
            name = name.replace("mavsdk-cmd_", "mavsdk-cmd-")
        elif comm != "python" and not comm.startswith("python"):
            name = comm  # Zenoh's runtime threads name themselves (rx-0, tx-0, …)
        else:
            name = f"{prefix}-{index}"
        labels[tid] = name
        _name_thread(tid, name)
    return labels


async def floor_process(args: argparse.Namespace) -> None:
    """The measured process: connect, fly, publish and receive until SIGTERM."""
    from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
    from mapof_service.vehicle.protocol import VehicleRefused, VelocitySetpoint

    parts = set(args.parts.split(","))
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    labels: dict[int, str] = {}
    vehicle = None
    session = None
    inbox: deque[tuple[str, bytes, float]] = deque(maxlen=64)
    received = 0
    if "mavsdk" in parts:
        before = _tids()
        # As mission/runner.py builds it (telemetry_timeout_s = fcu.telemetry_max_age_s).
        vehicle = MavsdkVehicle(f"udpin://127.0.0.1:{args.mavlink_port}", system_id=1,
                                telemetry_timeout_s=0.3)
        await vehicle.connect(30.0)
        await vehicle.wait_ready(60.0)
        await vehicle.set_guided()
        await vehicle.arm()
        await vehicle.takeoff(3.0)
        deadline = time.monotonic() + 30.0
        while not vehicle.telemetry().alt_rel_m >= 2.7:  # NaN before the first position
            if time.monotonic() > deadline:
                raise RuntimeError("no climb to 2.7 m in 30 s")
            await asyncio.sleep(0.1)
        labels.update(_label(_tids() - before, "mavsdk-c"))
    publisher = status_publisher = state_subscriber = None
    declared: list[Any] = []
    if "zenoh" in parts:
        import zenoh

        from peers import keys

        before = _tids()
        config = loopback_zenoh_config(args.listen, [int(p) for p in args.connect.split(",")])
        session = zenoh.open(config.to_zenoh_config())

        def on_state(sample: zenoh.Sample) -> None:
            nonlocal received
            received += 1
            inbox.append((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

        publisher = session.declare_publisher(
            keys.uav_state(FLEET, "uav1"), encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA_HIGH,
        )
        status_publisher = session.declare_publisher(
            keys.uav_status(FLEET, "uav1"), encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA_LOW,
        )
        if args.state_handler == "ring":
            # No callback thread: Zenoh's rx thread fills a ring, the tick takes what is there.
            state_subscriber = session.declare_subscriber(
                keys.all_uav_states(FLEET), zenoh.handlers.RingChannel(64),
                allowed_origin=zenoh.Locality.REMOTE)
        else:
            state_subscriber = session.declare_subscriber(
                keys.all_uav_states(FLEET), on_state, allowed_origin=zenoh.Locality.REMOTE)
        declared = [
            publisher,
            status_publisher,
            state_subscriber,
            session.declare_queryable(keys.uav_cmd(FLEET, "uav1"), lambda query: query.drop()),
            session.liveliness().declare_subscriber(keys.all_alive(FLEET), lambda sample: None,
                                                    history=True),
            session.liveliness().declare_token(keys.uav_alive(FLEET, "uav1")),
        ]
        await asyncio.sleep(0.5)  # the callback threads start with the first samples
        labels.update(_label(_tids() - before, "zenoh-py"))
    labels.update(_label(_tids() - set(labels) - {os.getpid()}, "other"))
    state_json = make_state(FLEET, "uav1", state=MissionState.AVOIDING).model_dump_json().encode()
    print(json.dumps({"ready": True, "threads": {str(k): v for k, v in labels.items()}}),
          flush=True)
    ticks = expiries = setpoint_ns = put_ns = 0
    next_s = loop.time()
    while not stop.is_set():
        ticks += 1
        if vehicle is not None:
            started_ns = time.thread_time_ns()
            heading = vehicle.telemetry().heading_deg
            try:
                await vehicle.send_setpoint(VelocitySetpoint(0.0, 0.5, 0.0, heading))
                setpoint_ns += time.thread_time_ns() - started_ns
            except VehicleRefused:  # the deadman ended a late setpoint (a profiler paused us)
                expiries += 1
                await vehicle.set_guided()
        if publisher is not None:
            started_ns = time.thread_time_ns()
            publisher.put(state_json)
            put_ns += time.thread_time_ns() - started_ns
            if ticks % 10 == 0 and status_publisher is not None:
                status_publisher.put(b'{"status":"floor"}')
            if args.state_handler == "ring":
                while (sample := state_subscriber.try_recv()) is not None:
                    received += 1
                    inbox.append((str(sample.key_expr), sample.payload.to_bytes(),
                                  time.monotonic()))
            inbox.clear()
        next_s += CONTROL_PERIOD_S
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(max(0.0, next_s - loop.time())):
                await stop.wait()
    if vehicle is not None:
        await vehicle.hold()
        await vehicle.close()
    for entity in reversed(declared):
        with contextlib.suppress(Exception):
            entity.undeclare()
    if session is not None:
        session.close()  # type: ignore[no-untyped-call]
    # Thread CPU per call on the loop (each after ~50 ms of sleep, i.e. cold), µs.
    print(json.dumps({"ticks": ticks, "states_received": received,
                      "setpoint_expiries": expiries,
                      "telemetry_and_send_setpoint_us": round(setpoint_ns / max(1, ticks) / 1e3, 1),
                      "state_put_us": round(put_ns / max(1, ticks) / 1e3, 1)}), flush=True)


# ---------------------------------------------------------------------- the parent


def thread_snapshot(pid: int) -> dict[str, tuple[str, float, int]]:
    """Per thread of ``pid``: (comm, CPU s, voluntary context switches) from /proc.

    CPU from ``schedstat`` (ns on a CPU, exact; ``stat``'s utime + stime count 10 ms ticks, too
    coarse for threads at 0.1 %).
    """
    out: dict[str, tuple[str, float, int]] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            run_ns = int((task / "schedstat").read_text().split()[0])
            comm = (task / "comm").read_text().strip()
            status = (task / "status").read_text()
        except OSError:
            continue  # the thread ended meanwhile
        switches = next(int(line.split()[1]) for line in status.splitlines()
                        if line.startswith("voluntary_ctxt_switches"))
        out[task.name] = (comm, run_ns / 1e9, switches)
    return out


def thread_table(pid: int, before: dict[str, tuple[str, float, int]],
                 after: dict[str, tuple[str, float, int]], seconds: float) -> list[dict[str, Any]]:
    """CPU % of one core and wake-ups/s of every thread of ``pid``, busiest first."""
    rows = []
    for tid, (comm, cpu_s, switches) in after.items():
        cpu0, switches0 = before.get(tid, (comm, 0.0, 0))[1:]
        rows.append({"tid": int(tid), "name": "main (event loop)" if int(tid) == pid else comm,
                     "cpu_percent": round(100.0 * (cpu_s - cpu0) / seconds, 3),
                     "wakeups_s": round((switches - switches0) / seconds, 1)})
    rows.sort(key=lambda r: (-r["cpu_percent"], -r["wakeups_s"]))
    return rows


def group_of(name: str) -> str:
    """The group a floor thread's name belongs to (as bench_loop groups the service's)."""
    if name.startswith("main"):
        return "event_loop"
    if name.split("-", maxsplit=1)[0] in ("rx", "tx", "net", "app", "acc"):
        return "zenoh"
    if name.startswith(("mavsdk-core", "mavsdk-callback", "mavsdk-c-")):
        return "mavsdk_core"
    if name.startswith("pyo3"):
        return "zenoh_callbacks"
    return "other"


async def parent(args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    parts = set(args.parts.split(","))
    gcs_port, p2, p3, p1 = (free_tcp_port() for _ in range(4))
    mavlink_port = free_udp_port()
    simulator = None
    if "mavsdk" in parts:
        simulator = await spawn_sim_vehicle(mavlink_port, *args.sim_arg)
    stop_peers = asyncio.Event()
    buses, gcs = peer_sessions(p2, p3, gcs_port)
    child_env = dict(os.environ)
    if args.zenoh_runtime is not None:
        child_env["ZENOH_RUNTIME"] = args.zenoh_runtime
    async with gcs, buses[0], buses[1]:
        publishers = [
            asyncio.create_task(publish_peer(buses[0], "uav2", 12.0, 0.8, stop_peers)),
            asyncio.create_task(publish_peer(buses[1], "uav3", 40.0, -0.8, stop_peers)),
        ]
        child = await asyncio.create_subprocess_exec(
            sys.executable, __file__, "--child", "--parts", args.parts,
            "--state-handler", args.state_handler,
            "--mavlink-port", str(mavlink_port), "--listen", str(p1),
            "--connect", f"{gcs_port},{p2},{p3}",
            cwd=REPO, env=child_env, stdout=asyncio.subprocess.PIPE,
        )
        try:
            assert child.stdout is not None
            line = await asyncio.wait_for(child.stdout.readline(), 90)
            if not line:
                raise RuntimeError("the floor process ended before it was ready")
            labels = json.loads(line)["threads"]
            await asyncio.sleep(2.0)  # settle
            t0 = time.monotonic()
            threads0 = thread_snapshot(child.pid)
            if args.py_spy_dump is not None:
                await asyncio.sleep(args.seconds / 2)
                dump = await asyncio.create_subprocess_exec(
                    str(Path(sys.executable).with_name("py-spy")), "dump", "--native",
                    "--pid", str(child.pid), stdout=asyncio.subprocess.PIPE,
                    stderr=asyncio.subprocess.STDOUT,
                )
                text, _ = await dump.communicate()
                args.py_spy_dump.write_bytes(text)
            await asyncio.sleep(max(0.0, t0 + args.seconds - time.monotonic()))
            threads1 = thread_snapshot(child.pid)
            t1 = time.monotonic()
            child.send_signal(signal.SIGTERM)
            tail = await asyncio.wait_for(child.stdout.read(), 30)
            await asyncio.wait_for(child.wait(), 10)
        finally:
            if child.returncode is None:
                child.kill()
                await child.wait()
            stop_peers.set()
            if simulator is not None:
                await stop_simulator(simulator)
            for task in publishers:
                await task
    seconds = t1 - t0
    rows = thread_table(child.pid, threads0, threads1, seconds)
    groups: dict[str, dict[str, float]] = {}
    for row in rows:
        group = groups.setdefault(group_of(row["name"]), {"cpu_percent": 0.0, "wakeups_s": 0.0})
        group["cpu_percent"] = round(group["cpu_percent"] + row["cpu_percent"], 3)
        group["wakeups_s"] = round(group["wakeups_s"] + row["wakeups_s"], 1)
    final = [json.loads(x) for x in tail.decode().splitlines() if x.startswith("{")]
    return {"seconds": round(seconds, 2), "parts": args.parts,
            "zenoh_runtime": args.zenoh_runtime, "sim_args": args.sim_arg,
            "state_handler": args.state_handler,
            "cpu_percent_one_core": round(sum(r["cpu_percent"] for r in rows), 2),
            "wakeups_s": round(sum(r["wakeups_s"] for r in rows), 1),
            "groups": groups, "threads": rows, "labels": labels,
            "floor_process": final[-1] if final else None}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="measured window, s")
    parser.add_argument("--parts", default="mavsdk,zenoh",
                        help="what the floor process holds: mavsdk, zenoh or both")
    parser.add_argument("--zenoh-runtime", default=None,
                        help="ZENOH_RUNTIME for the floor process (default: inherited)")
    parser.add_argument("--state-handler", choices=["callback", "ring"], default="callback",
                        help="peer states: a callback (the service's way: zenoh-python's "
                             "callback thread) or a RingChannel the tick drains (no thread)")
    parser.add_argument("--sim-arg", action="append", default=[],
                        help="extra argument for sim-vehicle (repeat), e.g. --sim-arg=--seed=1")
    parser.add_argument("--py-spy-dump", type=Path, metavar="FILE",
                        help="py-spy dump --native of the floor process half-way, to FILE")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--mavlink-port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--listen", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if not set(args.parts.split(",")) <= {"mavsdk", "zenoh"}:
        parser.error(f"--parts: {args.parts!r} is not a subset of mavsdk,zenoh")
    if args.child:
        asyncio.run(floor_process(args))
        return 0
    with tempfile.TemporaryDirectory(prefix="bench_floor_") as tmp:
        result = asyncio.run(parent(args, Path(tmp)))
    print(f"floor ({result['parts']}): {result['cpu_percent_one_core']} % of one core, "
          f"{result['wakeups_s']:g} wake-ups/s over {result['seconds']} s")
    for name, group in sorted(result["groups"].items(), key=lambda g: -g[1]["cpu_percent"]):
        print(f"  {name:16s} {group['cpu_percent']:6.3f} %  {group['wakeups_s']:6.1f}/s")
    print("threads:")
    for row in result["threads"]:
        if row["cpu_percent"] > 0 or row["wakeups_s"] > 0.5:
            print(f"  {row['name']:18s} {row['cpu_percent']:6.3f} %  {row['wakeups_s']:6.1f}/s")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark the service's 20 Hz loop: a real `mapof-service run` process, 2 peers, real Zenoh.

The measured process is ``mapof-service run`` with the in-process simulated vehicle (its physics
thread runs inside the measured process; its own cost is measured separately and printed), a
GCS and two peer drones (this process, publishing their states at 20 Hz over real Zenoh on
loopback, placed on the flight path so the law has peers to avoid). After the start command the
drone flies for ``--seconds`` (default 60); then:

- period error p50/p99/max (|actual − scheduled tick start|) and compute time per tick, from the
  flight recorder's per-tick records;
- CPU % of one core of the service process (utime + stime from /proc over the window);
- resident memory (VmRSS / VmHWM) of the service process.

With ``--vehicle mavlink`` the service flies ``MavsdkVehicle`` (the real mavsdk library) against
``mapof-service sim-vehicle`` over MAVLink on loopback UDP instead.

``--ack-delay S`` (with ``--vehicle mavlink``) makes the MAVLink simulator send every COMMAND_ACK
S seconds late, and ``--restarts N`` holds and resumes the drone N times during the window, so
the window contains the round trips a slow link makes slow (the GUIDED switch and
``offboard.start`` of every resume, the hold's ``offboard.stop``): ticks are then measured in
``avoiding`` and ``holding``. The loop never awaits one, so the period p99 must not move.

``--flood-rate N --flood-bytes B`` (issue 11) makes a hostile peer put N payloads of B bytes per
second on another drone's state key (from the GCS session, congestion BLOCK so they arrive) for
the whole window: the service drops them in the Zenoh callback before any decoding, so the
period figures must not move; the health file's ``state_oversized`` counter is printed.

Usage: ``python benchmarks/bench_loop.py [--seconds 60] [--vehicle simulated|mavlink]
[--output-mode velocity] [--ack-delay 1 --restarts 4] [--flood-rate 20 --flood-bytes 1000000]``.
Targets (issue 4): p99 period error ≤ 2 ms, CPU ≤ 3 % of one core, RSS ≤ 150 MB.
``benchmarks/bench_floor.py`` measures the same MAVSDK link and Zenoh topology without the
service's logic (the floor under these figures).
"""

from __future__ import annotations

import argparse
import asyncio
import atexit
import itertools
import json
import os
import signal
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from mapof_service.core.frames import LocalFrame  # noqa: E402
from mapof_service.mission.recorder import read_records  # noqa: E402
from mapof_service.vehicle.simulated import SimulatedPhysics, SimulatedVehicle  # noqa: E402
from peers.bus import FleetBus  # noqa: E402
from peers.config import SigningConfig  # noqa: E402
from peers.gcs import GcsClient  # noqa: E402
from peers.peer_table import PeerTable  # noqa: E402
from peers.testing import free_tcp_port, loopback_zenoh_config, make_state  # noqa: E402
from peers.wire import CommandAck, CommandVerb, MissionCommand, MissionState  # noqa: E402

ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}
FRAME = LocalFrame(ORIGIN["lat_deg"], ORIGIN["lon_deg"], ORIGIN["alt_amsl_m"])
FLEET = "bench"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` from /proc, seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def thread_snapshot(pid: int) -> dict[str, tuple[str, float, int]]:
    """Per thread of ``pid``: (comm, CPU s, voluntary context switches) from /proc."""
    out: dict[str, tuple[str, float, int]] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            comm = (task / "comm").read_text().strip()
            status = (task / "status").read_text()
        except OSError:
            continue  # the thread ended meanwhile
        switches = next(int(line.split()[1]) for line in status.splitlines()
                        if line.startswith("voluntary_ctxt_switches"))
        out[task.name] = (comm, (int(fields[11]) + int(fields[12])) / CLK_TCK, switches)
    return out


def thread_split(pid: int, before: dict[str, tuple[str, float, int]],
                 after: dict[str, tuple[str, float, int]], seconds: float) -> dict[str, Any]:
    """CPU % of one core and wake-ups/s per thread group: the event loop (the main thread),
    Zenoh's runtime (rx-/tx-/net-/app-/acc- threads), MAVSDK's C++ threads (``MavsdkVehicle``
    names them mavsdk-core, mavsdk-callback), every other thread (the pyo3 callback threads,
    recorder, deadman, watchdogs, executors; their names are all "python"), and the busiest
    single threads."""
    groups: dict[str, list[float]] = {"event_loop": [0.0, 0.0], "zenoh": [0.0, 0.0],
                                      "mavsdk": [0.0, 0.0], "other": [0.0, 0.0]}
    threads = []
    for tid, (comm, cpu_s, switches) in after.items():
        cpu0, switches0 = before.get(tid, (comm, 0.0, 0))[1:]
        cpu_pct = 100.0 * (cpu_s - cpu0) / seconds
        wakes = (switches - switches0) / seconds
        group = ("event_loop" if tid == str(pid)
                 else "zenoh" if comm.split("-")[0] in ("rx", "tx", "net", "app", "acc")
                 else "mavsdk" if comm.startswith(("mavsdk-core", "mavsdk-callback"))
                 else "other")
        groups[group][0] += cpu_pct
        groups[group][1] += wakes
        threads.append({"tid": int(tid), "comm": comm, "cpu_percent": round(cpu_pct, 2),
                        "wakeups_s": round(wakes, 1)})
    threads.sort(key=lambda t: (-t["cpu_percent"], -t["wakeups_s"]))
    return {**{name: {"cpu_percent": round(cpu, 2), "wakeups_s": round(wakes, 1)}
               for name, (cpu, wakes) in groups.items()},
            "busiest": threads[:8]}


def memory_kib(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM of ``pid``, KiB."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(value.split()[0])
    return out


def pct(values: list[float], fraction: float) -> float:
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, round(fraction * len(ordered)) - 1))
    return ordered[index]


def physics_cpu_percent(seconds: float, step_hz: float) -> float:
    """CPU % of one core of the simulated vehicle's physics thread alone (this process)."""
    vehicle = SimulatedVehicle(origin_lat_deg=ORIGIN["lat_deg"], origin_lon_deg=ORIGIN["lon_deg"],
                               origin_alt_amsl_m=ORIGIN["alt_amsl_m"],
                               physics=SimulatedPhysics(step_hz=step_hz))

    async def go() -> float:
        await vehicle.connect(1.0)
        start_cpu, start = time.process_time(), time.monotonic()
        await asyncio.sleep(seconds)
        used = time.process_time() - start_cpu
        elapsed = time.monotonic() - start
        await vehicle.close()
        return 100.0 * used / elapsed

    return asyncio.run(go())


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def health_path(folder: Path) -> Path:
    """The health file: on tmpfs (/dev/shm) as deployed (/run, /dev/shm), else in ``folder``."""
    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        path = shm / f"bench_loop_health_{folder.name}.json"
        atexit.register(path.unlink, True)
        return path
    return folder / "health.json"


def write_config(folder: Path, *, listen: int, connect: list[int], output_mode: str,
                 step_hz: float, mavlink_port: int | None, law: str = "mapof_plus") -> Path:
    fcu: dict[str, Any] = {"kind": "simulated", "url": "sim://bench", "telemetry_max_age_s": 0.3}
    if mavlink_port is not None:
        fcu = {"kind": "mavsdk", "url": f"udpin://127.0.0.1:{mavlink_port}",
               "telemetry_max_age_s": 0.3, "ready_timeout_s": 30}
    config: dict[str, Any] = {
        "uav_id": "uav1",
        "fleet": FLEET,
        "fcu": fcu,
        "simulated": {"start_x_m": 0.0, "start_y_m": 0.0, "climb_rate_m_s": 3.0,
                      "step_hz": step_hz},
        "origin": ORIGIN,
        "goal": {"x_m": 150.0, "y_m": 0.0},
        "control_law": law,
        "mapof": {"k_eta": 1.0, "k_g": 2.0, "k_zeta": 2.0, "r_m": 3.0, "r_d": 6.0,
                  "temp_target_distance_m": 9.5},
        "flight": {"altitude_m": 3.0},
        "control": {"rate_hz": 20, "output_mode": output_mode, "max_speed_m_s": 0.7,
                    "stats_interval_s": 10},
        "failsafe": {"stuck_time_s": 120, "geofence_max_distance_m": 500},
        "zenoh": loopback_zenoh_config(listen, connect).model_dump(mode="json"),
        "signing": {"insecure": True},
        "recorder": {"folder": str(folder / "logs")},
        # On a tmpfs as deployed (/run under systemd, /dev/shm in the image; docs/deployment.md).
        "health_file_path": str(health_path(folder)),
        "log_level": "WARNING",
    }
    path = folder / "bench.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


async def refuse(command: MissionCommand) -> CommandAck:
    return CommandAck(command_id=command.command_id, uav_id="x", accepted=False,
                      reason="bench peer", state=MissionState.HOLDING)


async def publish_peer(bus: FleetBus, uav_id: str, x_m: float, y_m: float,
                       stop: asyncio.Event) -> int:
    lat, lon = FRAME.to_geodetic(x_m, y_m)
    boot = f"bench{uav_id}"
    seq = 0
    next_s = time.monotonic()
    while not stop.is_set():
        seq += 1
        bus.publish_state(make_state(FLEET, uav_id, seq=seq, boot_id=boot, lat_deg=lat,
                                     lon_deg=lon, state=MissionState.HOLDING, radius_m=0.5,
                                     max_speed_m_s=0.7))
        next_s += 0.05
        await asyncio.sleep(max(0.0, next_s - time.monotonic()))
    return seq


async def spawn_sim_vehicle(mavlink_port: int, *extra: str) -> asyncio.subprocess.Process:
    """``mapof-service sim-vehicle`` on ``mavlink_port`` at the bench's home, ready after 1 s."""
    home = f"{ORIGIN['lat_deg']},{ORIGIN['lon_deg']},{ORIGIN['alt_amsl_m']}"
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "mapof_service", "sim-vehicle", "--port", str(mavlink_port),
        f"--home={home}", "--start", "0,0", "--ready-after", "1", *extra,
        cwd=REPO, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL,
    )


async def stop_simulator(simulator: asyncio.subprocess.Process) -> None:
    """SIGTERM the simulator and wait up to 10 s for it, then kill it."""
    simulator.send_signal(signal.SIGTERM)
    try:
        await asyncio.wait_for(simulator.wait(), 10)
    except TimeoutError:
        simulator.kill()
        await simulator.wait()


def peer_sessions(p2: int, p3: int, gcs_port: int) -> tuple[list[FleetBus], GcsClient]:
    """The two peer drones' buses (uav2 listening on p2, uav3 on p3) and the GCS (gcs_port)."""
    signing = SigningConfig(insecure=True)
    buses = [
        FleetBus(loopback_zenoh_config(port), fleet=FLEET, uav_id=uav_id, signing=signing,
                 command_handler=refuse, peer_table=PeerTable(FLEET, uav_id))
        for uav_id, port in (("uav2", p2), ("uav3", p3))
    ]
    return buses, GcsClient(loopback_zenoh_config(gcs_port), fleet=FLEET, gcs_id="gcs",
                            signer=None)


async def bench(args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    gcs_port, p2, p3, p1 = (free_tcp_port() for _ in range(4))
    mavlink_port = free_udp_port() if args.vehicle == "mavlink" else None
    config_path = write_config(folder, listen=p1, connect=[gcs_port, p2, p3],
                               output_mode=args.output_mode, step_hz=args.physics_hz,
                               mavlink_port=mavlink_port, law=args.law)
    simulator = None
    if mavlink_port is not None:
        simulator = await spawn_sim_vehicle(mavlink_port, "--ack-delay", str(args.ack_delay))
    stop_peers = asyncio.Event()
    buses, gcs = peer_sessions(p2, p3, gcs_port)
    async with gcs, buses[0], buses[1]:
        # Peers on the flight path (x east): one just off the line, one further on.
        publishers = [
            asyncio.create_task(publish_peer(buses[0], "uav2", 12.0, 0.8, stop_peers)),
            asyncio.create_task(publish_peer(buses[1], "uav3", 40.0, -0.8, stop_peers)),
        ]
        process = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "mapof_service", "run", "--config", str(config_path),
            cwd=REPO, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
        )
        stderr_lines: list[str] = []

        async def drain() -> None:
            assert process.stderr is not None
            async for line in process.stderr:
                stderr_lines.append(line.decode(errors="replace"))

        drainer = asyncio.create_task(drain())
        try:
            deadline = time.monotonic() + 30
            while not any(e.uav_id == "uav1" and e.state.state == MissionState.READY
                          for e in gcs.entries()):
                if time.monotonic() > deadline or process.returncode is not None:
                    raise RuntimeError("service did not become READY:\n" + "".join(stderr_lines))
                await asyncio.sleep(0.05)
            results = await gcs.send(CommandVerb.START, ["uav1"], timeout_s=5.0)
            if not results[0].accepted:
                raise RuntimeError(f"start refused: {results[0].reason}")
            while not any(e.uav_id == "uav1" and e.state.state == MissionState.AVOIDING  # noqa: ASYNC110
                          for e in gcs.entries()):
                await asyncio.sleep(0.02)
            await asyncio.sleep(1.0)  # settle
            profiler = None
            if args.py_spy is not None:
                # Samples of the running service (only while on a CPU: --idle is not given),
                # collapsed stacks; --nonblocking: the service is not paused to sample it.
                profiler = await asyncio.create_subprocess_exec(
                    str(Path(sys.executable).with_name("py-spy")), "record", "--pid",
                    str(process.pid), "--duration", str(int(args.seconds)),
                    "--rate", str(args.py_spy_rate),
                    "--nonblocking", "--threads", "--format", "raw", "-o", str(args.py_spy),
                    stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL,
                )
            cpu0, t0 = cpu_seconds(process.pid), time.monotonic()
            threads0 = thread_snapshot(process.pid)
            flooding = asyncio.create_task(
                flood(gcs, args.flood_rate, args.flood_bytes, args.seconds)
            )
            restarts = await hold_resume_cycles(gcs, args.restarts, args.seconds)
            await asyncio.sleep(max(0.0, t0 + args.seconds - time.monotonic()))
            flood_sent = await flooding
            await asyncio.sleep(1.1)  # one more health-file write (1 Hz)
            health = json.loads(health_path(folder).read_text())
            cpu1, t1 = cpu_seconds(process.pid), time.monotonic()
            threads = thread_split(process.pid, threads0, thread_snapshot(process.pid), t1 - t0)
            if profiler is not None:
                await asyncio.wait_for(profiler.wait(), 30)
            memory = memory_kib(process.pid)
            states = [e.state for e in gcs.entries() if e.uav_id == "uav1"]
            process.send_signal(signal.SIGTERM)
            exit_code = await asyncio.wait_for(process.wait(), 20)
        finally:
            if process.returncode is None:
                process.kill()
                await process.wait()
            drainer.cancel()
            stop_peers.set()
            if simulator is not None:
                await stop_simulator(simulator)
            sent = [await task for task in publishers]
    logs = sorted((folder / "logs").glob("*.jsonl"))
    measured = ("avoiding", "holding") if args.restarts else ("avoiding",)
    ticks = [r for r in read_records(logs[-1]) if r.get("type") == "tick"
             and t0 <= r["t_s"] <= t1 and r["state"] in measured]
    errors = [t["period_error_ms"] for t in ticks]
    computes = [t["compute_ms"] for t in ticks]
    sigma_switches = sum(1 for a, b in itertools.pairwise(ticks) if a["sigma"] != b["sigma"])
    peer_seen = sum(1 for t in ticks if t["peers"])
    return {
        "seconds": round(t1 - t0, 2),
        "vehicle": args.vehicle,
        "output_mode": args.output_mode,
        "ticks": len(ticks),
        "tick_rate_hz": round(len(ticks) / (t1 - t0), 2),
        "period_error_ms": {"p50": round(statistics.median(errors), 3),
                            "p99": round(pct(errors, 0.99), 3), "max": round(max(errors), 3)},
        "compute_ms": {"p50": round(statistics.median(computes), 3),
                       "p99": round(pct(computes, 0.99), 3), "max": round(max(computes), 3)},
        "cpu_percent_one_core": round(100.0 * (cpu1 - cpu0) / (t1 - t0), 2),
        "threads": threads,
        "law": args.law,
        "rss_mib": round(memory.get("VmRSS", 0) / 1024, 1),
        "rss_peak_mib": round(memory.get("VmHWM", 0) / 1024, 1),
        "ticks_with_peers": peer_seen,
        "region_switches": sigma_switches,
        "peer_states_sent": sent,
        "published_p99_ms": states[-1].period_error_p99_ms if states else None,
        "exit_code_after_sigterm": exit_code,
        "ack_delay_s": args.ack_delay,
        "hold_resume_cycles": restarts,
        "ticks_missed": max(0, round((t1 - t0) * 20) - len(ticks)),
        "flood": {"rate_hz": args.flood_rate, "bytes": args.flood_bytes, "sent": flood_sent,
                  "state_oversized": health.get("counters", {}).get("state_oversized"),
                  "state_received": health.get("counters", {}).get("state_received"),
                  "state_invalid": health.get("counters", {}).get("state_invalid")},
    }


async def flood(gcs: GcsClient, rate_hz: float, size_bytes: int, seconds: float) -> int:
    """Put ``size_bytes`` junk states on uav9's key at ``rate_hz`` for ``seconds``; the count."""
    if rate_hz <= 0:
        return 0
    import zenoh

    from peers import keys

    publisher = gcs.session.declare_publisher(
        keys.uav_state(FLEET, "uav9"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    payload = b'{"pad":"' + b"x" * max(0, size_bytes - 10) + b'"}'
    sent = 0
    next_s = start_s = time.monotonic()
    while time.monotonic() - start_s < seconds and sent < int(rate_hz * seconds) + 1:
        await asyncio.to_thread(publisher.put, payload)
        sent += 1
        next_s += 1.0 / rate_hz
        await asyncio.sleep(max(0.0, next_s - time.monotonic()))
    publisher.undeclare()
    return sent


async def hold_resume_cycles(gcs: GcsClient, count: int, seconds: float) -> int:
    """Hold, then resume, ``count`` times spread over ``seconds``; the completed cycles."""
    done = 0
    if count <= 0:
        return done
    spacing_s = seconds / count
    for _ in range(count):
        cycle_start = time.monotonic()
        await asyncio.sleep(spacing_s * 0.3)
        held = await gcs.send(CommandVerb.HOLD, ["uav1"], timeout_s=5.0)
        await asyncio.sleep(spacing_s * 0.3)
        resumed = await gcs.send(CommandVerb.RESUME, ["uav1"], timeout_s=5.0)
        if held[0].accepted and resumed[0].accepted:
            done += 1
        await asyncio.sleep(max(0.0, cycle_start + spacing_s - time.monotonic()))
    return done


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="measured flight time, s")
    parser.add_argument("--output-mode", choices=["velocity", "position", "goto"],
                        default="velocity")
    parser.add_argument("--vehicle", choices=["simulated", "mavlink"], default="simulated",
                        help="in-process simulated vehicle, or MavsdkVehicle (real mavsdk) "
                             "against `mapof-service sim-vehicle` over MAVLink UDP")
    parser.add_argument("--ack-delay", type=float, default=0.0,
                        help="MAVLink simulator: every COMMAND_ACK this many s late (mavlink)")
    parser.add_argument("--restarts", type=int, default=0,
                        help="hold + resume this many times in the window (offboard restarts)")
    parser.add_argument("--flood-rate", type=float, default=0.0,
                        help="hostile states per second on another drone's key (issue 11)")
    parser.add_argument("--flood-bytes", type=int, default=1_000_000,
                        help="size of each hostile state, bytes")
    parser.add_argument("--py-spy", type=Path, metavar="FILE",
                        help="also profile the service with py-spy (root/ptrace) during the "
                             "window: collapsed stacks to FILE (CPU figures then include "
                             "py-spy's sampling cost)")
    parser.add_argument("--py-spy-rate", type=int, default=250,
                        help="py-spy's sampling rate, Hz")
    parser.add_argument("--law", choices=["mapof_plus", "mapof"], default="mapof_plus",
                        help="control_law of the service (mapof_plus is the default law)")
    parser.add_argument("--physics-hz", type=float, default=50.0,
                        help="simulated vehicle's physics rate (runs inside the service process)")
    args = parser.parse_args()
    if args.ack_delay and args.vehicle != "mavlink":
        parser.error("--ack-delay needs --vehicle mavlink (the MAVLink simulator delays acks)")
    with tempfile.TemporaryDirectory(prefix="bench_loop_") as tmp:
        result = asyncio.run(bench(args, Path(tmp)))
    physics = 0.0
    if args.vehicle == "simulated":
        physics = physics_cpu_percent(min(10.0, args.seconds), args.physics_hz)
    result["simulated_physics_cpu_percent"] = round(physics, 2)
    result["cpu_percent_without_physics"] = round(result["cpu_percent_one_core"] - physics, 2)
    pe, cp = result["period_error_ms"], result["compute_ms"]
    print(f"loop: {result['ticks']} ticks in {result['seconds']} s "
          f"({result['tick_rate_hz']} Hz), vehicle {args.vehicle}, output "
          f"{result['output_mode']}, law {args.law}, 2 peers at 20 Hz")
    print(f"period error ms: p50 {pe['p50']}  p99 {pe['p99']}  max {pe['max']}   (target p99 ≤ 2)")
    if args.vehicle == "mavlink":
        print(f"ack delay {args.ack_delay:g} s, {result['hold_resume_cycles']} hold/resume "
              f"cycles, ticks missed {result['ticks_missed']}")
    print(f"compute ms/tick: p50 {cp['p50']}  p99 {cp['p99']}  max {cp['max']}")
    if args.flood_rate:
        fl = result["flood"]
        print(f"flood: {fl['sent']} states of {fl['bytes']} B at {fl['rate_hz']:g}/s sent; "
              f"service counted state_oversized={fl['state_oversized']} "
              f"(received {fl['state_received']}, invalid {fl['state_invalid']})")
    if args.vehicle == "simulated":
        print(f"CPU % of one core: {result['cpu_percent_one_core']} (of which simulated physics "
              f"at {args.physics_hz:g} Hz ≈ {result['simulated_physics_cpu_percent']}; service ≈ "
              f"{result['cpu_percent_without_physics']})   (target ≤ 3)")
    else:
        print(f"CPU % of one core: {result['cpu_percent_one_core']} (service with MAVSDK)   "
              "(target ≤ 3)")
    th = result["threads"]
    print("threads, CPU % of one core (wake-ups/s): event loop "
          f"{th['event_loop']['cpu_percent']} ({th['event_loop']['wakeups_s']:g}), Zenoh "
          f"{th['zenoh']['cpu_percent']} ({th['zenoh']['wakeups_s']:g}), MAVSDK "
          f"{th['mavsdk']['cpu_percent']} ({th['mavsdk']['wakeups_s']:g}), others "
          f"{th['other']['cpu_percent']} ({th['other']['wakeups_s']:g})")
    print(f"RSS MiB: {result['rss_mib']} (peak {result['rss_peak_mib']})   (target ≤ 150)")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

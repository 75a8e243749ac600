"""Issue 12 §1's acceptance on real ArduCopter SITL: run the matrix, then tabulate it.

    # every scenario x output mode x run, one after the other (SITL instances N, N+1, ...)
    python benchmarks/sitl_acceptance.py run --autopilot .../build/sitl/bin/arducopter \
        --preload .../loopback_only.so --instance 0 --out-root /tmp/acc --runs 3 \
        configs/fleet/crossing-2.yaml configs/fleet/head-on-2.yaml
    # the Markdown table of every run under OUT_ROOT (docs/demo.md "Acceptance on SITL")
    python benchmarks/sitl_acceptance.py table /tmp/acc

Each run is ``mapof-service demo --autopilot … --scenario S --output-mode M --out
OUT_ROOT/<scenario>-<mode>-<run>`` at normal priority (the demo and SITL have real-time
deadlines: a run started under ``nice`` is refused unless it may lower the niceness, i.e. as
root), in a session of its own whose scheduling autogroup gets niceness ``--autogroup-nice``
(-10, as root; the demo puts SITL under SCHED_RR itself), the run's services under SCHED_RR 1
too (as root, unless ``--no-realtime-services``: on a shared machine they miss their 0.25 s
telemetry deadline otherwise; docs/demo.md), with ``meta.json`` (command,
UTC start, load average before and after, exit code) and,
as root, ``capture.jsonl`` from ``sitl_link_capture.py`` (MAVLink positions with kernel
timestamps, SITL's real-time slip, run-queue waits) beside the demo's own output.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import sitl_link_report  # noqa: E402 (a sibling script)

_ROW = re.compile(
    r"^(?P<uav>\S+)\s+(?P<arrived>yes|NO)\s+(?P<path>[\d.]+)\s+(?P<sep>[\d.]+|-)\s+"
    r"(?P<clear>[\d.]+|-)\s+(?P<switches>\d+)\s+(?P<vmax>[\d.]+)\s+(?P<time>[\d.]+|-)\s+"
    r"(?P<outcome>.*)$"
)


def _normal_priority() -> None:
    """In the child: back to niceness 0 if started under ``nice`` (only root may)."""
    current = os.nice(0)
    if current > 0:
        with contextlib.suppress(PermissionError):
            os.nice(-current)


def _raise_autogroup(pid: int, nice: int) -> str:
    """Give the run's session (its scheduling autogroup) niceness ``nice``; what it now has.

    With autogroup scheduling every session weighs the same, whatever ``nice`` its processes
    have, so other sessions' ``nice``d benchmarks still take a whole group's share from SITL
    and the services (docs/demo.md, "Acceptance on SITL"). A negative value needs root.
    """
    path = Path(f"/proc/{pid}/autogroup")
    with contextlib.suppress(OSError):
        path.write_text(str(nice))
    try:
        return path.read_text().strip()
    except OSError:
        return "unknown"


def realtime_services(session: int) -> int:
    """Put every thread of the session's ``mapof_service run`` processes under SCHED_RR 1.

    Returns how many threads changed. Threads a service starts later inherit the policy of the
    thread that starts them; call this again to catch the ones started before.
    """
    changed = 0
    param = os.sched_param(1)
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if os.getsid(int(entry.name)) != session:
                continue
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            if b"mapof_service" not in b" ".join(argv) or b"run" not in argv:
                continue
            tasks = list((entry / "task").iterdir())
        except OSError:
            continue
        for task in tasks:
            with contextlib.suppress(OSError):
                if os.sched_getscheduler(int(task.name)) != os.SCHED_RR:
                    os.sched_setscheduler(int(task.name), os.SCHED_RR, param)
                    changed += 1
    return changed


def run_one(args: argparse.Namespace, scenario: Path, mode: str, run: int) -> Path:
    """One demo run; returns its output folder."""
    out = args.out_root / f"{scenario.stem}-{mode}-{run}"
    if out.exists():
        raise SystemExit(f"{out} exists: pick another --first-run or --out-root")
    out.mkdir(parents=True)
    command = [
        str(Path(sys.executable).with_name("mapof-service")),
        "demo",
        "--scenario",
        str(scenario),
        "--output-mode",
        mode,
        "--autopilot",
        str(args.autopilot),
        "--autopilot-instance",
        str(args.instance),
        "--out",
        str(out),
    ]
    if args.preload is not None:
        command += ["--autopilot-preload", str(args.preload)]
    meta: dict[str, Any] = {
        "scenario": scenario.stem,
        "mode": mode,
        "run": run,
        "command": command,
        "start_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "loadavg_before": os.getloadavg(),
    }
    capture = None
    if os.geteuid() == 0:
        capture = subprocess.Popen(
            [
                sys.executable,
                str(HERE / "sitl_link_capture.py"),
                "--out",
                str(out / "capture.jsonl"),
                "--seconds",
                str(args.timeout_s + 10),
            ]
        )
    started = time.monotonic()
    with (out / "demo.out").open("wb") as sink:
        demo = subprocess.Popen(
            command,
            stdout=sink,
            stderr=subprocess.STDOUT,
            preexec_fn=_normal_priority,  # noqa: PLW1509 (this runner starts no threads)
            start_new_session=True,
        )
        meta["autogroup"] = _raise_autogroup(demo.pid, args.autogroup_nice)
        deadline = time.monotonic() + args.timeout_s
        threads = 0
        while demo.poll() is None and time.monotonic() < deadline:
            if args.realtime_services and os.geteuid() == 0:
                threads += realtime_services(demo.pid)
            time.sleep(0.5)
        if demo.poll() is None:
            demo.terminate()
            demo.wait(30)
        rc = demo.returncode if demo.returncode is not None else -1
        meta["service_threads_made_realtime"] = threads
    meta["wall_s"] = round(time.monotonic() - started, 1)
    if capture is not None:
        capture.terminate()
        capture.wait(10)
    meta["loadavg_after"] = os.getloadavg()
    meta["rc"] = rc
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    print(f"{out.name}: rc {rc}, {meta['wall_s']} s, load {meta['loadavg_before'][0]:.2f}")
    return out


def parse_run(out: Path) -> dict[str, Any]:
    """The figures of one run folder (demo.out's summary, meta.json, capture.jsonl)."""
    text = (out / "demo.out").read_text(errors="replace")
    drones = []
    for line in text.splitlines():
        match = _ROW.match(line)
        if match and match["uav"] != "drone":
            drones.append(match.groupdict())
    meta = json.loads((out / "meta.json").read_text()) if (out / "meta.json").exists() else {}
    demo_time = re.search(r"^demo time (\d+) s", text, re.M)
    loads: list[float] = []
    if (out / "capture.jsonl").exists():
        for line in (out / "capture.jsonl").read_text().splitlines():
            record = json.loads(line)
            if record["type"] == "load":
                loads.append(record["loadavg"][0])
    seps = [float(d["sep"]) for d in drones if d["sep"] != "-"]
    clears = [float(d["clear"]) for d in drones if d["clear"] != "-"]
    times = [float(d["time"]) for d in drones if d["time"] != "-"]
    name = out.name.rsplit("-", 2)
    slip = flight_gap = None
    causes: list[str] = []
    if (out / "capture.jsonl").exists():
        link = sitl_link_report.report(out, 0.25, verbose=False)
        causes = sorted({e["cause"] for d in link.values() for e in d["recorded_link_losses"]})
        slips = [d["sitl_total_slip_s"] for d in link.values()]
        gaps = [d["flight_max_gap_s"] for d in link.values() if d["flight_max_gap_s"] is not None]
        slip = max(slips) if slips else None
        flight_gap = max(gaps) if gaps else None
    missed = 0
    for log in (out / "run").glob("*.service.log"):
        found = re.findall(r"event=loop_stats .*? missed=(\d+)", log.read_text(errors="replace"))
        missed += int(found[-1]) if found else 0
    lateness = []
    for log in (out / "logs").glob("*.jsonl"):
        for line in log.read_text().splitlines():
            if '"tick"' in line:
                lateness.append(json.loads(line).get("period_error_ms") or 0.0)
    link_losses = 0
    for log in (out / "logs").glob("*.jsonl"):
        for line in log.read_text().splitlines():
            if '"transition"' in line and ("link lost" in line or "setpoint expired" in line):
                link_losses += 1
    return {
        "scenario": meta.get("scenario", name[0]),
        "mode": meta.get("mode", name[1]),
        "run": meta.get("run", name[2]),
        "start_utc": meta.get("start_utc", ""),
        "arrived": sum(d["arrived"] == "yes" for d in drones),
        "drones": len(drones),
        "min_sep_m": min(seps) if seps else None,
        "min_clear_m": min(clears) if clears else None,
        "flight_s": max(times) if times else None,
        "demo_s": int(demo_time.group(1)) if demo_time else None,
        "load_start": meta.get("loadavg_before", [loads[0] if loads else None])[0],
        "load_max": max(loads) if loads else None,
        "link_losses_in_flight": link_losses,
        "loss_causes": causes,
        "sitl_slip_s": slip,
        "flight_max_position_gap_s": flight_gap,
        "max_tick_lateness_ms": max(lateness) if lateness else None,
        "missed_ticks": missed,
        "outcomes": sorted({d["outcome"] for d in drones if d["arrived"] != "yes"}),
    }


def _f(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def table(out_root: Path) -> str:
    """Markdown table of every run folder under ``out_root`` (sorted by start time)."""
    rows = [parse_run(d) for d in sorted(out_root.iterdir()) if (d / "meta.json").exists()]
    rows.sort(key=lambda r: r["start_utc"])
    lines = [
        "| scenario | mode | run | start (UTC) | arrived | min separation (m) | "
        "min clearance (m) | flight (s) | demo (s) | load avg 1 min (start / max) | "
        "longest position gap in flight (s) | SITL real-time slip (s) | "
        "longest tick delay (ms) | missed ticks | link lost / setpoint expired in flight |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['mode']} | {r['run']} | {r['start_utc'][11:]} | "
            f"{r['arrived']}/{r['drones']} | {_f(r['min_sep_m'])} | {_f(r['min_clear_m'])} | "
            f"{_f(r['flight_s'], 1)} | {r['demo_s'] if r['demo_s'] is not None else '-'} | "
            f"{_f(r['load_start'])} / {_f(r['load_max'])} | "
            f"{_f(r['flight_max_position_gap_s'], 3)} | {_f(r['sitl_slip_s'], 3)} | "
            f"{_f(r['max_tick_lateness_ms'], 0)} | {r['missed_ticks']} | "
            f"{r['link_losses_in_flight']}"
            f"{' (' + ', '.join(r['loss_causes']) + ')' if r['loss_causes'] else ''} |"
        )
    flown = [r for r in rows if r["drones"]]
    seps = [r["min_sep_m"] for r in flown if r["min_sep_m"] is not None]
    clears = [r["min_clear_m"] for r in flown if r["min_clear_m"] is not None]
    arrived = sum(r["arrived"] == r["drones"] for r in flown)
    lines.append("")
    lines.append(
        f"{len(flown)} runs, every drone arrived in {arrived}; min separation "
        f"{_f(min(seps) if seps else None)} m, min obstacle clearance "
        f"{_f(min(clears) if clears else None)} m"
    )
    return "\n".join(lines)


def main() -> None:
    """Command line: ``run`` the matrix or print its ``table``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run scenarios x modes x runs")
    run.add_argument("scenarios", nargs="+", type=Path)
    run.add_argument("--autopilot", type=Path, required=True)
    run.add_argument("--preload", type=Path, default=None)
    run.add_argument("--instance", type=int, default=0)
    run.add_argument("--out-root", type=Path, required=True)
    run.add_argument("--modes", default="velocity,position,goto")
    run.add_argument("--runs", type=int, default=3)
    run.add_argument("--first-run", type=int, default=1)
    run.add_argument("--timeout-s", type=float, default=420.0)
    run.add_argument(
        "--no-realtime-services",
        dest="realtime_services",
        action="store_false",
        help="leave the services at normal priority (default as root: SCHED_RR 1, as SITL)",
    )
    run.add_argument(
        "--autogroup-nice",
        type=int,
        default=-10,
        help="niceness of each run's own session (scheduling autogroup); < 0 needs root",
    )
    keep = sub.add_parser("keep-realtime", help="SCHED_RR 1 for a session's services, 1 Hz")
    keep.add_argument("session", type=int)
    keep.add_argument("--seconds", type=float, default=3600.0)
    tab = sub.add_parser("table", help="Markdown table of the runs under OUT_ROOT")
    tab.add_argument("out_root", type=Path)
    args = parser.parse_args()
    if args.command == "table":
        print(table(args.out_root))
        return
    if args.command == "keep-realtime":
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            realtime_services(args.session)
            time.sleep(1.0)
        return
    if os.nice(0) > 0 and os.geteuid() != 0:
        raise SystemExit("started under nice: SITL would miss its real-time deadlines")
    for number in range(args.first_run, args.first_run + args.runs):
        for mode in args.modes.split(","):
            for scenario in args.scenarios:
                run_one(args, scenario, mode, number)


if __name__ == "__main__":
    main()

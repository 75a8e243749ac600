"""Explain FCU-link gaps of one SITL demo run from its link capture (sitl_link_capture.py).

    python benchmarks/sitl_link_report.py OUT_DIR [--gap-s 0.15]

OUT_DIR is a ``mapof-service demo --autopilot … --out OUT_DIR`` folder with ``capture.jsonl``
beside it. For every drone (its MAVLink port from ``run/configs/<uav>.yaml``) it lists each gap
between two GLOBAL_POSITION_INTs as the kernel received them that is longer than ``--gap-s``,
with SITL's own clock over the same gap (``time_boot_ms``) and the real-time slip (wall gap -
FCU gap: > 0 means SITL was not running), the run-queue wait of that SITL process and of the
drone's service around it, and the load; then SITL's total real-time slip over the run, and
the link losses the services' flight recorders show with the capture's view of each.
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
from pathlib import Path
from typing import Any


def _load(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def drone_ports(out_dir: Path) -> dict[str, int]:
    """uav_id -> the UDP port its service listens on for SITL's MAVLink."""
    ports = {}
    for config in sorted((out_dir / "run" / "configs").glob("*.yaml")):
        match = re.search(r"udpin://127\.0\.0\.1:(\d+)", config.read_text())
        if match:
            ports[config.stem] = int(match.group(1))
    return ports


def drone_instances(out_dir: Path) -> dict[str, str]:
    """uav_id -> its SITL instance number (``-I N`` in ``run/<uav>.sitl.log``)."""
    instances = {}
    for log in sorted((out_dir / "run").glob("*.sitl.log")):
        match = re.search(r" -I (\d+) ", log.read_text(errors="replace")[:4000])
        if match:
            instances[log.name.split(".")[0]] = match.group(1)
    return instances


def _window(loads: list[dict[str, Any]], start_s: float, end_s: float) -> list[dict[str, Any]]:
    return [s for s in loads if start_s - 0.5 <= s["mono_s"] <= end_s + 0.5]


def _wait(samples: list[dict[str, Any]], name: str) -> float:
    """Run-queue wait of the process called ``name`` summed over ``samples``, ms."""
    return sum(s["procs"][name]["wait_ms"] for s in samples if name in s["procs"])


def _flight_window(out_dir: Path, uav: str) -> tuple[float, float] | None:
    """Monotonic (take-off, last record) of ``uav``'s flight-recorder files."""
    times = []
    start = None
    for log in sorted((out_dir / "logs").glob(f"{uav}-*.jsonl")):
        for r in _load(log):
            times.append(r["t_s"])
            if start is None and r.get("type") == "transition" and r.get("to") == "takeoff":
                start = r["t_s"]
    return (start, max(times)) if start is not None and times else None


def sitl_realtime(out_dir: Path, uav: str) -> bool | None:
    """Whether ``uav``'s SITL ran under SCHED_RR: its log's scheduling line, else meta.json."""
    log = out_dir / "run" / f"{uav}.sitl.log"
    if log.exists():
        match = re.search(r"^--- scheduling: (.*)$", log.read_text(errors="replace"), re.M)
        if match:
            return match.group(1).startswith("SCHED_RR")
    meta = out_dir / "meta.json"
    if meta.exists():
        value = json.loads(meta.read_text()).get("sitl_realtime")
        return None if value is None else bool(value)
    return None


def stall_evidence(
    loads: list[dict[str, Any]],
    at_mono_s: float,
    instance: str | None,
    realtime_hint: bool | None = None,
) -> dict[str, Any]:
    """What the machine did in the second before ``at_mono_s``: who waited, stolen time.

    ``cause``: "service" when this drone's SITL did not wait (> 100 ms) for the CPU (the
    service's own process was late); else "machine" when SITL runs under SCHED_RR (only the
    kernel or the hypervisor can hold it), "sitl" when it runs at normal priority (starved).
    """
    window = [s for s in loads if at_mono_s - 1.0 <= s["mono_s"] <= at_mono_s + 0.5]
    sitl = f"sitl-I{instance}"
    sitl_wait = _wait(window, sitl)
    services = sum(
        p["wait_ms"] for s in window for n, p in s["procs"].items() if n.startswith("service:")
    )
    steal = None
    if len(window) >= 2 and "cpu_ticks" in window[0] and "cpu_ticks" in window[-1]:
        steal = (window[-1]["cpu_ticks"]["steal"] - window[0]["cpu_ticks"]["steal"]) * 10
    policies = {s["procs"].get(sitl, {}).get("policy") for s in window} - {None}
    realtime = 2 in policies if policies else realtime_hint
    return {
        "sitl_wait_ms": round(sitl_wait),
        "services_wait_ms": round(services),
        "steal_ms": steal,
        "sitl_realtime": realtime,
    }


def loss_cause(
    positions_mono_s: list[float], boot_s: list[float], at_mono_s: float, limit_s: float
) -> dict[str, Any]:
    """Who went quiet before a loss declared at ``at_mono_s``, from the kernel's view.

    The longest gap between two positions SITL sent in the ``limit_s + 0.35`` s before: shorter
    than ``limit_s`` means SITL delivered and the **service** was late (its process or MAVSDK's
    thread did not run); otherwise **SITL** went quiet -- "stalled" if its own clock also fell
    behind over the gap (it was not running), "silent" if its clock ran on.
    """
    start = at_mono_s - limit_s - 0.35
    points = [(t, b) for t, b in zip(positions_mono_s, boot_s, strict=True) if start <= t]
    points = [(t, b) for t, b in points if t <= at_mono_s + 0.05]
    longest, slip = 0.0, 0.0
    for (t0, b0), (t1, b1) in itertools.pairwise(points):
        if t1 - t0 > longest:
            longest, slip = t1 - t0, (t1 - t0) - (b1 - b0)
    stalled = "SITL stalled" if slip > 0.1 else "SITL silent"
    cause = "service late" if longest < limit_s else stalled
    return {"kernel_longest_gap_s": round(longest, 3), "cause": cause}


def report(
    out_dir: Path, gap_s: float, *, verbose: bool = True, limit_s: float = 0.25
) -> dict[str, Any]:
    """The per-drone gap analysis (printed unless ``verbose`` is False)."""
    capture = _load(out_dir / "capture.jsonl")
    clock = capture[0]
    real_minus_mono = clock["real_s"] - clock["mono_s"]
    loads = [r for r in capture if r["type"] == "load"]
    ports = drone_ports(out_dir)
    instances = drone_instances(out_dir)
    result: dict[str, Any] = {}
    for uav, port in ports.items():
        pos = [r for r in capture if r["type"] == "pos" and r["dst"] == port]
        if len(pos) < 2:
            print(f"{uav}: no positions captured on port {port}")
            continue
        gaps = []
        for a, b in itertools.pairwise(pos):
            wall = b["kernel_s"] - a["kernel_s"]
            if wall <= gap_s:
                continue
            fcu = (b["boot_ms"] - a["boot_ms"]) / 1000.0
            start, end = a["kernel_s"] - real_minus_mono, b["kernel_s"] - real_minus_mono
            window = _window(loads, start, end)
            gaps.append(
                {
                    "at_mono_s": round(start, 3),
                    "wall_gap_s": round(wall, 3),
                    "fcu_gap_s": round(fcu, 3),
                    "slip_s": round(wall - fcu, 3),
                    "sitl_wait_ms": round(_wait(window, f"sitl-I{instances.get(uav)}"), 1),
                    "service_wait_ms": round(
                        _wait(window, f"service:{out_dir / 'run' / 'configs' / uav}.yaml"), 1
                    ),
                    "loadavg1": window[0]["loadavg"][0] if window else None,
                    "cpu_some_avg10": window[0]["cpu_some_avg10"] if window else None,
                }
            )
        first, last = pos[0], pos[-1]
        total_slip = (last["kernel_s"] - first["kernel_s"]) - (
            last["boot_ms"] - first["boot_ms"]
        ) / 1000.0
        rate = (len(pos) - 1) / (last["kernel_s"] - first["kernel_s"])
        losses = []
        for log in sorted((out_dir / "logs").glob(f"{uav}-*.jsonl")):
            for r in _load(log):
                reason = str(r.get("reason"))
                if r.get("type") != "transition" or not (
                    "link lost" in reason or "setpoint expired" in reason
                ):
                    continue
                t = r["t_s"]
                seen = [p for p in pos if p["kernel_s"] - real_minus_mono <= t]
                age = t - (seen[-1]["kernel_s"] - real_minus_mono) if seen else None
                losses.append(
                    {
                        "at_mono_s": round(t, 3),
                        "reason": reason[:40],
                        "kernel_position_age_s": None if age is None else round(age, 3),
                        **stall_evidence(loads, t, instances.get(uav), sitl_realtime(out_dir, uav)),
                        **loss_cause(
                            [p["kernel_s"] - real_minus_mono for p in pos],
                            [p["boot_ms"] / 1000.0 for p in pos],
                            t,
                            limit_s,
                        ),
                    }
                )
        window = _flight_window(out_dir, uav)
        flight_gap = None
        if window is not None:
            flown = [p["kernel_s"] - real_minus_mono for p in pos]
            flown = [t for t in flown if window[0] <= t <= window[1]]
            flight_gap = max((b - a for a, b in itertools.pairwise(flown)), default=None)
        result[uav] = {
            "port": port,
            "flight_max_gap_s": None if flight_gap is None else round(flight_gap, 3),
            "positions": len(pos),
            "rate_hz": round(rate, 2),
            "sitl_total_slip_s": round(total_slip, 3),
            "gaps": gaps,
            "recorded_link_losses": losses,
        }
        if not verbose:
            continue
        print(
            f"{uav} (port {port}, SITL -I {instances.get(uav)}): {len(pos)} positions at "
            f"{rate:.2f} Hz, "
            f"SITL real-time slip over the run {total_slip:+.3f} s, "
            f"{len(gaps)} gaps > {gap_s:g} s; longest in flight {flight_gap} s"
        )
        for g in gaps:
            print(
                "   at {at_mono_s:.3f}: wall {wall_gap_s:.3f} s, SITL clock {fcu_gap_s:.3f} s, "
                "slip {slip_s:+.3f} s; run-queue wait SITL {sitl_wait_ms} ms, service "
                "{service_wait_ms} ms; load {loadavg1}, cpu pressure {cpu_some_avg10} %".format(**g)
            )
        for loss in losses:
            print(
                f"   recorder at {loss['at_mono_s']}: {loss['reason']}; the kernel had a "
                f"position {loss['kernel_position_age_s']} s before (longest kernel gap before: "
                f"{loss['kernel_longest_gap_s']} s): {loss['cause']}; summed run-queue waits in "
                f"the second before: SITL {loss['sitl_wait_ms']} ms, every service "
                f"{loss['services_wait_ms']} ms; stolen {loss['steal_ms']} ms"
            )
    return result


def main() -> None:
    """Command line: OUT_DIR [--gap-s S] [--json FILE]."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--gap-s", type=float, default=0.15)
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = parser.parse_args()
    result = report(args.out_dir, args.gap_s)
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

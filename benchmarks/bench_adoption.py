"""How long a restarted service takes to adopt an airborne copter (issue 12: ≤ 2 s, healthy link).

One drone of the demo stack (``DemoFleet``: the MAVLink simulator, or real ArduCopter SITL with
``--autopilot PATH``; a real ``mapof-service run`` process; a signing GCS) takes off and flies;
its service is SIGKILLed while avoiding and started again. Measured per run, from the restart
(process spawn) on:

- ``adopted_s``: until the GCS sees the drone in ``holding`` (the hold command done);
- the service's own phases from its timestamped log (``--log-time``, ms resolution): process
  start to first log line (interpreter + imports), FCU connected, ready, autopilot configured,
  transition to ``holding``;
- ``kill_speed_m_s`` and ``travel_after_kill_m``: the ground speed of the last tick the killed
  service recorded, and the horizontal distance from there to the first tick of the adopted leg
  (with ``--dead-s`` long enough for the copter to stop on its own first, this is how far it
  went after the kill: velocity mode until ``GUID_TIMEOUT`` plus braking, position mode to its
  last target).

Usage: ``python benchmarks/bench_adoption.py [--runs 3] [--output-mode velocity|position|goto]
[--dead-s 1] [--autopilot PATH --instance 4]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import re
import statistics
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from mapof_service.demo.fleet import DemoFleet, FleetOptions  # noqa: E402
from mapof_service.demo.scenario import FleetScenario, default_scenario  # noqa: E402
from mapof_service.demo.sitl import SitlOptions  # noqa: E402
from mapof_service.demo.summary import flight_log_files  # noqa: E402
from mapof_service.mission.recorder import read_records  # noqa: E402
from peers.wire import CommandVerb, MissionState  # noqa: E402

S = MissionState
#: Log lines that mark the phases of a start-up (first match after the restart marker).
PHASES = {
    "connected": re.compile(r"connected to autopilot"),
    "configured": re.compile(r"event=(autopilot_configured|autopilot_configure_failed)"),
    "holding": re.compile(r"event=transition .*to_state=holding"),
}
STAMP = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) ")


def one_drone(scenario: FleetScenario) -> FleetScenario:
    data = scenario.model_dump()
    data["drones"] = data["drones"][:1]
    return FleetScenario.model_validate(data)


def phases(log_path: Path, start_number: int, spawned_wall_s: float) -> dict[str, float]:
    """Seconds from the spawn to each phase's first log line in start ``start_number``."""
    text = log_path.read_text(encoding="utf-8", errors="replace")
    marker = f"--- start {start_number} at"
    section = text[text.index(marker):] if marker in text else ""
    out: dict[str, float] = {}
    for line in section.splitlines()[1:]:
        match = STAMP.match(line)
        if match is None:
            continue
        stamp = datetime.strptime(match.group(1), "%Y-%m-%d %H:%M:%S,%f").timestamp()
        out.setdefault("first_log_line", stamp - spawned_wall_s)
        for name, pattern in PHASES.items():
            if name not in out and pattern.search(line):
                out[name] = stamp - spawned_wall_s
    return out


async def run_once(args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    autopilot = (SitlOptions(binary=args.autopilot, instance_base=args.instance,
                             preload=args.preload) if args.autopilot else None)
    options = FleetOptions(autopilot=autopilot, log_time=True, log_level="INFO",
                           output_mode=args.output_mode)
    scenario = one_drone(default_scenario())
    async with DemoFleet(scenario, folder / "run", folder / "logs", options) as fleet:
        await fleet.wait_states(S.READY, options.ready_timeout_s)
        await fleet.command(CommandVerb.START)
        await fleet.wait_states(S.AVOIDING, 60.0)
        await asyncio.sleep(args.fly_s)
        fleet.kill_service("uav1")
        await fleet.wait_service_exit("uav1", 10.0)
        await asyncio.sleep(args.dead_s)
        spawned_wall_s, spawned_s = time.time(), time.monotonic()
        await fleet.start_service("uav1")
        token_s = time.monotonic() - spawned_s
        await fleet.wait_states(S.HOLDING, 60.0)
        adopted_s = time.monotonic() - spawned_s
        handle = fleet.drones["uav1"]
        result = {"adopted_s": round(adopted_s, 3), "liveliness_token_s": round(token_s, 3),
                  **{k: round(v, 3) for k, v in phases(handle.log_path, handle.starts,
                                                       spawned_wall_s).items()}}
        await asyncio.sleep(1.0)  # a few adopted ticks in the recorder
        await fleet.command(CommandVerb.LAND)
        await fleet.wait_states(S.LANDED, 90.0)
    result.update(travel_after_kill(folder / "logs"))
    return result


def travel_after_kill(log_dir: Path) -> dict[str, float]:
    """Speed at the last tick before the kill and distance to the first adopted tick."""
    files = flight_log_files(log_dir, "uav1")
    if len(files) < 2:
        return {}
    before = [r for r in read_records(files[-2]) if r.get("type") == "tick"]
    after = [r for r in read_records(files[-1]) if r.get("type") == "tick"]
    if not before or not after:
        return {}
    last, first = before[-1], after[0]
    return {
        "kill_speed_m_s": round(math.hypot(last["vn_m_s"], last["ve_m_s"]), 3),
        "travel_after_kill_m": round(
            math.hypot(first["x_m"] - last["x_m"], first["y_m"] - last["y_m"]), 3),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--fly-s", type=float, default=3.0, help="flight before the kill, s")
    parser.add_argument("--dead-s", type=float, default=1.0, help="pause before the restart, s")
    parser.add_argument("--autopilot", type=Path, help="ArduCopter SITL binary (default: the "
                        "project's MAVLink simulator)")
    parser.add_argument("--instance", type=int, default=6, help="SITL instance number")
    parser.add_argument("--preload", type=Path, help="LD_PRELOAD for SITL (a loopback-only "
                        "bind shim: its RC-input socket binds 0.0.0.0 otherwise)")
    parser.add_argument("--output-mode", choices=["velocity", "position", "goto"],
                        default="velocity")
    args = parser.parse_args()
    results = []
    for number in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="bench_adoption_") as tmp:
            result = asyncio.run(run_once(args, Path(tmp)))
        print(f"run {number + 1}: {json.dumps(result)}", flush=True)
        results.append(result)
    adopted = [r["adopted_s"] for r in results]
    vehicle = f"SITL {args.autopilot}" if args.autopilot else "MAVLink simulator"
    print(f"adoption after a restart ({vehicle}): median {statistics.median(adopted):.2f} s, "
          f"max {max(adopted):.2f} s over {len(adopted)} runs   (target ≤ 2 s)")
    travel = [r["travel_after_kill_m"] for r in results if "travel_after_kill_m" in r]
    if travel:
        speeds = [r["kill_speed_m_s"] for r in results if "kill_speed_m_s" in r]
        print(f"travel after the kill ({args.output_mode}, at {min(speeds):.2f}-{max(speeds):.2f}"
              f" m/s, {args.dead_s:g} s dead): {min(travel):.2f}-{max(travel):.2f} m")
    for phase in ("first_log_line", "connected", "configured", "holding"):
        values = [r[phase] for r in results if phase in r]
        if values:
            print(f"  {phase:<15} median {statistics.median(values):.2f} s after the spawn")
    return 0


if __name__ == "__main__":
    sys.exit(main())

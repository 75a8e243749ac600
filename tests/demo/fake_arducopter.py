"""A stand-in for ArduCopter's SITL binary: its command line, the project's MAVLink simulator.

``python fake_arducopter.py -w --console -I N --model quad --home LAT,LON,ALT,HDG --sysid ID
--serial0 udpclient:127.0.0.1:PORT --serial1 none ...`` accepts the options the demo's launcher
passes, refuses (exit 3) any serial port that is not given or could listen (everything but
``udpclient:127.0.0.1:…``, ``none`` and the simulated GPS), then runs a ``CopterSimulator``
with that system id, sending to that port, booted at the home. Like SITL it exits when its parent
process is gone. ``$FAKE_ARDUCOPTER_RECORD`` (a folder): it writes ``sysid-<ID>.json`` there with
its arguments and working directory, for the test to check.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from mapof_service.vehicle.sim import CopterSimulator, SimulatorConfig  # noqa: E402

ALLOWED_DEVICES = {"none", "GPS1", "GPS2"}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="arducopter")
    parser.add_argument("-w", "--wipe", action="store_true")
    parser.add_argument("-C", "--console", action="store_true")
    parser.add_argument("-I", "--instance", type=int, default=0)
    parser.add_argument("--model", required=True)
    parser.add_argument("--speedup", type=float, default=1.0)
    parser.add_argument("--home", required=True)
    parser.add_argument("--sysid", type=int, required=True)
    parser.add_argument("--defaults")
    for number in range(9):
        parser.add_argument(f"--serial{number}")
    args = parser.parse_args(argv)
    serials = {n: getattr(args, f"serial{n}") for n in range(9)}
    missing = [n for n, device in serials.items() if device is None]
    if missing:
        print(f"fake arducopter: --serial{missing} not given (SITL would listen)", flush=True)
        return 3
    port = None
    for number, device in serials.items():
        if device.startswith("udpclient:127.0.0.1:"):
            port = int(device.rsplit(":", 1)[1])
        elif device not in ALLOWED_DEVICES:
            print(f"fake arducopter: --serial{number} {device} is not loopback-only", flush=True)
            return 3
    if port is None:
        print("fake arducopter: no udpclient:127.0.0.1 serial port for MAVLink", flush=True)
        return 3
    lat, lon, alt, heading = (float(v) for v in args.home.split(","))
    record = os.environ.get("FAKE_ARDUCOPTER_RECORD")
    if record:
        Path(record, f"sysid-{args.sysid}.json").write_text(
            json.dumps({"argv": argv, "cwd": os.getcwd(), "policy": os.sched_getscheduler(0)})
        )
    simulator = CopterSimulator(SimulatorConfig.model_validate({
        "system_id": args.sysid, "udp_port": port, "home_lat_deg": lat, "home_lon_deg": lon,
        "home_alt_amsl_m": alt, "start_heading_deg": heading % 360.0, "ready_after_s": 1.0,
        "seed": args.sysid,
    }))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    parent = os.getppid()
    simulator.start()
    print(f"fake arducopter sysid {args.sysid}: MAVLink to 127.0.0.1:{port}", flush=True)
    try:
        while not stop.wait(0.2):
            if os.getppid() != parent:  # SITL_State::_fdm_input_step: die with the parent
                return 1
    finally:
        simulator.stop()
    time.sleep(0.0)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

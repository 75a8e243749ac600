"""``mapof-service demo --autopilot PATH``: the SITL launcher, on a fake and (if given) real SITL.

The CI test runs the whole demo against ``fake_arducopter.py`` (SITL's command line, the project's
MAVLink simulator behind it): it pins what the launcher passes (explicit loopback-only serial
ports, home at each drone's start, system id, instance numbers, one temporary folder each) and
that the demo flies, summarises and plots as with the built-in simulator. With
``MAPOF_ARDUCOPTER=/path/to/arducopter`` the same demo runs on real ArduCopter SITL.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from mapof_service.cli import main
from mapof_service.core.frames import LocalFrame
from mapof_service.demo.fleet import FleetOptions
from mapof_service.demo.runner import format_outcome, run_demo
from mapof_service.demo.scenario import FleetScenario, default_scenario, load_fleet_scenario
from mapof_service.demo.sitl import SitlOptions, serial_arguments

pytestmark = pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning")

FAKE = Path(__file__).resolve().parent / "fake_arducopter.py"
CROSSING_2 = Path(__file__).resolve().parents[2] / "configs" / "fleet" / "crossing-2.yaml"


def _launcher_scenario() -> FleetScenario:
    """Two drones are enough to check the launcher (the 4-drone default would cost CI time)."""
    return load_fleet_scenario(CROSSING_2)
REAL_SITL_ENV = "MAPOF_ARDUCOPTER"


def _fake_binary(folder: Path) -> Path:
    binary = folder / "arducopter"
    binary.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{FAKE}" "$@"\n')
    binary.chmod(binary.stat().st_mode | stat.S_IXUSR)
    return binary


def _check_launches(record: Path, run_dir: Path, *, realtime: bool) -> None:
    """What each fake 'arducopter' was started with (its recorded argv and folder)."""
    scenario = _launcher_scenario()
    frame = LocalFrame(scenario.origin.lat_deg, scenario.origin.lon_deg,
                       scenario.origin.alt_amsl_m)
    workdirs = set()
    for index, drone in enumerate(scenario.drones):
        launched = json.loads((record / f"sysid-{index + 1}.json").read_text())
        argv = launched["argv"]
        options_given = dict(zip(argv[1::2], argv[2::2], strict=False))
        assert argv[0] == "-w" and "--console" in argv
        assert argv[argv.index("-I") + 1] == str(6 + index)
        assert argv[argv.index("--sysid") + 1] == str(index + 1)
        lat, lon, alt, heading = (float(v) for v in argv[argv.index("--home") + 1].split(","))
        east, north = frame.to_local(lat, lon)
        assert math.hypot(east - drone.start[0], north - drone.start[1]) < 0.01
        assert alt == pytest.approx(scenario.origin.alt_amsl_m) and heading == 0.0
        serials = [a for a in argv if a.startswith("--serial")]
        assert serials == [f"--serial{n}" for n in range(9)], options_given
        workdirs.add(launched["cwd"])
        # Real time when permitted (demo/sitl.py): SCHED_RR, else the demo's own policy.
        assert launched["policy"] == (os.SCHED_RR if realtime else os.sched_getscheduler(0))
        assert not Path(launched["cwd"]).exists()  # the temporary folder is gone
        assert (run_dir / f"{drone.uav_id}.sitl.log").is_file()
    assert len(workdirs) == len(scenario.drones)


def _realtime_permitted() -> bool:
    """Whether this process may give a child SCHED_RR (tried as the launcher does)."""
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(5)"])
    try:
        os.sched_setscheduler(child.pid, os.SCHED_RR, os.sched_param(1))
    except PermissionError:
        return False
    finally:
        child.kill()
        child.wait()
    return True


def test_every_sitl_serial_port_is_explicit_and_loopback_only() -> None:
    """SERIAL0 sends to 127.0.0.1:PORT, SERIAL3/4 keep the simulated GPS, all others are none."""
    argv = serial_arguments(14600)
    pairs = dict(zip(argv[::2], argv[1::2], strict=True))
    assert pairs == {
        "--serial0": "udpclient:127.0.0.1:14600", "--serial1": "none", "--serial2": "none",
        "--serial3": "GPS1", "--serial4": "GPS2", "--serial5": "none", "--serial6": "none",
        "--serial7": "none", "--serial8": "none",
    }


@pytest.mark.timeout(240)
async def test_demo_on_a_fake_arducopter_flies_summarises_and_plots(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The demo launches one 'arducopter' per drone (home, sysid, -I, serials) and flies it."""
    record = tmp_path / "record"
    record.mkdir()
    monkeypatch.setenv("FAKE_ARDUCOPTER_RECORD", str(record))
    scenario = _launcher_scenario()
    options = FleetOptions(
        autopilot=SitlOptions(binary=_fake_binary(tmp_path), instance_base=6,
                              ready_timeout_s=60.0),
    )
    output = io.StringIO()
    outcome = await run_demo(scenario, tmp_path / "demo", options=options, stream=output,
                             tty=False)
    report = format_outcome(outcome)
    assert outcome.exit_code == 0, f"{report}\n{output.getvalue()[-3000:]}"
    assert "ArduCopter SITL instances" in output.getvalue()
    assert outcome.plot_path is not None and outcome.plot_path.stat().st_size > 10_000
    assert all(d.arrived for d in outcome.summary.drones)
    _check_launches(record, outcome.run_dir, realtime=_realtime_permitted())


def test_demo_refuses_a_missing_autopilot_binary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`demo --autopilot MISSING` exits 2 naming the path, before anything starts."""
    missing = tmp_path / "no-such-arducopter"
    assert main(["demo", "--autopilot", str(missing), "--out", str(tmp_path / "o")]) == 2
    assert "no-such-arducopter" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.timeout(600)
async def test_demo_on_real_arducopter_sitl(tmp_path: Path) -> None:
    """With MAPOF_ARDUCOPTER set: the default demo on real ArduCopter SITL exits 0."""
    binary = os.environ.get(REAL_SITL_ENV)
    if not binary:
        pytest.skip(f"no ArduCopter SITL binary given: set {REAL_SITL_ENV}=/path/to/arducopter "
                    "(build it as docs/demo.md says) to run the demo on real SITL")
    options = FleetOptions(autopilot=SitlOptions(binary=Path(binary), instance_base=6))
    output = io.StringIO()
    outcome = await run_demo(default_scenario(), tmp_path / "demo", options=options,
                             stream=output, tty=False)
    assert outcome.exit_code == 0, f"{format_outcome(outcome)}\n{output.getvalue()[-3000:]}"

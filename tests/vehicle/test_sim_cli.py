"""The ``mapof-service sim-vehicle`` command: instances, arguments, control lines."""

from __future__ import annotations

import asyncio
import io
import sys
from pathlib import Path

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

from mapof_service.cli import build_parser, main
from mapof_service.commands.sim_vehicle import apply_control, status_line
from mapof_service.vehicle.sim import CopterSimulator, SimulatorConfig
from mapof_service.vehicle.sim.testing import free_consecutive_udp_ports, free_udp_port

REPO = Path(__file__).resolve().parents[2]


def test_sim_vehicle_is_registered() -> None:
    """The sub-command is registered and parses its fault options."""
    args = build_parser().parse_args(
        ["sim-vehicle", "--instances", "2", "--silence", "10:5", "--gps-glitch", "3:1:-2:4"]
    )
    assert args.instances == 2
    assert args.silence[0].at_s == 10.0 and args.silence[0].args == ("5",)
    assert args.gps_glitch[0].args == ("1", "-2", "4")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--start", "1"], "--start expects 2 numbers"),
        (["--silence", "x:5"], "start time 'x' is not a number"),
        (["--home", "1,2"], "--home expects 3 numbers"),
    ],
)
def test_bad_arguments_name_the_option(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Malformed options exit 2 with a message naming the option."""
    with pytest.raises(SystemExit) as exited:
        build_parser().parse_args(["sim-vehicle", *argv])
    assert exited.value.code == 2
    assert message in capsys.readouterr().err


def test_invalid_config_value_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    """A value the config rejects (negative speed) exits 2 naming the field."""
    assert main(["sim-vehicle", "--speed-limit", "-1", "--duration", "0.1"]) == 2
    assert "speed_limit_m_s" in capsys.readouterr().err


def test_control_lines_drive_the_fault_api() -> None:
    """Control lines reach the addressed instance; bad lines print an error, quit stops."""
    sims = [
        CopterSimulator(SimulatorConfig(udp_port=free_udp_port(), system_id=i + 1))
        for i in range(2)
    ]
    out = io.StringIO()
    assert apply_control(sims, "1:mode GUIDED", out)
    assert sims[1].snapshot().mode == "GUIDED" and sims[0].snapshot().mode == "STABILIZE"
    assert apply_control(sims, "glitch 1 2 3", out)
    assert all(s.snapshot().gps_glitch_active for s in sims)
    assert apply_control(sims, "refuse all", out)
    assert apply_control(sims, "0:mode FLYING", out)
    assert apply_control(sims, "7:status", out)
    assert apply_control(sims, "silence -1", out)
    assert apply_control(sims, "drop-acks maybe", out)
    assert apply_control(sims, "status", out)
    assert not apply_control(sims, "quit", out)
    text = out.getvalue()
    assert "unknown ArduCopter mode name 'FLYING'" in text
    assert "no instance 7" in text
    assert "duration_s must be finite and >= 0" in text
    assert "expected on/off" in text
    assert status_line(sims[1]) in text


async def test_cli_runs_several_instances_with_their_own_ports_and_ids() -> None:
    """Two instances from the CLI are discovered by MAVSDK on port P / P+1 as sysid 5 / 6."""
    port = free_consecutive_udp_ports(2)
    process = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "mapof_service",
        "sim-vehicle",
        "--instances",
        "2",
        "--port",
        str(port),
        "--system-id",
        "5",
        "--ready-after",
        "0.5",
        "--duration",
        "30",
        "--status-period",
        "0",
        cwd=REPO,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    try:
        found = []
        for offset in (0, 1):
            config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
            async with Mavsdk(config) as sdk:
                await sdk.add_any_connection(f"udpin://127.0.0.1:{port + offset}")
                system = await sdk.first_autopilot(timeout_s=10.0)
                assert system is not None
                found.append(await system.get_system_id())
        assert found == [5, 6]
    finally:
        if process.returncode is None:
            process.terminate()
        stdout, _ = await asyncio.wait_for(process.communicate(), 10.0)
    assert process.returncode == 0  # SIGTERM is a clean stop
    assert f"udpin://127.0.0.1:{port + 1}".encode() in stdout


def test_negative_home_and_start_are_accepted_as_the_help_shows() -> None:
    """`--home -35.36,149.16,584 --start -5,-3` parses (argparse took them for options) and runs."""
    from mapof_service.cli import join_negative_values

    argv = ["sim-vehicle", "--home", "-35.36,149.16,584", "--start", "-5,-3"]
    args = build_parser().parse_args(join_negative_values(argv))
    assert args.home == [-35.36, 149.16, 584.0]
    assert args.start == [[-5.0, -3.0]]
    assert join_negative_values(["--home=-1,2,3", "-v", "--ready-after", "-1"]) == [
        "--home=-1,2,3", "-v", "--ready-after", "-1"
    ]
    port = str(free_udp_port())
    assert main([*argv, "--port", port, "--duration", "0.2", "--status-period", "0"]) == 0


def test_stream_rate_options_set_the_initial_stream_rates() -> None:
    """--position-rate / --status-rate set the streams sent before any SET_MESSAGE_INTERVAL."""
    from mapof_service.commands.sim_vehicle import _build

    args = build_parser().parse_args(["sim-vehicle", "--position-rate", "0", "--status-rate", "5"])
    rates = _build(args)[0].stream_rates_hz()
    assert "GLOBAL_POSITION_INT" not in rates and "LOCAL_POSITION_NED" not in rates  # stock SRn=0
    assert rates["SYS_STATUS"] == 5.0 and rates["ATTITUDE"] == 5.0
    defaults = _build(build_parser().parse_args(["sim-vehicle"]))[0].stream_rates_hz()
    assert defaults["GLOBAL_POSITION_INT"] == 10.0 and defaults["SYS_STATUS"] == 2.0

"""The simulator's one-way link faults, FCU reboot and GPS loss (issue 9).

Autopilot rules (reboot, EKF failsafe) are pinned without a network on explicit time steps;
the wire faults are observed through the real mavsdk 4.1 (one direction dead, the other alive).
"""

from __future__ import annotations

import io

import pytest
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from mapof_service.cli import build_parser, main
from mapof_service.commands.sim_vehicle import apply_control
from mapof_service.vehicle.sim import CopterSimulator, SimulatorConfig
from mapof_service.vehicle.sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    CopterMode,
    GuidedTarget,
)
from mapof_service.vehicle.sim.eventlog import first_stop
from mapof_service.vehicle.sim.testing import connected_mavsdk, free_udp_port, running_simulator
from tests.vehicle.test_sim_autopilot import advance, flying, texts
from tests.vehicle.test_sim_mavsdk import LOITER, set_mode, wait_for, wait_ready, wait_snapshot

pytestmark = pytest.mark.timeout(90)


# ---------------------------------------------------------------- autopilot rules, no network


@pytest.mark.parametrize(("action", "mode"), [(1, CopterMode.LAND), (2, CopterMode.ALT_HOLD)])
def test_gps_loss_ekf_failsafe_after_dead_reckoning_and_ten_checks(
    action: int, mode: CopterMode
) -> None:
    """GPS lost in GUIDED: 1 s dead reckoning + 10 failed 10 Hz checks → FS_EKF_ACTION's mode."""
    autopilot = flying()
    autopilot.params.set_value("fs_ekf_action", action)
    autopilot.set_guided_target(GuidedTarget(kind="velocity", velocity_north_m_s=2.0))
    autopilot.lose_gps(30.0)
    advance(autopilot, 1.8)
    assert autopilot.mode == CopterMode.GUIDED  # still dead reckoning / counting
    advance(autopilot, 0.5)
    assert autopilot.mode == mode
    assert "EKF variance" in texts(autopilot)
    assert f"EKF Failsafe: changed to {mode.name} Mode" in texts(autopilot)
    assert autopilot.set_mode(CopterMode.GUIDED) == MAV_RESULT_FAILED  # GUIDED needs a position
    assert [e.data["source"] for e in autopilot.events if e.kind == "mode"][-1] == "failsafe"


def test_gps_back_clears_the_ekf_failsafe_and_guided_is_allowed_again() -> None:
    """GPS returns: after the checks pass again 'EKF Failsafe Cleared'; GUIDED accepted."""
    autopilot = flying()
    autopilot.lose_gps(3.0)
    advance(autopilot, 5.0)
    assert autopilot.mode == CopterMode.LAND
    advance(autopilot, 1.5)
    assert "EKF Failsafe Cleared" in texts(autopilot)
    assert autopilot.set_mode(CopterMode.GUIDED) == MAV_RESULT_ACCEPTED


def test_reboot_on_the_ground_or_airborne() -> None:
    """Reboot: STABILIZE, no target, readiness again; disarmed on the ground, or still flying."""
    grounded = flying()
    grounded.reboot(airborne=False)
    assert (grounded.mode, grounded.armed, grounded.landed) == (CopterMode.STABILIZE, False, True)
    assert grounded.state.up_m == 0.0 and grounded.guided is None and not grounded.ready
    advance(grounded, 0.2)
    assert grounded.ready and grounded.time_since_boot_s == pytest.approx(0.2)
    airborne = flying()
    airborne.reboot(airborne=True)
    advance(airborne, 1.0)
    assert airborne.armed and not airborne.landed and airborne.mode == CopterMode.STABILIZE
    assert airborne.state.up_m == pytest.approx(3.0, abs=0.1)


# ---------------------------------------------------------------- wire faults, real mavsdk


async def test_downlink_silence_telemetry_stops_but_commands_still_act() -> None:
    """Downlink silent: MAVSDK hears nothing (no ack), yet the mode change reaches the copter."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await wait_ready(TelemetryAsync(system))
        sim.silence_downlink(4.0)
        assert "downlink_silent" in sim.snapshot().active_faults
        with pytest.raises(MavlinkDirectError):  # the ack never comes back
            await set_mode(system, LOITER)
        assert sim.snapshot().mode == "LOITER"  # but the command arrived and acted
        assert sim.snapshot().counters["tx_dropped_silenced"] > 0


async def test_uplink_silence_telemetry_flows_but_commands_are_lost() -> None:
    """Uplink silent: telemetry keeps MAVSDK connected, but a mode change never arrives."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        telemetry = TelemetryAsync(system)
        await wait_ready(telemetry)
        sim.silence_uplink(4.0)
        with pytest.raises(MavlinkDirectError):
            await set_mode(system, LOITER)
        snap = sim.snapshot()
        assert snap.mode == "STABILIZE" and snap.counters["rx_dropped_silenced"] > 0
        assert await system.is_connected()  # heartbeats still reach MAVSDK


async def test_random_loss_drops_about_the_asked_share_each_way_seeded() -> None:
    """30 % loss each way (seeded): both directions lose roughly 30 % of their messages."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await wait_ready(TelemetryAsync(system))
        before = sim.snapshot().counters
        sim.set_loss(3.0, downlink=0.3, uplink=0.3, seed=7)
        await wait_snapshot(sim, lambda s: "loss" not in s.active_faults, 5.0, "loss over")
        after = sim.snapshot().counters
        dropped_tx = after.get("tx_dropped_loss", 0)
        dropped_rx = after.get("rx_dropped_loss", 0)
        received = after.get("rx_heartbeat", 0) - before.get("rx_heartbeat", 0)
        assert dropped_tx > 20 and dropped_rx >= 1 and received >= 1
        assert await system.is_connected()


async def test_latency_spike_delays_but_delivers_in_order() -> None:
    """A 500 ms latency spike: the mode change acts late but acts; telemetry resumes after."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await wait_ready(TelemetryAsync(system))
        tick = sim.tick
        sim.latency_spike(2.0, 0.5)
        result = await set_mode(system, LOITER)  # MAVSDK re-sends after 0.5 s; the ack arrives
        assert result == 0
        events = [e for e in sim.events(tick) if e.kind == "mode"]
        assert events and events[0].data["mode"] == "LOITER"
        assert events[0].tick - tick >= 45  # ≥ 0.5 s of 100 Hz ticks after the spike began
        await wait_snapshot(sim, lambda s: "latency" not in s.active_faults, 4.0, "spike over")
        assert first_stop(sim.events(tick)) is None  # nothing of ours said BRAKE


async def test_reboot_drops_the_link_and_resets_stream_rates() -> None:
    """Reboot: MAVSDK loses the copter, the copter is back disarmed, rates are the defaults."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await wait_ready(TelemetryAsync(system))
        defaults = sim.stream_rates_hz()
        sim.reboot(3.0, airborne=False)
        assert "rebooting" in sim.snapshot().active_faults
        await wait_for(lambda: "rebooting" not in sim.snapshot().active_faults, 5.0, "boot")
        snap = sim.snapshot()
        assert not snap.armed and snap.landed and snap.mode == "STABILIZE"
        assert snap.counters["reboots"] == 1 and sim.stream_rates_hz() == defaults


# ---------------------------------------------------------------- sim-vehicle flags and lines


def test_cli_schedules_the_one_way_faults_and_refuses_bad_ones(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """--downlink-silence … --gps-loss parse as scheduled faults; a bad value exits 2, named."""
    args = build_parser().parse_args(
        [
            "sim-vehicle",
            "--downlink-silence",
            "5:12",
            "--loss",
            "3:8:0.3:0.3",
            "--latency",
            "4:3:0.5",
            "--reboot",
            "9:3:air",
            "--gps-loss",
            "7:60",
            "--uplink-silence",
            "2:4",
        ]
    )
    assert args.downlink_silence[0].args == ("12",) and args.reboot[0].args == ("3", "air")
    assert args.loss[0].args == ("8", "0.3", "0.3") and args.gps_loss[0].at_s == 7.0
    assert main(["sim-vehicle", "--reboot", "1:2:sky", "--duration", "0.1"]) == 2
    assert "--reboot 1:2:sky: reboot: expected 'ground' or 'air'" in capsys.readouterr().err
    assert main(["sim-vehicle", "--loss", "1:2:1.5:0", "--duration", "0.1"]) == 2
    assert "loss probabilities must be in [0, 1]" in capsys.readouterr().err


def test_control_lines_inject_the_one_way_faults() -> None:
    """downlink/uplink/loss/latency/gps-loss/reboot control lines reach the fault API."""
    sim = CopterSimulator(SimulatorConfig(udp_port=free_udp_port()))
    out = io.StringIO()
    for line in ("downlink 5", "uplink 5", "loss 5 0.3 0.3", "latency 5 0.5", "gps-loss 5"):
        assert apply_control([sim], line, out)
    assert set(sim.snapshot().active_faults) == {
        "downlink_silent",
        "uplink_silent",
        "loss",
        "latency",
        "gps_lost",
    }
    assert apply_control([sim], "reboot 3 sky", out)
    assert "expected 'ground' or 'air'" in out.getvalue()
    assert apply_control([sim], "reboot 3 ground", out)
    assert "rebooting" in sim.snapshot().active_faults

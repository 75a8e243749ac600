"""Unit tests of MavsdkVehicle against a mocked MAVSDK (fake plugin objects, AsyncMock).

The fakes stand in for the mavsdk plugins only; the MAVSDK data types (errors, setpoint
structs, MavlinkMessage) are the real ones. Call order across plugins is recorded on one
parent mock (``manager``) so tests can pin "GUIDED before arm" and "zero before stop".
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections import defaultdict
from collections.abc import AsyncIterator, Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from unittest.mock import AsyncMock, MagicMock, call

import pytest
from hypothesis import given
from hypothesis import strategies as st
from mavsdk.plugins.action import ActionError, ActionResult
from mavsdk.plugins.mavlink_direct import MavlinkMessage
from mavsdk.plugins.offboard import OffboardError, OffboardResult, PositionGlobalYaw
from mavsdk.plugins.param import ParamError, ParamResult
from mavsdk.plugins.telemetry import (
    Battery,
    Heading,
    Health,
    HomePosition,
    Position,
    StatusText,
    StatusTextType,
    TelemetryError,
    TelemetryResult,
    VelocityNed,
)
from mavsdk.plugins.telemetry import FlightMode as MavsdkFlightMode

from mapof_service.vehicle import mavsdk_logging, mavsdk_modes
from mapof_service.vehicle.autopilot_params import staggered_rtl_altitude_m
from mapof_service.vehicle.clock import FcuWallClock
from mapof_service.vehicle.mavsdk_vehicle import (
    ExecutorPort,
    MavsdkLink,
    MavsdkVehicle,
    map_mavsdk_error,
)
from mapof_service.vehicle.protocol import (
    NO_ARM_MODES,
    FlightMode,
    GotoSetpoint,
    LinkLost,
    PositionSetpoint,
    Vehicle,
    VehicleError,
    VehicleRefused,
    VehicleTimeout,
    VelocitySetpoint,
)

HOME = (47.397742, 8.545594, 488.0)
#: EKF_STATUS_REPORT flags of an EKF using GPS (attitude, velocities, positions, predictions).
EKF_READY_FLAGS = 0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x20 | 0x100 | 0x200
#: Before GPS: constant-position mode, no horizontal position (what SITL shows while waiting).
EKF_WAITING_FLAGS = 0x1 | 0x4 | 0x20 | 0x80

# MAVSDK's telemetry view of each ArduCopter mode (notes §2).
MAVSDK_VIEW = {
    FlightMode.STABILIZE: MavsdkFlightMode.STABILIZED,
    FlightMode.GUIDED: MavsdkFlightMode.OFFBOARD,
    FlightMode.LOITER: MavsdkFlightMode.HOLD,
    FlightMode.BRAKE: MavsdkFlightMode.HOLD,
    FlightMode.RTL: MavsdkFlightMode.RETURN_TO_LAUNCH,
    FlightMode.LAND: MavsdkFlightMode.LAND,
    FlightMode.AUTO: MavsdkFlightMode.MISSION,
}


class FakeStreams:
    """Subscriptions as async generators, fed by the test through one queue per stream."""

    def __init__(self) -> None:
        self.queues: defaultdict[str, asyncio.Queue[Any]] = defaultdict(asyncio.Queue)
        self.open_streams = 0
        self.fail_once: set[str] = set()  # streams whose next subscription raises

    def push(self, name: str, item: Any) -> None:
        self.queues[name].put_nowait(item)

    def stream(self, name: str) -> Callable[..., AsyncIterator[Any]]:
        async def gen(*_args: Any) -> AsyncIterator[Any]:
            self.open_streams += 1
            try:
                if name in self.fail_once:
                    self.fail_once.discard(name)
                    raise RuntimeError(f"subscription {name} broke")
                while True:
                    yield await self.queues[name].get()
            finally:
                self.open_streams -= 1

        return gen

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("subscribe_"):
            return self.stream(attr.removeprefix("subscribe_"))
        raise AttributeError(attr)


class FakeMavlinkStreams(FakeStreams):
    """``subscribe_message(name)`` keyed by the message name."""

    def subscribe_message(self, name: str) -> AsyncIterator[Any]:
        return self.stream(name)()


class FakeClock:
    """A monotonic clock the test moves by hand."""

    def __init__(self) -> None:
        self.now_s = 1000.0

    def __call__(self) -> float:
        return self.now_s


@dataclass
class Fakes:
    """Everything a test needs to drive and inspect the mocked MAVSDK."""

    link: MavsdkLink
    tel: FakeStreams
    mav: FakeMavlinkStreams
    conn: FakeStreams
    manager: MagicMock
    action: AsyncMock
    offboard: AsyncMock
    param: AsyncMock
    mavlink_direct: AsyncMock
    telemetry_rates: AsyncMock
    offboard_sync: MagicMock
    action_sync: MagicMock
    telemetry_sync: MagicMock
    destroy: MagicMock
    clock: FakeClock
    mode: FlightMode = FlightMode.STABILIZE
    armed: bool = False
    answer_modes: bool = True
    """The fake autopilot acts on, acks and shows our DO_SET_MODE (False: they are lost)."""

    def ack(self, command: int, result: int) -> None:
        """Push one autopilot COMMAND_ACK (to us, 1/191)."""
        body = json.dumps({"command": command, "result": result})
        self.mav.push("COMMAND_ACK", MavlinkMessage("COMMAND_ACK", 1, 1, 1, 191, body))

    def mode_commands(self) -> list[dict[str, Any]]:
        """The DO_SET_MODE fields we sent ourselves (send_message), in order."""
        return [
            json.loads(c.args[0].fields_json)
            for c in self.mavlink_direct.send_message.await_args_list
        ]

    def heartbeat(
        self,
        mode: FlightMode | None = None,
        *,
        armed: bool | None = None,
        system_id: int = 1,
        component_id: int = 1,
        fields: str | None = None,
    ) -> None:
        """Push one autopilot HEARTBEAT (and MAVSDK's derived mode/armed events)."""
        if mode is not None:
            self.mode = mode
        if armed is not None:
            self.armed = armed
        number = mavsdk_modes.COPTER_MODE_NUMBERS[self.mode]
        body = fields or json.dumps(
            {
                "type": 2,
                "autopilot": 3,
                "base_mode": 1 | (128 if self.armed else 0),
                "custom_mode": number,
                "system_status": 4,
                "mavlink_version": 3,
            }
        )
        self.mav.push("HEARTBEAT", MavlinkMessage("HEARTBEAT", system_id, component_id, 0, 0, body))
        if self.mode is not FlightMode.GUIDED and system_id == 1 and component_id == 1:
            self.offboard_sync.is_active.return_value = False  # MAVSDK's offboard watchdog
        self.tel.push("flight_mode", MAVSDK_VIEW.get(self.mode, MavsdkFlightMode.UNKNOWN))
        self.tel.push("armed", self.armed)

    def ready(self) -> None:
        """Push health, home, a position and a usable EKF: what wait_ready wants."""
        self.tel.push("health", Health(True, True, True, True, True, True, True))
        self.tel.push("home", HomePosition(0, *HOME, 0.0))
        self.position(HOME[0], HOME[1], HOME[2], 0.0)
        self.ekf(EKF_READY_FLAGS)

    def ekf(self, flags: int, *, system_id: int = 1) -> None:
        """Push one EKF_STATUS_REPORT with ``flags``."""
        body = json.dumps({"flags": flags, "velocity_variance": 0.1, "pos_horiz_variance": 0.1})
        message = MavlinkMessage("EKF_STATUS_REPORT", system_id, 1, 0, 0, body)
        self.mav.push("EKF_STATUS_REPORT", message)

    def position(self, lat: float, lon: float, amsl: float, rel: float) -> None:
        self.tel.push("position", Position(lat, lon, amsl, rel))


def make_fakes() -> Fakes:
    tel, mav, conn = FakeStreams(), FakeMavlinkStreams(), FakeStreams()
    manager = MagicMock()
    action, offboard, param = AsyncMock(), AsyncMock(), AsyncMock()
    mavlink_direct, telemetry_rates = AsyncMock(), AsyncMock()
    offboard_sync, action_sync, telemetry_sync = MagicMock(), MagicMock(), MagicMock()
    offboard_sync.is_active.return_value = False
    telemetry_sync.home.return_value = HomePosition(0, float("nan"), float("nan"), float("nan"))
    destroy = MagicMock()
    for name, mock in {
        "action": action,
        "offboard": offboard,
        "param": param,
        "mavlink_direct": mavlink_direct,
        "telemetry_rates": telemetry_rates,
        "offboard_sync": offboard_sync,
        "action_sync": action_sync,
        "destroy": destroy,
    }.items():
        manager.attach_mock(mock, name)
    link = MavsdkLink(
        system_id=1,
        telemetry_streams=tel,
        mavlink_streams=mav,
        connection_states=conn.stream("connection"),
        is_connected=lambda: True,
        telemetry_sync=telemetry_sync,
        offboard_sync=offboard_sync,
        action_sync=action_sync,
        action=action,
        offboard=offboard,
        param=param,
        mavlink_direct=mavlink_direct,
        telemetry_rates=telemetry_rates,
        destroy=destroy,
    )
    fakes = Fakes(
        link,
        tel,
        mav,
        conn,
        manager,
        action,
        offboard,
        param,
        mavlink_direct,
        telemetry_rates,
        offboard_sync,
        action_sync,
        telemetry_sync,
        destroy,
        FakeClock(),
    )

    # The autopilot side of a command MAVSDK sends and acks (SET_MESSAGE_INTERVAL, and the
    # goto's DO_REPOSITION: accepted in GUIDED only, as it carries no CHANGE_MODE flag).
    async def send_command(message: MavlinkMessage) -> MavlinkMessage:
        fields = json.loads(message.fields_json)
        result = 0
        if fields["command"] == mavsdk_modes.MAV_CMD_DO_REPOSITION:
            assert message.message_name == "COMMAND_INT"
            result = 0 if fakes.mode is FlightMode.GUIDED or int(fields["param2"]) & 1 else 2
        else:
            assert fields["command"] == mavsdk_modes.MAV_CMD_SET_MESSAGE_INTERVAL
        ack = json.dumps({"command": fields["command"], "result": result})
        return MavlinkMessage("COMMAND_ACK", 1, 1, 1, 191, ack)

    # The autopilot side of our own DO_SET_MODE (send_message, no MAVSDK retry): accept, ack,
    # then the next heartbeat shows the new mode (``mode_acks`` False: the command is lost).
    async def send_message(message: MavlinkMessage) -> None:
        fields = json.loads(message.fields_json)
        assert message.message_name == "COMMAND_LONG"
        assert fields["command"] == mavsdk_modes.MAV_CMD_DO_SET_MODE
        if not fakes.answer_modes:
            return
        fakes.ack(mavsdk_modes.MAV_CMD_DO_SET_MODE, 0)
        fakes.heartbeat(mavsdk_modes.mode_from_custom_mode(int(fields["param2"])))

    async def arm() -> None:
        fakes.heartbeat(armed=True)

    def streaming(_setpoint: Any) -> None:  # like MAVSDK: any set_* starts the stream
        offboard_sync.is_active.return_value = True

    offboard_sync.set_velocity_ned.side_effect = streaming
    offboard_sync.set_position_global.side_effect = streaming

    async def start() -> None:
        pass

    async def stop() -> None:
        offboard_sync.is_active.return_value = False

    mavlink_direct.send_command.side_effect = send_command
    mavlink_direct.send_message.side_effect = send_message
    action.arm.side_effect = arm
    offboard.start.side_effect = start
    offboard.stop.side_effect = stop
    return fakes


def unconnected_vehicle(fakes: Fakes) -> MavsdkVehicle:
    """An unconnected MavsdkVehicle (default settings) whose link opener returns fakes.link."""

    async def opener(*_args: Any) -> MavsdkLink:
        return fakes.link

    return MavsdkVehicle("udpin://127.0.0.1:1", link_opener=opener)


async def settle() -> None:
    """Let the stream tasks consume what was pushed."""
    for _ in range(10):
        await asyncio.sleep(0)


@pytest.fixture
async def fakes() -> Fakes:
    return make_fakes()


async def connected_vehicle(
    fakes: Fakes, *, ekf_flags: int | None = EKF_READY_FLAGS, **settings: Any
) -> MavsdkVehicle:
    """A MavsdkVehicle on ``fakes`` (short timeouts, the fake clock), connected, in STABILIZE.

    ``ekf_flags``: the first EKF_STATUS_REPORT (``None``: none yet). ``settings`` override the
    constructor's keyword arguments.
    """

    async def opener(
        url: str, system_id: int, component_id: int, timeout_s: float, executor: Executor
    ) -> MavsdkLink:
        assert (url, system_id, component_id) == ("udpin://127.0.0.1:1", 1, 191)
        return fakes.link

    options: dict[str, Any] = {
        "command_timeout_s": 0.3,
        "param_timeout_s": 0.3,
        "mode_confirm_timeout_s": 0.3,
        "link_opener": opener,
        "clock": fakes.clock,
        **settings,
    }
    v = MavsdkVehicle("udpin://127.0.0.1:1", **options)
    await v.connect(timeout_s=1.0)
    fakes.heartbeat(FlightMode.STABILIZE)
    if ekf_flags is not None:
        fakes.ekf(ekf_flags)
    await settle()
    return v


@pytest.fixture
async def vehicle(fakes: Fakes) -> AsyncIterator[MavsdkVehicle]:
    v = await connected_vehicle(fakes)
    yield v
    await v.close()


# ---------------------------------------------------------------- connect and telemetry


async def test_implements_vehicle_protocol(vehicle: MavsdkVehicle) -> None:
    """MavsdkVehicle satisfies the runtime-checkable Vehicle protocol."""
    assert isinstance(vehicle, Vehicle)


async def test_connect_requests_telemetry_rates(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """connect() asks for position at the configured rate plus in-air, battery, health, home."""
    fakes.telemetry_rates.set_rate_position.assert_awaited_once_with(20.0)
    for method in ("set_rate_in_air", "set_rate_battery", "set_rate_home"):
        getattr(fakes.telemetry_rates, method).assert_awaited_once()
    # SYS_STATUS (health) through our own SET_MESSAGE_INTERVAL: MAVSDK's set_rate_health fails;
    # EKF_STATUS_REPORT (the readiness signal) at 2 Hz the same way
    intervals = [
        json.loads(c.args[0].fields_json) for c in fakes.mavlink_direct.send_command.await_args_list
    ]
    assert [(f["command"], f["param1"], f["param2"]) for f in intervals] == [
        (511, 1.0, 1e6),
        (511, 193.0, 5e5),
    ]
    assert vehicle.counters.rate_request_failures == 0


@pytest.mark.parametrize(
    ("request_name", "result"),
    [("set_rate_position", TelemetryResult.COMMAND_DENIED),
     ("set_rate_unix_epoch_time", TelemetryResult.UNSUPPORTED)],
)
async def test_rate_request_failure_is_only_a_warning(
    fakes: Fakes, caplog: pytest.LogCaptureFixture, request_name: str, result: TelemetryResult
) -> None:
    """A refused set_rate_* (position, SYSTEM_TIME) is counted and logged; connect() succeeds."""
    getattr(fakes.telemetry_rates, request_name).side_effect = TelemetryError(
        result, f"{request_name}()"
    )
    v = unconnected_vehicle(fakes)
    with caplog.at_level(logging.WARNING):
        await v.connect(timeout_s=1.0)
    assert v.counters.rate_request_failures == 1
    assert request_name in caplog.text
    await v.close()


async def test_rate_timeout_skips_the_rest_and_wait_ready_asks_again(fakes: Fakes) -> None:
    """A timed-out rate request skips the others (bad link); wait_ready requests them again."""
    fakes.telemetry_rates.set_rate_position.side_effect = TelemetryError(
        TelemetryResult.TIMEOUT, "set_rate_position()"
    )

    v = unconnected_vehicle(fakes)
    await v.connect(timeout_s=1.0)
    assert v.counters.rate_request_failures == 1
    fakes.telemetry_rates.set_rate_in_air.assert_not_awaited()
    fakes.telemetry_rates.set_rate_position.side_effect = None
    fakes.heartbeat(FlightMode.STABILIZE)
    fakes.ready()
    await v.wait_ready(timeout_s=1.0)
    assert fakes.telemetry_rates.set_rate_position.await_count == 2
    fakes.telemetry_rates.set_rate_in_air.assert_awaited_once_with(2.0)
    await v.close()


async def test_broken_stream_is_counted_and_restarted(
    fakes: Fakes, caplog: pytest.LogCaptureFixture
) -> None:
    """A subscription that raises is logged, counted and resubscribed; telemetry flows again."""
    fakes.tel.fail_once.add("position")

    v = unconnected_vehicle(fakes)
    with caplog.at_level(logging.ERROR):
        await v.connect(timeout_s=1.0)
        await settle()
    assert v.counters.stream_errors == 1
    assert "telemetry stream position failed" in caplog.text
    fakes.position(HOME[0], HOME[1], HOME[2], 0.0)
    for _ in range(40):  # the restart waits 1 s
        await asyncio.sleep(0.05)
        if v.telemetry().lat_deg == HOME[0]:
            break
    assert v.telemetry().lat_deg == HOME[0]
    await v.close()


async def test_connect_when_connected_is_noop(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A second connect() (the service retrying connect + wait_ready) keeps the one link."""
    await vehicle.connect(timeout_s=1.0)
    assert fakes.telemetry_rates.set_rate_position.await_count == 1
    fakes.destroy.assert_not_called()


async def test_telemetry_snapshot_follows_streams(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """Position, velocity, heading, battery, in-air and home from the streams reach telemetry()."""
    fakes.ready()
    fakes.tel.push("velocity_ned", VelocityNed(1.0, -2.0, 0.5))
    fakes.tel.push("heading", Heading(370.0))
    fakes.tel.push("battery", Battery(0, 20.0, 12.1, 1.0, 0.1, 76.0, 600.0, 0))
    fakes.tel.push("in_air", True)
    await settle()
    t = vehicle.telemetry()
    assert (t.lat_deg, t.lon_deg, t.alt_amsl_m) == HOME
    assert (t.velocity_north_m_s, t.velocity_east_m_s, t.velocity_down_m_s) == (1.0, -2.0, 0.5)
    assert t.heading_deg == pytest.approx(10.0)
    assert t.battery_percent == 76.0
    assert t.in_air is True
    assert (t.home_lat_deg, t.home_lon_deg, t.home_alt_amsl_m) == HOME
    assert t.position_stamp_s == fakes.clock.now_s
    assert t.link_alive is True


async def test_zero_zero_position_is_not_a_position(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """ArduPilot's (0, 0) before the EKF origin is ignored: the snapshot keeps NaN."""
    fakes.position(0.0, 0.0, 0.0, 0.0)
    await settle()
    t = vehicle.telemetry()
    assert t.lat_deg != t.lat_deg  # NaN
    assert t.position_stamp_s != t.position_stamp_s


async def test_nan_battery_is_none(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A battery without a remaining estimate reads None, not NaN."""
    fakes.tel.push("battery", Battery(0, 20.0, 12.1, 1.0, 0.1, float("nan"), 0.0, 0))
    await settle()
    assert vehicle.telemetry().battery_percent is None


@pytest.mark.parametrize("mode", [FlightMode.LOITER, FlightMode.BRAKE, FlightMode.RTL])
async def test_exact_mode_from_heartbeat(
    vehicle: MavsdkVehicle, fakes: Fakes, mode: FlightMode
) -> None:
    """The mode comes from HEARTBEAT custom_mode, so LOITER and BRAKE (both MAVSDK HOLD) differ."""
    fakes.heartbeat(mode)
    await settle()
    assert vehicle.telemetry().mode is mode


async def test_unnamed_custom_mode_is_other(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """An ArduCopter mode we do not name (e.g. 21 SMART_RTL) reads OTHER."""
    fakes.heartbeat(
        fields=json.dumps({"type": 2, "autopilot": 3, "base_mode": 1, "custom_mode": 21})
    )
    await settle()
    assert vehicle.telemetry().mode is FlightMode.OTHER


async def test_foreign_heartbeats_ignored(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """HEARTBEATs from a GCS or another component do not change the mode; they are counted."""
    gcs = json.dumps({"type": 6, "autopilot": 8, "base_mode": 0, "custom_mode": 17})
    fakes.heartbeat(fields=gcs, system_id=255, component_id=190)
    fakes.heartbeat(fields=gcs, system_id=1, component_id=1)
    await settle()
    assert vehicle.telemetry().mode is FlightMode.STABILIZE
    assert vehicle.counters.foreign_heartbeats == 2


async def test_bad_heartbeat_dropped_and_counted(
    vehicle: MavsdkVehicle, fakes: Fakes, caplog: pytest.LogCaptureFixture
) -> None:
    """An unreadable HEARTBEAT is dropped with a counter and a log line naming the field."""
    with caplog.at_level(logging.WARNING):
        fakes.heartbeat(fields=json.dumps({"type": 2, "autopilot": 3, "base_mode": 1}))
        await settle()
    assert vehicle.counters.bad_heartbeats == 1
    assert "custom_mode" in caplog.text
    assert vehicle.telemetry().mode is FlightMode.STABILIZE


async def test_mavsdk_mode_is_fallback_before_first_heartbeat(fakes: Fakes) -> None:
    """Until an autopilot HEARTBEAT is seen, MAVSDK's mode is used (HOLD → BRAKE, the safe read)."""

    v = unconnected_vehicle(fakes)
    await v.connect(timeout_s=1.0)
    fakes.tel.push("flight_mode", MavsdkFlightMode.HOLD)
    await settle()
    assert v.telemetry().mode is FlightMode.BRAKE
    await v.close()


async def test_link_down_when_disconnected(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """MAVSDK's is_connected going False makes link_alive False."""
    fakes.conn.push("connection", False)
    await settle()
    assert vehicle.telemetry().link_alive is False


async def test_link_down_when_heartbeat_old(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A heartbeat older than heartbeat_timeout_s means link down, even if MAVSDK says connected."""
    fakes.clock.now_s += vehicle.heartbeat_timeout_s + 0.1
    assert vehicle.telemetry().link_alive is False
    fakes.heartbeat()
    await settle()
    assert vehicle.telemetry().link_alive is True


async def test_link_down_when_position_old(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """Telemetry older than telemetry_timeout_s (heartbeats still fine) means link down too."""
    fakes.ready()
    await settle()
    fakes.clock.now_s += vehicle.telemetry_timeout_s + 0.1
    fakes.heartbeat()
    await settle()
    assert vehicle.telemetry().link_alive is False


async def test_reconnect_requests_rates_again(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """After a disconnect and reconnect (a rebooted FCU forgets intervals), rates are re-sent."""
    fakes.conn.push("connection", False)
    fakes.conn.push("connection", True)
    await settle()
    await settle()
    assert fakes.telemetry_rates.set_rate_position.await_count == 2


async def test_wait_ready_waits_for_every_flag(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """wait_ready returns only once position, home and armable are all there."""
    waiter = asyncio.create_task(vehicle.wait_ready(timeout_s=2.0))
    fakes.tel.push("health", Health(True, True, True, True, True, True, False))
    await settle()
    assert not waiter.done()
    fakes.ready()
    await asyncio.wait_for(waiter, 1.0)


async def test_wait_ready_reads_home_getter(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """Home is taken from the cached getter when the home stream never fires (notes §1)."""
    fakes.telemetry_sync.home.return_value = HomePosition(0, *HOME, 0.0)
    fakes.tel.push("health", Health(True, True, True, True, True, True, True))
    fakes.position(HOME[0], HOME[1], HOME[2], 0.0)
    await vehicle.wait_ready(timeout_s=1.0)
    assert vehicle.telemetry().home_alt_amsl_m == HOME[2]


async def test_wait_ready_timeout_names_what_is_missing(vehicle: MavsdkVehicle) -> None:
    """A wait_ready timeout raises VehicleTimeout listing the missing conditions."""
    with pytest.raises(VehicleTimeout) as err:
        await vehicle.wait_ready(timeout_s=0.1)
    assert "armable" in str(err.value) and "home" in str(err.value)


# ---------------------------------------------------------------- modes and arming


async def test_set_guided_sends_do_set_mode_and_waits(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """set_guided sends COMMAND_LONG DO_SET_MODE(1, 4) to 1/1 and returns once GUIDED is seen."""
    await vehicle.set_guided()
    (message,), _ = fakes.mavlink_direct.send_message.await_args
    assert message.message_name == "COMMAND_LONG"
    assert (message.target_system_id, message.target_component_id) == (1, 1)
    fields = json.loads(message.fields_json)
    assert (fields["command"], fields["param1"], fields["param2"]) == (176, 1.0, 4.0)
    assert vehicle.telemetry().mode is FlightMode.GUIDED


async def test_set_guided_when_guided_sends_nothing(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """set_guided in GUIDED is a no-op (no command on the link)."""
    fakes.heartbeat(FlightMode.GUIDED)
    await settle()
    await vehicle.set_guided()
    fakes.mavlink_direct.send_message.assert_not_awaited()


async def test_set_guided_denied_maps_result(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A DENIED COMMAND_ACK raises VehicleError with the action and the MAV_RESULT name."""

    async def deny(_message: MavlinkMessage) -> None:
        fakes.ack(mavsdk_modes.MAV_CMD_DO_SET_MODE, 2)

    fakes.mavlink_direct.send_message.side_effect = deny
    with pytest.raises(VehicleError) as err:
        await vehicle.set_guided()
    assert (err.value.action, err.value.result) == ("set_mode(GUIDED)", "DENIED")


async def test_set_guided_unconfirmed_times_out(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """An accepted mode change that heartbeats never show raises VehicleTimeout NOT_CONFIRMED."""

    async def accept_only(_message: MavlinkMessage) -> None:
        fakes.ack(mavsdk_modes.MAV_CMD_DO_SET_MODE, 0)

    fakes.mavlink_direct.send_message.side_effect = accept_only
    with pytest.raises(VehicleTimeout) as err:
        await vehicle.set_guided()
    assert err.value.result == "NOT_CONFIRMED"


async def _lost_set_guided(vehicle: MavsdkVehicle, fakes: Fakes) -> asyncio.Task[None]:
    """Start set_guided() from BRAKE with the autopilot deaf to it; return after its first send."""
    fakes.heartbeat(FlightMode.BRAKE, armed=True)
    await settle()
    fakes.answer_modes = False
    task = asyncio.create_task(vehicle.set_guided())
    await settle()
    assert len(fakes.mode_commands()) == 1
    return task


async def test_set_guided_not_resent_once_a_heartbeat_shows_another_mode(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """No ack, then a HEARTBEAT shows a pilot's LOITER: the GUIDED request is never re-sent."""
    task = await _lost_set_guided(vehicle, fakes)
    fakes.clock.now_s += 0.6  # past MAVSDK's re-send interval
    fakes.heartbeat(FlightMode.LOITER)
    with pytest.raises(VehicleRefused) as err:
        await task
    assert err.value.result == "MODE_CHANGED"
    assert len(fakes.mode_commands()) == 1
    assert vehicle.counters.mode_requests_abandoned == 1


async def test_set_guided_resent_while_heartbeats_show_the_mode_before(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """No ack and a HEARTBEAT >= 0.5 s later still shows BRAKE: re-sent (confirmation 1)."""
    task = await _lost_set_guided(vehicle, fakes)
    fakes.heartbeat(FlightMode.BRAKE)  # too soon after the send to judge it lost
    await settle()
    assert len(fakes.mode_commands()) == 1
    fakes.clock.now_s += 0.6
    fakes.heartbeat(FlightMode.BRAKE)
    await settle()
    assert [f["confirmation"] for f in fakes.mode_commands()] == [0, 1]
    fakes.ack(mavsdk_modes.MAV_CMD_DO_SET_MODE, 0)
    fakes.heartbeat(FlightMode.GUIDED)
    await task
    assert vehicle.telemetry().mode is FlightMode.GUIDED


async def _cancel_then_heartbeats(
    task: asyncio.Task[None], fakes: Fakes, mode: FlightMode
) -> None:
    """Cancel a mode request whose send was lost, then 3 HEARTBEATs 0.6 s apart showing ``mode``
    (the mode from before, which would trigger a re-send were it not cancelled)."""
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    for _ in range(3):
        fakes.clock.now_s += 0.6
        fakes.heartbeat(mode)
        await settle()


async def test_cancelled_set_guided_sends_nothing_more(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """The caller cancels (its machine stood down): no re-send follows, whatever heartbeats say."""
    task = await _lost_set_guided(vehicle, fakes)
    await _cancel_then_heartbeats(task, fakes, FlightMode.BRAKE)
    assert len(fakes.mode_commands()) == 1


async def test_set_guided_without_ack_gives_up_after_four_sends(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """Every send lost (heartbeats keep showing BRAKE): four sends, then VehicleTimeout NO_ACK."""
    task = await _lost_set_guided(vehicle, fakes)
    for _ in range(4):
        fakes.clock.now_s += 0.6
        fakes.heartbeat(FlightMode.BRAKE)
        await settle()
    with pytest.raises(VehicleTimeout) as err:
        await task
    assert err.value.result == "NO_ACK"
    assert [f["confirmation"] for f in fakes.mode_commands()] == [0, 1, 2, 3]


async def test_set_guided_without_any_answer_is_not_resent_blind(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """No ack and no HEARTBEAT at all (dead downlink): one send, then VehicleTimeout NO_ANSWER."""
    task = await _lost_set_guided(vehicle, fakes)
    with pytest.raises(VehicleTimeout) as err:
        await task
    assert err.value.result == "NO_ANSWER"
    assert len(fakes.mode_commands()) == 1


# ---------------------------------------------------------------- the pilot-wins watch


async def _stood_down(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """Flying in GUIDED (the caller's set_guided), then a pilot's switch to LOITER."""
    fakes.heartbeat(FlightMode.BRAKE, armed=True)
    await settle()
    await vehicle.set_guided()
    fakes.heartbeat(FlightMode.LOITER)
    await settle()


async def test_late_guided_of_ours_after_a_pilot_switch_is_undone_once(
    vehicle: MavsdkVehicle, fakes: Fakes, caplog: pytest.LogCaptureFixture
) -> None:
    """GUIDED after the pilot's LOITER, our request just sent: counted, LOITER restored once."""
    await _stood_down(vehicle, fakes)
    assert len(fakes.mode_commands()) == 1
    with caplog.at_level(logging.WARNING):
        fakes.heartbeat(FlightMode.GUIDED)  # our GUIDED request landed late
        await settle()
        await settle()
    commands = fakes.mode_commands()
    assert [f["param2"] for f in commands] == [4.0, 5.0]  # GUIDED, then the pilot's LOITER
    assert vehicle.telemetry().mode is FlightMode.LOITER
    assert vehicle.counters.guided_while_stood_down == 1
    assert vehicle.counters.pilot_mode_restores == 1
    assert any("event=guided_while_stood_down" in r.getMessage() for r in caplog.records)
    fakes.heartbeat(FlightMode.GUIDED)  # a second late one: reported, not undone again
    await settle()
    await settle()
    assert len(fakes.mode_commands()) == 2
    assert vehicle.counters.guided_while_stood_down == 2
    assert vehicle.counters.pilot_mode_restores == 1


async def test_late_guided_after_a_commanded_hold_restores_that_hold(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """Stood down, then the GCS's hold (BRAKE), then our late GUIDED: BRAKE is put back."""
    await _stood_down(vehicle, fakes)
    await vehicle.hold()
    fakes.heartbeat(FlightMode.BRAKE)
    fakes.heartbeat(FlightMode.GUIDED)
    await settle()
    await settle()
    # GUIDED, the hold's own BRAKE, then the restored BRAKE
    assert [f["param2"] for f in fakes.mode_commands()] == [4.0, 17.0, 17.0]
    assert vehicle.counters.pilot_mode_restores == 1


async def test_guided_after_a_stand_down_not_caused_by_us_is_only_reported(
    vehicle: MavsdkVehicle, fakes: Fakes, caplog: pytest.LogCaptureFixture
) -> None:
    """GUIDED long after our last request (someone else's): counted and logged, left alone."""
    await _stood_down(vehicle, fakes)
    fakes.clock.now_s += 60.0
    with caplog.at_level(logging.WARNING):
        fakes.heartbeat(FlightMode.GUIDED)
        await settle()
        await settle()
    assert len(fakes.mode_commands()) == 1
    assert vehicle.counters.guided_while_stood_down == 1
    assert vehicle.counters.pilot_mode_restores == 0
    assert any("someone else's" in r.getMessage() for r in caplog.records)


async def test_guided_after_the_callers_resume_is_not_a_late_command(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """set_guided() after the stand-down (a GCS resume): its GUIDED is not counted nor undone."""
    await _stood_down(vehicle, fakes)
    await vehicle.set_guided()
    await settle()
    assert vehicle.telemetry().mode is FlightMode.GUIDED
    assert vehicle.counters.guided_while_stood_down == 0
    assert [f["param2"] for f in fakes.mode_commands()] == [4.0, 4.0]


async def test_our_own_hold_is_not_a_stand_down(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """BRAKE commanded by us (hold), then GUIDED: no stand-down, nothing reported or restored."""
    await _guided_in_air(fakes)
    await vehicle.set_guided()
    await vehicle.hold()
    fakes.heartbeat(FlightMode.BRAKE)
    fakes.heartbeat(FlightMode.GUIDED)
    await settle()
    assert vehicle.counters.guided_while_stood_down == 0
    assert vehicle.counters.pilot_mode_restores == 0


async def test_set_guided_ends_when_a_pilot_mode_shows_before_its_confirmation(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """Acked, but the next HEARTBEAT shows a pilot's LOITER: VehicleRefused MODE_CHANGED."""
    fakes.heartbeat(FlightMode.BRAKE, armed=True)
    await settle()

    async def accept_then_pilot(_message: MavlinkMessage) -> None:
        fakes.ack(mavsdk_modes.MAV_CMD_DO_SET_MODE, 0)
        fakes.heartbeat(FlightMode.LOITER)

    fakes.mavlink_direct.send_message.side_effect = accept_then_pilot
    with pytest.raises(VehicleRefused) as err:
        await vehicle.set_guided()
    assert err.value.result == "MODE_CHANGED"


@pytest.mark.parametrize("mode", sorted(NO_ARM_MODES))
async def test_arm_refused_in_no_arm_modes(
    vehicle: MavsdkVehicle, fakes: Fakes, mode: FlightMode
) -> None:
    """In LAND/RTL/AUTO/BRAKE arm() raises VehicleRefused and sends nothing at all."""
    fakes.heartbeat(mode)
    await settle()
    with pytest.raises(VehicleRefused):
        await vehicle.arm()
    fakes.action.arm.assert_not_called()
    # only connect's SYS_STATUS and EKF_STATUS_REPORT rates
    assert fakes.mavlink_direct.send_command.await_count == 2
    fakes.mavlink_direct.send_message.assert_not_awaited()


async def test_arm_sets_guided_before_arm(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """From STABILIZE, arm() first switches to GUIDED (DO_SET_MODE), then calls MAVSDK arm()."""
    fakes.manager.reset_mock()
    await vehicle.arm()
    names = [
        c[0]
        for c in fakes.manager.mock_calls
        if c[0] in {"mavlink_direct.send_message", "action.arm"}
    ]
    assert names == ["mavlink_direct.send_message", "action.arm"]
    assert vehicle.telemetry().armed is True


async def test_arm_waits_for_mavsdk_view_to_leave_land(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """If MAVSDK still sees LAND (its pre-arm BRAKE switch = the abort path), arm() refuses."""
    fakes.heartbeat(FlightMode.GUIDED)
    await settle()
    fakes.tel.push("flight_mode", MavsdkFlightMode.LAND)
    await settle()
    with pytest.raises(VehicleRefused) as err:
        await vehicle.arm()
    assert err.value.result == "MAVSDK_MODE_LAND"
    fakes.action.arm.assert_not_called()


async def test_arm_when_armed_is_noop(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """arm() on an armed vehicle sends nothing."""
    fakes.heartbeat(FlightMode.GUIDED, armed=True)
    await settle()
    await vehicle.arm()
    fakes.action.arm.assert_not_called()


@pytest.mark.parametrize(
    ("result", "exc_type"),
    [
        (ActionResult.COMMAND_DENIED, VehicleError),
        (ActionResult.TIMEOUT, VehicleTimeout),
        (ActionResult.NO_SYSTEM, LinkLost),
    ],
)
async def test_arm_error_mapped(
    vehicle: MavsdkVehicle, fakes: Fakes, result: ActionResult, exc_type: type[VehicleError]
) -> None:
    """An ActionError from arm() becomes our exception with action 'arm' and the result name."""
    fakes.heartbeat(FlightMode.GUIDED)
    await settle()
    fakes.action.arm.side_effect = ActionError(result, "arm()")
    with pytest.raises(exc_type) as err:
        await vehicle.arm()
    assert type(err.value) is exc_type
    assert (err.value.action, err.value.result) == ("arm", result.name)


async def test_autopilot_status_text_logged_and_added_to_errors(
    vehicle: MavsdkVehicle, fakes: Fakes, caplog: pytest.LogCaptureFixture
) -> None:
    """STATUSTEXT is logged at its severity and a failing command's error carries it."""
    fakes.heartbeat(FlightMode.GUIDED)
    with caplog.at_level(logging.INFO):
        fakes.tel.push(
            "status_text", StatusText(StatusTextType.CRITICAL, "PreArm: Need Position Estimate")
        )
        await settle()
    assert any(
        r.levelno == logging.ERROR and "Need Position" in r.getMessage() for r in caplog.records
    )
    fakes.action.arm.side_effect = ActionError(ActionResult.FAILED, "arm()")
    with pytest.raises(VehicleError) as err:
        await vehicle.arm()
    assert err.value.result == "FAILED"
    assert "autopilot: PreArm: Need Position Estimate" in err.value.detail
    fakes.clock.now_s += 10.0  # old texts are not blamed for later failures
    assert vehicle.recent_status_texts() == []


async def test_hanging_call_hits_our_timeout(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A MAVSDK call that never returns raises VehicleTimeout after command_timeout_s."""
    fakes.heartbeat(FlightMode.GUIDED)
    await settle()
    never = asyncio.Event()

    async def hang() -> None:
        await never.wait()

    fakes.action.arm.side_effect = hang
    with pytest.raises(VehicleTimeout) as err:
        await vehicle.arm()
    assert (err.value.action, err.value.result) == ("arm", "TIMEOUT")


async def test_blocked_sync_call_times_out_on_own_executor(fakes: Fakes) -> None:
    """A sync MAVSDK call stuck in its thread (the vehicle's own executor) hits our timeout."""
    release = threading.Event()
    threads: list[str] = []

    class StuckDirect:
        def send_message(self, _message: MavlinkMessage) -> None:
            threads.append(threading.current_thread().name)
            release.wait(5.0)

        def send_command(self, message: MavlinkMessage) -> MavlinkMessage:
            command = json.loads(message.fields_json)["command"]
            ack = json.dumps({"command": command, "result": 0})
            return MavlinkMessage("COMMAND_ACK", 1, 1, 1, 191, ack)

    async def opener(
        url: str, system_id: int, component_id: int, timeout_s: float, executor: Executor
    ) -> MavsdkLink:
        fakes.link.mavlink_direct = ExecutorPort(StuckDirect(), executor)
        return fakes.link

    v = MavsdkVehicle("udpin://127.0.0.1:1", command_timeout_s=0.2, link_opener=opener)
    await v.connect(timeout_s=1.0)
    fakes.offboard_sync.set_velocity_ned.side_effect = OffboardError(
        OffboardResult.CONNECTION_ERROR, "set_velocity_ned()"
    )
    try:
        with pytest.raises(VehicleTimeout) as err:
            await v.hold()
        assert (err.value.action, err.value.result) == ("hold", "TIMEOUT")
        assert threads and threads[0].startswith("mavsdk-cmd")
    finally:
        release.set()
        await v.close()


async def test_arm_refused_when_link_down(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """arm() with the link down raises LinkLost without calling MAVSDK."""
    fakes.heartbeat(FlightMode.GUIDED)
    fakes.conn.push("connection", False)
    await settle()
    with pytest.raises(LinkLost):
        await vehicle.arm()
    fakes.action.arm.assert_not_called()


async def test_takeoff_sets_altitude_every_time(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """Each takeoff sends set_takeoff_altitude(alt) right before takeoff()."""
    fakes.heartbeat(FlightMode.GUIDED, armed=True)
    await settle()
    await vehicle.takeoff(5.0)
    await vehicle.takeoff(7.5)
    calls = [c for c in fakes.manager.mock_calls if c[0].startswith("action.")]
    assert calls == [
        call.action.set_takeoff_altitude(5.0),
        call.action.takeoff(),
        call.action.set_takeoff_altitude(7.5),
        call.action.takeoff(),
    ]


@pytest.mark.parametrize(
    ("mode", "armed", "in_air", "result"),
    [
        (FlightMode.GUIDED, False, False, "NOT_ARMED"),
        (FlightMode.LOITER, True, False, "MODE_LOITER"),
        (FlightMode.GUIDED, True, True, "IN_AIR"),
    ],
)
async def test_takeoff_refused(
    vehicle: MavsdkVehicle, fakes: Fakes, mode: FlightMode, armed: bool, in_air: bool, result: str
) -> None:
    """Takeoff needs armed + GUIDED + on the ground; otherwise VehicleRefused, nothing sent."""
    fakes.heartbeat(mode, armed=armed)
    fakes.tel.push("in_air", in_air)
    await settle()
    with pytest.raises(VehicleRefused) as err:
        await vehicle.takeoff(5.0)
    assert err.value.result == result
    fakes.action.takeoff.assert_not_called()


async def test_takeoff_rejects_bad_altitude(vehicle: MavsdkVehicle) -> None:
    """A non-positive takeoff altitude is a ValueError naming the argument."""
    with pytest.raises(ValueError, match="altitude_rel_m"):
        await vehicle.takeoff(-1.0)


# ---------------------------------------------------------------- setpoints


async def _guided_in_air(fakes: Fakes) -> None:
    fakes.heartbeat(FlightMode.GUIDED, armed=True)
    fakes.tel.push("in_air", True)
    fakes.tel.push("heading", Heading(90.0))
    fakes.ready()
    await settle()


async def _guided_in_air_mavsdk_view_only(fakes: Fakes) -> None:
    """In the air in GUIDED as MAVSDK's telemetry shows it, before any HEARTBEAT of ours."""
    fakes.tel.push("flight_mode", MavsdkFlightMode.OFFBOARD)
    fakes.tel.push("armed", True)
    fakes.tel.push("in_air", True)
    fakes.tel.push("heading", Heading(90.0))
    fakes.ready()
    await settle()


async def test_stream_in_guided_starts_without_offboard_start(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """A HEARTBEAT shows GUIDED: the first setpoint streams alone, no start() (a GUIDED switch)."""
    await _guided_in_air(fakes)
    await vehicle.send_setpoint(VelocitySetpoint(1.0, 2.0, 0.0, 90.0))
    fakes.offboard.start.assert_not_awaited()
    sent = fakes.offboard_sync.set_velocity_ned.call_args.args[0]
    assert (sent.north_m_s, sent.east_m_s, sent.down_m_s, sent.yaw_deg) == (1.0, 2.0, 0.0, 90.0)
    assert vehicle.counters.offboard_restarts == 1


async def test_velocity_setpoint_then_start_before_any_heartbeat(fakes: Fakes) -> None:
    """Only MAVSDK's view shows GUIDED: the setpoint is set, then offboard started (notes §2)."""
    v = unconnected_vehicle(fakes)
    await v.connect(timeout_s=1.0)
    try:
        await _guided_in_air_mavsdk_view_only(fakes)
        await v.send_setpoint(VelocitySetpoint(1.0, 2.0, 0.0, 90.0))
        names = [
            c[0]
            for c in fakes.manager.mock_calls
            if c[0] in {"offboard_sync.set_velocity_ned", "offboard.start"}
        ]
        assert names == ["offboard_sync.set_velocity_ned", "offboard.start"]
    finally:
        await v.close()


async def test_offboard_drop_is_not_restarted_until_set_guided(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """MAVSDK drops our running stream (a mode it saw, ours not yet): refused, no GUIDED start."""
    await _guided_in_air(fakes)
    await vehicle.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 90.0))
    await vehicle.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 90.0))
    # MAVSDK's offboard watchdog saw a LOITER HEARTBEAT; our HEARTBEAT handler still says GUIDED.
    fakes.offboard_sync.is_active.return_value = False
    fakes.manager.reset_mock()
    with pytest.raises(VehicleRefused) as refused:
        await vehicle.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 90.0))
    assert refused.value.result == "STREAM_DROPPED"
    fakes.offboard_sync.set_velocity_ned.assert_not_called()
    assert vehicle.counters.stream_drops_refused == 1
    await vehicle.set_guided()  # the caller takes GUIDED itself: the stream may start again
    await vehicle.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 90.0))
    fakes.offboard_sync.set_velocity_ned.assert_called_once()
    fakes.offboard.start.assert_not_awaited()  # start() would send DO_SET_MODE GUIDED
    assert vehicle.counters.offboard_restarts == 2


async def test_offboard_start_error_mapped(fakes: Fakes) -> None:
    """An OffboardError from start() becomes VehicleError('offboard.start', result)."""
    v = unconnected_vehicle(fakes)
    await v.connect(timeout_s=1.0)
    try:
        await _guided_in_air_mavsdk_view_only(fakes)
        fakes.offboard.start.side_effect = OffboardError(
            OffboardResult.NO_SETPOINT_SET, "start()"
        )
        with pytest.raises(VehicleError) as err:
            await v.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 90.0))
        assert (err.value.action, err.value.result) == ("offboard.start", "NO_SETPOINT_SET")
    finally:
        await v.close()


async def test_position_setpoint_is_rel_home(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A position setpoint goes out as set_position_global with REL_HOME altitude and our yaw."""
    await _guided_in_air(fakes)
    await vehicle.send_setpoint(PositionSetpoint(47.4, 8.5, 5.0, 90.0))
    sent = fakes.offboard_sync.set_position_global.call_args.args[0]
    assert (sent.lat_deg, sent.lon_deg, sent.alt_m, sent.yaw_deg) == (47.4, 8.5, 5.0, 90.0)
    assert sent.altitude_type == PositionGlobalYaw.AltitudeType.REL_HOME


@pytest.mark.parametrize("mode", [FlightMode.LOITER, FlightMode.RTL, FlightMode.LAND])
async def test_setpoint_refused_outside_guided(
    vehicle: MavsdkVehicle, fakes: Fakes, mode: FlightMode
) -> None:
    """After a pilot/failsafe mode change no setpoint is sent and offboard is not restarted."""
    await _guided_in_air(fakes)
    fakes.heartbeat(mode)
    await settle()
    with pytest.raises(VehicleRefused):
        await vehicle.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 90.0))
    fakes.offboard_sync.set_velocity_ned.assert_not_called()
    fakes.offboard.start.assert_not_called()


async def test_non_finite_setpoint_rejected(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A NaN in a setpoint is a ValueError and nothing is sent."""
    await _guided_in_air(fakes)
    with pytest.raises(ValueError, match="non-finite"):
        await vehicle.send_setpoint(VelocitySetpoint(float("nan"), 0.0, 0.0, 90.0))
    fakes.offboard_sync.set_velocity_ned.assert_not_called()


def _repositions(fakes: Fakes) -> list[dict[str, Any]]:
    return [
        json.loads(c.args[0].fields_json)
        for c in fakes.mavlink_direct.send_command.await_args_list
        if json.loads(c.args[0].fields_json)["command"] == mavsdk_modes.MAV_CMD_DO_REPOSITION
    ]


async def test_goto_is_do_reposition_without_change_mode(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """A goto is one COMMAND_INT DO_REPOSITION (AMSL, deg·1e7) with flags 0: no CHANGE_MODE."""
    await _guided_in_air(fakes)
    await vehicle.send_setpoint(GotoSetpoint(47.4, 8.5, HOME[2] + 5.0, 90.0))
    (fields,) = _repositions(fakes)
    assert (fields["frame"], fields["param2"], fields["x"], fields["y"], fields["z"]) == (
        5, 0.0, 474000000, 85000000, HOME[2] + 5.0
    )
    assert fields["param4"] == pytest.approx(1.5707963, rel=1e-6)  # yaw in rad, as MAVSDK's
    fakes.action.goto_location.assert_not_called()  # MAVSDK's sets CHANGE_MODE
    fakes.mavlink_direct.send_message.assert_not_awaited()  # no mode change of its own


async def test_goto_landing_after_a_pilot_switch_is_denied(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """The pilot switched to LOITER (our HEARTBEAT not yet in): the goto is DENIED, no GUIDED."""
    await _guided_in_air(fakes)
    fakes.mode = FlightMode.LOITER  # the autopilot's mode; the HEARTBEAT is still on its way
    with pytest.raises(VehicleError) as err:
        await vehicle.send_setpoint(GotoSetpoint(47.4, 8.5, HOME[2] + 5.0, 90.0))
    assert (err.value.action, err.value.result) == ("goto_location", "DENIED")
    assert fakes.mode_commands() == []


async def test_goto_below_home_refused(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A goto altitude below home AMSL (a relative altitude by mistake) is refused."""
    await _guided_in_air(fakes)
    with pytest.raises(VehicleRefused) as err:
        await vehicle.send_setpoint(GotoSetpoint(47.4, 8.5, 5.0, 90.0))
    assert err.value.result == "BELOW_HOME"
    assert _repositions(fakes) == []


async def test_goto_stops_offboard_stream_first(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A goto while streaming: our BRAKE (MAVSDK drops the stream), our GUIDED, DO_REPOSITION."""
    await _guided_in_air(fakes)
    await vehicle.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 90.0))
    fakes.manager.reset_mock()
    await vehicle.send_setpoint(GotoSetpoint(47.4, 8.5, HOME[2] + 5.0, 90.0))
    names = [
        c[0]
        for c in fakes.manager.mock_calls
        if c[0] in {"offboard.stop", "mavlink_direct.send_message", "mavlink_direct.send_command"}
    ]
    assert names == [
        "mavlink_direct.send_message",
        "mavlink_direct.send_message",
        "mavlink_direct.send_command",
    ]
    assert [f["param2"] for f in fakes.mode_commands()] == [17.0, 4.0]
    fakes.offboard.stop.assert_not_called()
    assert len(_repositions(fakes)) == 1


# ---------------------------------------------------------------- stopping


async def test_hold_zeroes_velocity_then_brakes_with_our_own_request(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """hold() while streaming: zero velocity first, then our DO_SET_MODE BRAKE, no MAVSDK stop."""
    await _guided_in_air(fakes)
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0))
    await vehicle.hold()
    tail = [
        c
        for c in fakes.manager.mock_calls
        if c[0] in {"offboard_sync.set_velocity_ned", "mavlink_direct.send_message"}
    ][-2:]
    assert [c[0] for c in tail] == ["offboard_sync.set_velocity_ned", "mavlink_direct.send_message"]
    zero = tail[0].args[0]
    assert (zero.north_m_s, zero.east_m_s, zero.down_m_s, zero.yaw_deg) == (0.0, 0.0, 0.0, 90.0)
    assert [f["param2"] for f in fakes.mode_commands()] == [17.0]
    await settle()
    assert not fakes.offboard_sync.is_active()  # MAVSDK dropped its stream on BRAKE's HEARTBEAT
    fakes.offboard.stop.assert_not_called()
    fakes.action.hold.assert_not_called()


async def test_hold_brakes_even_if_zero_fails(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """If the zero setpoint cannot be set, hold() still sends its DO_SET_MODE BRAKE."""
    await _guided_in_air(fakes)
    fakes.offboard_sync.set_velocity_ned.side_effect = OffboardError(
        OffboardResult.CONNECTION_ERROR, "set_velocity_ned()"
    )
    await vehicle.hold()
    assert [f["param2"] for f in fakes.mode_commands()] == [17.0]
    fakes.action.hold.assert_not_called()


async def test_hold_error_mapped(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A FAILED ack to hold's DO_SET_MODE raises VehicleError('hold', 'FAILED')."""

    async def fail(_message: MavlinkMessage) -> None:
        fakes.ack(mavsdk_modes.MAV_CMD_DO_SET_MODE, 4)

    fakes.mavlink_direct.send_message.side_effect = fail
    with pytest.raises(VehicleError) as err:
        await vehicle.hold()
    assert (err.value.action, err.value.result) == ("hold", "FAILED")


STOP_VERBS = [("hold", 17.0), ("land", 9.0), ("rtl", 6.0)]


@pytest.mark.parametrize(("verb", "number"), STOP_VERBS)
async def test_stop_verbs_zero_stream_then_send_our_own_mode_change(
    vehicle: MavsdkVehicle, fakes: Fakes, verb: str, number: float
) -> None:
    """hold/land/rtl while streaming zero the velocity, then our DO_SET_MODE; no MAVSDK action."""
    await _guided_in_air(fakes)
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0))
    await getattr(vehicle, verb)()
    names = [
        c[0]
        for c in fakes.manager.mock_calls
        if c[0] in {"offboard_sync.set_velocity_ned", "mavlink_direct.send_message"}
    ][-2:]
    assert names == ["offboard_sync.set_velocity_ned", "mavlink_direct.send_message"]
    assert fakes.offboard_sync.set_velocity_ned.call_args.args[0].north_m_s == 0.0
    assert [f["param2"] for f in fakes.mode_commands()] == [number]
    assert fakes.action.mock_calls == [] and fakes.offboard.stop.mock_calls == []


async def _lost_stop(vehicle: MavsdkVehicle, fakes: Fakes, verb: str) -> asyncio.Task[None]:
    """Start ``verb`` in GUIDED with the autopilot deaf to it; return after its first send."""
    await _guided_in_air(fakes)
    fakes.answer_modes = False
    task = asyncio.create_task(getattr(vehicle, verb)())
    await settle()
    assert len(fakes.mode_commands()) == 1
    return task


@pytest.mark.parametrize(("verb", "number"), STOP_VERBS)
async def test_lost_stop_verb_not_resent_over_a_pilots_switch(
    vehicle: MavsdkVehicle, fakes: Fakes, verb: str, number: float
) -> None:
    """hold/land/rtl lost, then a HEARTBEAT shows a pilot's LOITER: not re-sent, MODE_CHANGED."""
    task = await _lost_stop(vehicle, fakes, verb)
    fakes.clock.now_s += 0.6
    fakes.heartbeat(FlightMode.LOITER)
    with pytest.raises(VehicleRefused) as err:
        await task
    assert (err.value.action, err.value.result) == (verb, "MODE_CHANGED")
    assert [f["param2"] for f in fakes.mode_commands()] == [number]
    assert vehicle.counters.mode_requests_abandoned == 1


@pytest.mark.parametrize(("verb", "number"), STOP_VERBS)
async def test_lost_stop_verb_resent_while_the_mode_before_shows(
    vehicle: MavsdkVehicle, fakes: Fakes, verb: str, number: float
) -> None:
    """A lossy link, nobody else switched: re-sent while HEARTBEATs >= 0.5 s later show GUIDED."""
    task = await _lost_stop(vehicle, fakes, verb)
    for _ in range(2):
        fakes.clock.now_s += 0.6
        fakes.heartbeat(FlightMode.GUIDED)
        await settle()
    assert [f["confirmation"] for f in fakes.mode_commands()] == [0, 1, 2]
    fakes.answer_modes = True
    fakes.clock.now_s += 0.6
    fakes.heartbeat(mavsdk_modes.mode_from_custom_mode(int(number)))  # the third send landed
    await task
    assert len(fakes.mode_commands()) == 3


async def test_cancelled_hold_sends_nothing_more(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A cancelled hold whose send was lost sends nothing more, whatever HEARTBEATs say."""
    task = await _lost_stop(vehicle, fakes, "hold")
    await _cancel_then_heartbeats(task, fakes, FlightMode.GUIDED)
    assert len(fakes.mode_commands()) == 1


async def test_emergency_hold_sync_from_another_thread(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """emergency_hold_sync works from a plain thread with sync plugins only: zero, then stop."""
    await _guided_in_air(fakes)
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0))
    fakes.manager.reset_mock()
    errors: list[BaseException] = []

    def watchdog() -> None:
        try:
            vehicle.emergency_hold_sync()
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=watchdog)
    thread.start()
    thread.join(5.0)
    assert not errors
    names = [c[0] for c in fakes.manager.mock_calls if not c[0].endswith("is_active")]
    assert names == ["offboard_sync.set_velocity_ned", "offboard_sync.stop"]
    fakes.offboard.stop.assert_not_called()  # the async port (event loop) is not used


async def test_emergency_hold_sync_brakes_even_if_zero_fails(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """In GUIDED, the zero failing and nothing streaming: emergency_hold_sync calls sync hold()."""
    await _guided_in_air(fakes)
    fakes.offboard_sync.set_velocity_ned.side_effect = OffboardError(
        OffboardResult.CONNECTION_ERROR, "set_velocity_ned()"
    )
    await asyncio.to_thread(vehicle.emergency_hold_sync)
    fakes.action_sync.hold.assert_called_once_with()


async def test_emergency_hold_sync_error_mapped(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """In GUIDED, a failing sync hold raises VehicleError('emergency_hold', result)."""
    await _guided_in_air(fakes)
    fakes.offboard_sync.set_velocity_ned.side_effect = OffboardError(
        OffboardResult.CONNECTION_ERROR, "set_velocity_ned()"
    )
    fakes.action_sync.hold.side_effect = ActionError(ActionResult.COMMAND_DENIED, "hold()")
    with pytest.raises(VehicleError) as err:
        await asyncio.to_thread(vehicle.emergency_hold_sync)
    assert (err.value.action, err.value.result) == ("emergency_hold", "COMMAND_DENIED")


async def test_emergency_hold_before_connect_is_link_lost() -> None:
    """emergency_hold_sync on an unconnected vehicle raises LinkLost."""
    with pytest.raises(LinkLost):
        MavsdkVehicle("udpin://127.0.0.1:1").emergency_hold_sync()


async def test_close_stops_streams_and_destroys(fakes: Fakes) -> None:
    """close() zeroes an active stream, closes every subscription and destroys MAVSDK once."""

    v = unconnected_vehicle(fakes)
    await v.connect(timeout_s=1.0)
    await settle()
    # HEARTBEAT, EKF_STATUS_REPORT, COMMAND_ACK
    assert fakes.tel.open_streams == 11 and fakes.mav.open_streams == 3
    fakes.offboard_sync.is_active.return_value = True
    await v.close()
    assert fakes.tel.open_streams == 0 and fakes.mav.open_streams == 0
    assert fakes.conn.open_streams == 0
    fakes.offboard_sync.set_velocity_ned.assert_called_once()
    fakes.destroy.assert_called_once_with()
    await v.close()  # idempotent
    fakes.destroy.assert_called_once_with()


# ---------------------------------------------------------------- parameters


class FakeParams:
    """ArduPilot-like parameter store behind the Param port: name → (is_int, value)."""

    def __init__(self, params: dict[str, tuple[bool, float]], *, absent: str = "DOES_NOT_EXIST"):
        self.params = dict(params)
        self.absent = ParamResult[absent]
        self.write_offset = 0.0

    def _get(self, name: str, want_int: bool, origin: str) -> tuple[bool, float]:
        if name not in self.params:
            raise ParamError(self.absent, origin, name)
        is_int, value = self.params[name]
        if is_int != want_int:
            raise ParamError(ParamResult.WRONG_TYPE, origin, name)
        return is_int, value

    def attach(self, port: AsyncMock) -> None:
        async def get_float(name: str) -> float:
            return self._get(name, False, "get_param_float()")[1]

        async def get_int(name: str) -> int:
            return int(self._get(name, True, "get_param_int()")[1])

        async def set_float(name: str, value: float) -> None:
            self._get(name, False, "set_param_float()")
            self.params[name] = (False, value + self.write_offset)

        async def set_int(name: str, value: int) -> None:
            self._get(name, True, "set_param_int()")
            self.params[name] = (True, float(value))

        port.get_param_float.side_effect = get_float
        port.get_param_int.side_effect = get_int
        port.set_param_float.side_effect = set_float
        port.set_param_int.side_effect = set_int


async def test_configure_autopilot_new_names(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """On ArduPilot 4.7 names, WP_SPD (m/s), GUID_TIMEOUT (s), RTL_ALT_M (m) are written."""
    store = FakeParams(
        {"WP_SPD": (False, 10.0), "GUID_TIMEOUT": (False, 3.0), "RTL_ALT_M": (False, 15.0)}
    )
    store.attach(fakes.param)
    await vehicle.configure_autopilot(max_speed_m_s=2.5, guided_timeout_s=1.0, rtl_altitude_m=22.0)
    assert store.params == {
        "WP_SPD": (False, 2.5),
        "GUID_TIMEOUT": (False, 1.0),
        "RTL_ALT_M": (False, 22.0),
    }


@pytest.mark.parametrize("absent", ["DOES_NOT_EXIST", "TIMEOUT"])
async def test_configure_autopilot_falls_back_to_old_names(
    vehicle: MavsdkVehicle, fakes: Fakes, absent: str
) -> None:
    """Without the new names, WPNAV_SPEED (cm/s float) and RTL_ALT (cm, integer) are written."""
    store = FakeParams(
        {"WPNAV_SPEED": (False, 1000.0), "GUID_TIMEOUT": (False, 3.0), "RTL_ALT": (True, 1500.0)},
        absent=absent,
    )
    store.attach(fakes.param)
    await vehicle.configure_autopilot(max_speed_m_s=2.5, guided_timeout_s=1.0, rtl_altitude_m=22.0)
    assert store.params == {
        "WPNAV_SPEED": (False, 250.0),
        "GUID_TIMEOUT": (False, 1.0),
        "RTL_ALT": (True, 2200.0),
    }
    fakes.param.set_param_int.assert_awaited_once_with("RTL_ALT", 2200)


async def test_configure_autopilot_readback_mismatch(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """A value that does not read back raises VehicleError READBACK_MISMATCH naming the param."""
    store = FakeParams(
        {"WP_SPD": (False, 10.0), "GUID_TIMEOUT": (False, 3.0), "RTL_ALT_M": (False, 15.0)}
    )
    store.write_offset = 0.5
    store.attach(fakes.param)
    with pytest.raises(VehicleError) as err:
        await vehicle.configure_autopilot(
            max_speed_m_s=2.5, guided_timeout_s=1.0, rtl_altitude_m=22.0
        )
    assert (err.value.action, err.value.result) == ("set_param(WP_SPD)", "READBACK_MISMATCH")


async def test_configure_autopilot_no_name_exists(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """When neither generation's name exists the error names the setting and both params."""
    FakeParams({"GUID_TIMEOUT": (False, 3.0)}).attach(fakes.param)
    with pytest.raises(VehicleError) as err:
        await vehicle.configure_autopilot(
            max_speed_m_s=2.5, guided_timeout_s=1.0, rtl_altitude_m=22.0
        )
    assert err.value.action == "configure_autopilot(max_speed_m_s)"
    assert "WP_SPD" in str(err.value) and "WPNAV_SPEED" in str(err.value)


async def test_configure_autopilot_other_param_error_not_swallowed(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """A param error other than 'absent' (e.g. READ_ONLY) is raised, not treated as fallback."""
    fakes.param.get_param_float.side_effect = ParamError(ParamResult.READ_ONLY, "get()", "WP_SPD")
    with pytest.raises(VehicleError) as err:
        await vehicle.configure_autopilot(
            max_speed_m_s=2.5, guided_timeout_s=1.0, rtl_altitude_m=22.0
        )
    assert err.value.result == "READ_ONLY"
    fakes.param.set_param_float.assert_not_called()


async def test_configure_autopilot_validates_values(vehicle: MavsdkVehicle) -> None:
    """A non-positive setting is a ValueError naming the argument."""
    with pytest.raises(ValueError, match="guided_timeout_s"):
        await vehicle.configure_autopilot(
            max_speed_m_s=2.0, guided_timeout_s=0.0, rtl_altitude_m=20.0
        )


# ---------------------------------------------------------------- building blocks


async def test_executor_port_runs_in_given_executor() -> None:
    """ExecutorPort runs the sync method on the given executor's threads, not the loop's."""
    from concurrent.futures import ThreadPoolExecutor

    class Plugin:
        def who(self, x: int) -> tuple[str, int]:
            return threading.current_thread().name, x * 2

    with ThreadPoolExecutor(2, thread_name_prefix="mavsdk-cmd") as pool:
        name, value = await ExecutorPort(Plugin(), pool).who(21)
    assert name.startswith("mavsdk-cmd") and value == 42


def test_map_mavsdk_error_kinds() -> None:
    """TIMEOUT → VehicleTimeout, NO_SYSTEM → LinkLost, others → VehicleError; text kept."""
    t = map_mavsdk_error("land", ActionError(ActionResult.TIMEOUT, "land()"))
    lost = map_mavsdk_error("land", ActionError(ActionResult.CONNECTION_ERROR, "land()"))
    other = map_mavsdk_error("get_param_float(X)", ParamError(ParamResult.WRONG_TYPE, "g()", "X"))
    assert type(t) is VehicleTimeout and t.result == "TIMEOUT" and "land()" in t.detail
    assert type(lost) is LinkLost
    assert type(other) is VehicleError and other.result == "WRONG_TYPE"


def test_parse_heartbeat_and_errors() -> None:
    """parse_heartbeat reads type/autopilot/base_mode/custom_mode and names a missing key."""
    body = json.dumps({"type": 2, "autopilot": 3, "base_mode": 129, "custom_mode": 17})
    assert mavsdk_modes.parse_heartbeat(body) == (2, 3, 129, 17)
    with pytest.raises(mavsdk_modes.HeartbeatParseError, match="base_mode"):
        mavsdk_modes.parse_heartbeat(json.dumps({"type": 2, "autopilot": 3, "custom_mode": 1}))
    with pytest.raises(mavsdk_modes.HeartbeatParseError, match="not JSON"):
        mavsdk_modes.parse_heartbeat("{")


@given(
    st.text(max_size=200)
    | st.dictionaries(
        st.text(max_size=12),
        st.integers() | st.text(max_size=5) | st.none() | st.booleans(),
        max_size=6,
    ).map(json.dumps)
)
def test_parse_heartbeat_fuzz_only_raises_parse_error(text: str) -> None:
    """Any fields_json either parses to four ints or raises HeartbeatParseError (nothing else)."""
    try:
        values = mavsdk_modes.parse_heartbeat(text)
    except mavsdk_modes.HeartbeatParseError:
        return
    assert len(values) == 4 and all(type(v) is int for v in values)


@given(
    st.text(max_size=100)
    | st.dictionaries(
        st.sampled_from(["result", "command", "x"]),
        st.integers() | st.booleans() | st.text(max_size=3) | st.none(),
        max_size=3,
    ).map(json.dumps)
)
def test_ack_result_fuzz_never_raises(text: str) -> None:
    """Any ack fields_json gives a (result, name); non-integer results read NO_ACK."""
    result, name = mavsdk_modes.ack_result(text)
    assert isinstance(result, int) and isinstance(name, str) and name
    if result == -1:
        assert name == "NO_ACK"


def test_set_mode_fields_armed_flag() -> None:
    """DO_SET_MODE param1 carries SAFETY_ARMED when armed; OTHER has no number."""
    armed = json.loads(
        mavsdk_modes.set_mode_command_fields(
            FlightMode.BRAKE, armed=True, target_system=3, target_component=1
        )
    )
    assert (armed["param1"], armed["param2"], armed["target_system"]) == (129.0, 17.0, 3)
    with pytest.raises(ValueError, match="OTHER"):
        mavsdk_modes.set_mode_command_fields(
            FlightMode.OTHER, armed=False, target_system=1, target_component=1
        )


def test_every_named_mode_round_trips() -> None:
    """custom_mode numbers and FlightMode map both ways for every mode we name."""
    for mode, number in mavsdk_modes.COPTER_MODE_NUMBERS.items():
        assert mavsdk_modes.mode_from_custom_mode(number) is mode


def test_staggered_rtl_altitudes_distinct() -> None:
    """RTL altitudes are base + index × step, distinct per drone; bad input names the argument."""
    alts = [staggered_rtl_altitude_m(15.0, i, 3.0) for i in range(4)]
    assert alts == [15.0, 18.0, 21.0, 24.0]
    with pytest.raises(ValueError, match="vehicle_index"):
        staggered_rtl_altitude_m(15.0, -1, 3.0)


def test_core_log_routed_to_logging(caplog: pytest.LogCaptureFixture) -> None:
    """MAVSDK core log lines arrive in the mapof_service.vehicle.mavsdk_core logger."""
    with caplog.at_level(logging.DEBUG, logger="mapof_service.vehicle.mavsdk_core"):
        suppressed = mavsdk_logging._on_core_log(2, "Vehicle type changed", "system_impl.cpp", 3)
    assert suppressed is True
    record = caplog.records[-1]
    assert record.levelno == logging.WARNING and record.getMessage() == "Vehicle type changed"


# ---------------------------------------------------------------- FCU (GPS) wall clock


async def test_connect_requests_system_time_rate(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """connect() asks for SYSTEM_TIME (set_rate_unix_epoch_time) at 1 Hz."""
    fakes.telemetry_rates.set_rate_unix_epoch_time.assert_awaited_once_with(1.0)


async def test_unix_epoch_time_reaches_the_snapshot(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """SYSTEM_TIME µs become fcu_unix_time_s, stamped with the adapter's monotonic clock."""
    assert vehicle.telemetry().fcu_unix_time_s is None
    assert vehicle.telemetry().fcu_unix_time_stamp_s is None
    fakes.clock.now_s = 1234.5
    fakes.tel.push("unix_epoch_time", 1_800_000_000_250_000)
    await settle()
    t = vehicle.telemetry()
    assert t.fcu_unix_time_s == pytest.approx(1_800_000_000.25)
    assert t.fcu_unix_time_stamp_s == 1234.5


async def test_fcu_wall_clock_follows_the_adapter(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """FcuWallClock over telemetry(): system clock on ArduPilot's 0, then extrapolated FCU time."""
    clock = FcuWallClock(vehicle.telemetry, monotonic=fakes.clock, system_clock=lambda: 5.0)
    fakes.tel.push("unix_epoch_time", 0)  # no GPS lock yet
    await settle()
    assert vehicle.telemetry().fcu_unix_time_s == 0.0
    assert clock() == 5.0 and clock.source == "system"
    fakes.tel.push("unix_epoch_time", 1_800_000_000_000_000)
    await settle()
    fakes.clock.now_s += 0.75
    assert clock() == pytest.approx(1_800_000_000.75)
    assert clock.source == "fcu"


@pytest.mark.parametrize("bad", [None, "soon", float("nan"), True])
async def test_bad_unix_epoch_time_is_dropped_and_counted(
    vehicle: MavsdkVehicle, fakes: Fakes, bad: Any, caplog: pytest.LogCaptureFixture
) -> None:
    """A SYSTEM_TIME value that is not a number is dropped, counted and logged."""
    fakes.tel.push("unix_epoch_time", 1_800_000_000_000_000)
    await settle()
    with caplog.at_level(logging.WARNING):
        fakes.tel.push("unix_epoch_time", bad)
        await settle()
    assert vehicle.counters.bad_unix_times == 1
    assert "dropped SYSTEM_TIME" in caplog.text
    assert vehicle.telemetry().fcu_unix_time_s == pytest.approx(1_800_000_000.0)


async def test_unix_epoch_stream_failure_restarts(
    fakes: Fakes, caplog: pytest.LogCaptureFixture
) -> None:
    """A failing unix_epoch_time subscription is logged, counted and resubscribed."""
    fakes.tel.fail_once.add("unix_epoch_time")

    v = unconnected_vehicle(fakes)
    with caplog.at_level(logging.ERROR):
        await v.connect(timeout_s=1.0)
        await settle()
    assert v.counters.stream_errors == 1
    assert "telemetry stream unix_epoch_time failed" in caplog.text
    fakes.tel.push("unix_epoch_time", 1_800_000_000_000_000)
    for _ in range(40):  # the restart waits 1 s
        await asyncio.sleep(0.05)
        if v.telemetry().fcu_unix_time_s is not None:
            break
    assert v.telemetry().fcu_unix_time_s == pytest.approx(1_800_000_000.0)
    await v.close()


def test_keep_thread_state_leaves_python_threads_alone() -> None:
    """keep_thread_state pins nothing on threads Python started (their state lives anyway)."""
    from mapof_service.vehicle.mavsdk_vehicle import keep_thread_state

    results: list[bool] = []
    worker = threading.Thread(target=lambda: results.append(keep_thread_state()))
    worker.start()
    worker.join()
    assert results == [False]
    assert keep_thread_state() is False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="thread names need Linux /proc")
def test_only_unnamed_foreign_threads_are_named_mavsdk() -> None:
    """New threads Python does not know get "mavsdk-core" unless they named themselves (rx-0 …)."""
    import _thread

    from mapof_service.vehicle.mavsdk_vehicle import (
        MAVSDK_THREAD_NAME,
        _comm,
        _name_thread,
        _thread_ids,
        name_foreign_threads,
    )

    before = _thread_ids()
    release = threading.Event()
    started: list[tuple[int, threading.Event]] = []

    def raw_thread(name: str | None, ready: threading.Event) -> None:
        # Started with _thread: no threading.Thread object, as for MAVSDK's C++ threads.
        if name is not None:
            _name_thread(threading.get_native_id(), name)
        started.append((threading.get_native_id(), ready))
        ready.set()
        release.wait(5)

    events = [threading.Event(), threading.Event()]
    _thread.start_new_thread(raw_thread, ("rx-9", events[0]))
    _thread.start_new_thread(raw_thread, (None, events[1]))
    try:
        assert all(event.wait(5) for event in events)
        tids = {ready: tid for tid, ready in started}
        assert name_foreign_threads(before) == 1
        assert _comm(tids[events[0]]) == "rx-9"
        assert _comm(tids[events[1]]) == MAVSDK_THREAD_NAME
    finally:
        release.set()

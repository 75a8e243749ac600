"""Message fuzzing of the simulator's receive path (no network: bytes go straight to the parser)."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mapof_service.vehicle.sim import CopterSimulator, SimulatorConfig

any_float = st.floats(allow_nan=True, allow_infinity=True, width=32)
small_int = st.integers(0, 255)
int32 = st.integers(-(2**31), 2**31 - 1)
COMMANDS = [16, 20, 21, 22, 115, 176, 178, 179, 192, 400, 410, 511, 512, 520, 31000]

SENDER = mavlink.MAVLink(None, 255, 190)


def pack(message: mavlink.MAVLink_message) -> bytes:
    return bytes(message.pack(SENDER))


def flying_simulator() -> CopterSimulator:
    """A simulator (never started: no socket) that is ready, armed and in the air in GUIDED."""
    sim = CopterSimulator(SimulatorConfig(udp_port=9, ready_after_s=0.0))
    autopilot = sim._autopilot
    autopilot.step(0.01)
    autopilot.set_mode(autopilot.mode.GUIDED)
    autopilot.arm(force=False)
    autopilot.takeoff(3.0)
    for _ in range(300):
        autopilot.step(0.01)
    return sim


def assert_sane(sim: CopterSimulator, speed_limit_m_s: float | None = None) -> None:
    for _ in range(50):
        sim._autopilot.step(0.01)
    snap = sim.snapshot()
    for value in (snap.east_m, snap.north_m, snap.up_m, snap.velocity_east_m_s, snap.heading_deg):
        assert math.isfinite(value)
    assert snap.up_m >= 0.0
    # A speed limit lowered in flight takes effect through the deceleration (as on ArduCopter):
    # the bound is the largest limit in force during the sequence, plus a few per cent for the
    # calibrated model's tracking loop.
    limit = speed_limit_m_s or sim._autopilot.params.value("speed_m_s")
    assert snap.horizontal_speed_m_s <= 1.05 * limit + 0.05
    assert "rx_handler_errors" not in snap.counters  # no handler raised


local_targets = st.builds(
    mavlink.MAVLink_set_position_target_local_ned_message,
    st.integers(0, 2**32 - 1),
    st.sampled_from([0, 1]),
    st.sampled_from([0, 1]),
    st.sampled_from([0, 1, 7, 8, 9, 12, 21]),
    st.integers(0, 0xFFFF),
    *([any_float] * 11),
)
global_targets = st.builds(
    mavlink.MAVLink_set_position_target_global_int_message,
    st.integers(0, 2**32 - 1),
    st.sampled_from([0, 1]),
    st.sampled_from([0, 1]),
    st.sampled_from([0, 3, 5, 6, 10, 11, 1, 4]),
    st.integers(0, 0xFFFF),
    int32,
    int32,
    *([any_float] * 9),
)
command_longs = st.builds(
    mavlink.MAVLink_command_long_message,
    st.sampled_from([0, 1]),
    st.sampled_from([0, 1]),
    st.sampled_from(COMMANDS),
    small_int,
    *([any_float] * 7),
)
command_ints = st.builds(
    mavlink.MAVLink_command_int_message,
    st.sampled_from([0, 1]),
    st.sampled_from([0, 1]),
    st.sampled_from([0, 3, 5, 6, 10, 11, 2]),
    st.sampled_from(COMMANDS),
    st.integers(0, 1),
    st.integers(0, 1),
    *([any_float] * 4),
    int32,
    int32,
    any_float,
)
param_sets = st.builds(
    mavlink.MAVLink_param_set_message,
    st.just(1),
    st.just(1),
    st.sampled_from([b"WPNAV_SPEED", b"WP_SPD", b"RTL_ALT", b"DISARM_DELAY", b"NOPE", b""]),
    any_float,
    st.sampled_from([2, 4, 6, 9]),
)
messages = st.one_of(local_targets, global_targets, command_longs, command_ints, param_sets)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(messages, min_size=1, max_size=6))
def test_any_message_sequence_keeps_the_vehicle_sane(sequence: list[object]) -> None:
    """Random setpoints, commands and PARAM_SETs never raise and never break the limits."""
    sim = flying_simulator()
    largest_limit_m_s = sim._autopilot.params.value("speed_m_s")
    for message in sequence:
        sim._parse(pack(message))  # type: ignore[arg-type]
        largest_limit_m_s = max(largest_limit_m_s, sim._autopilot.params.value("speed_m_s"))
    assert_sane(sim, largest_limit_m_s)


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=1, max_size=300))
def test_garbage_bytes_are_ignored(data: bytes) -> None:
    """Random bytes (and bytes around a valid frame) never raise in the receive path."""
    sim = flying_simulator()
    sim._parse(data)
    valid = mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 5, 0, 0, 0, 0, 0)
    sim._parse(data[:10] + pack(valid) + data[10:])
    assert_sane(sim)


def test_non_finite_setpoint_is_counted_not_flown() -> None:
    """A NaN position setpoint is ignored and counted."""
    sim = flying_simulator()
    nan = float("nan")
    message = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, 0b110111111000, nan, 0, -3, 0, 0, 0, 0, 0, 0, 0, 0
    )
    sim._parse(pack(message))
    assert sim.snapshot().counters["setpoints_non_finite"] == 1
    assert_sane(sim)


def test_messages_for_another_system_are_ignored() -> None:
    """A command addressed to system 7 is not executed by system 1."""
    sim = flying_simulator()
    land = mavlink.MAVLink_command_long_message(7, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0)
    sim._parse(pack(land))
    snap = sim.snapshot()
    assert snap.mode == "GUIDED"
    assert snap.counters["rx_other_system"] == 1


def test_invalid_lat_lon_and_infinite_altitude_are_refused() -> None:
    """Out-of-range lat/lon setpoints are ignored and DO_REPOSITION to them is DENIED."""
    sim = flying_simulator()
    bad = mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 6, 0b110111111000, 2_000_000_000, 0, 3.0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    sim._parse(pack(bad))
    assert sim.snapshot().counters["setpoints_bad_latlon"] == 1
    for lat_e7, z in ((2_000_000_000, 3.0), (473977420, float("inf"))):
        reposition = mavlink.MAVLink_command_int_message(
            1, 1, 0, 192, 0, 0, -1, 1, 0, 0, lat_e7, 85455940, z
        )
        sim._parse(pack(reposition))
    snap = sim.snapshot()
    assert snap.counters["commands_refused"] == 2
    assert snap.guided_target is not None and snap.guided_target.up_m == 3.0
    assert_sane(sim)

"""The SITL link capture's MAVLink parsing and the report's verdict on who went quiet."""

from __future__ import annotations

import pytest

from benchmarks.sitl_link_capture import MSG_GLOBAL_POSITION_INT, MSG_HEARTBEAT, mavlink_messages
from benchmarks.sitl_link_report import loss_cause

mavutil = pytest.importorskip("pymavlink.mavutil")


def _packets() -> bytes:
    """A GLOBAL_POSITION_INT (MAVLink 2) and a HEARTBEAT (MAVLink 1) in one datagram."""
    v2 = mavutil.mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    v2.WIRE_PROTOCOL_VERSION = "2.0"
    position = v2.global_position_int_encode(123456, 473977420, 85455940, 493000, 5000, 0, 0, 0, 0)
    v1 = mavutil.mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    heartbeat = v1.heartbeat_encode(2, 3, 81, 4, 3)
    return bytes(position.pack(v2)) + bytes(heartbeat.pack(v1))


def test_capture_parses_every_mavlink_packet_of_a_datagram() -> None:
    """Both packets come out with sysid, compid, msgid; time_boot_ms leads the position."""
    messages = mavlink_messages(_packets())
    assert [(s, c, m) for s, c, m, _ in messages] == [
        (3, 1, MSG_GLOBAL_POSITION_INT),
        (3, 1, MSG_HEARTBEAT),
    ]
    body = messages[0][3]
    assert int.from_bytes(body[:4], "little") == 123456


def _stream(gap_at_s: float, gap_s: float, fcu_gap_s: float) -> tuple[list[float], list[float]]:
    """Positions every 50 ms, with one gap of ``gap_s`` (SITL's clock moving ``fcu_gap_s``)."""
    wall, boot = [0.0], [100.0]
    while wall[-1] < 3.0:
        if abs(wall[-1] - gap_at_s) < 0.025:
            wall.append(wall[-1] + gap_s)
            boot.append(boot[-1] + fcu_gap_s)
        else:
            wall.append(wall[-1] + 0.05)
            boot.append(boot[-1] + 0.05)
    return wall, boot


@pytest.mark.parametrize(
    ("gap_s", "fcu_gap_s", "cause"),
    [(0.05, 0.05, "service late"), (0.6, 0.05, "SITL stalled"), (0.6, 0.6, "SITL silent")],
)
def test_a_declared_loss_is_blamed_on_whoever_went_quiet(
    gap_s: float, fcu_gap_s: float, cause: str
) -> None:
    """Positions on time = the service was late; a gap = SITL, stalled if its clock fell behind."""
    wall, boot = _stream(1.5, gap_s, fcu_gap_s)
    declared_at = 1.5 + max(gap_s, 0.3) - 0.01
    verdict = loss_cause(wall, boot, declared_at, 0.25)
    assert verdict["cause"] == cause

"""`mapof-gcs status`: the columns taken from the status key (counters and ages)."""

from __future__ import annotations

from peers.gcs import format_status
from peers.peer_table import PeerEntry
from peers.wire import MissionState, UavState, UavStatus


def _state(uav_id: str) -> UavState:
    return UavState(
        fleet="test", uav_id=uav_id, seq=1, stamp_s=1.0, boot_id="b1", lat_deg=47.0,
        lon_deg=8.0, alt_amsl_m=500.0, alt_rel_m=2.0, velocity_north_m_s=0.0,
        velocity_east_m_s=0.0, velocity_down_m_s=0.0, heading_deg=0.0,
        state=MissionState.HOLDING, armed=True, radius_m=0.5, max_speed_m_s=2.0,
        tick_rate_hz=20.0, period_error_p99_ms=1.0,
    )


def test_status_table_has_counter_and_age_columns_from_the_status_key() -> None:
    """rx, ok, refused (every cmd_rejected_*), oldest peer age and status age per drone."""
    entries = [PeerEntry(_state(u), 0.0, 0.1, False, False, 0.5) for u in ("uav1", "uav2")]
    status = UavStatus(
        fleet="test", uav_id="uav1", boot_id="b1", seq=3, state=MissionState.HOLDING,
        counters={"state_received": 412, "table_accepted": 409, "cmd_rejected_replay": 2,
                  "cmd_rejected_expired": 1},
        peer_ages_s={"uav2": 0.04, "uav3": 1.25},
    )
    text = format_status(entries, {"uav1", "uav2"}, {"uav1": status}, (), {"uav1": 0.37})
    header, row1, row2 = text.splitlines()[:3]
    columns = header.split()
    assert columns[-6:] == ["rx", "ok", "refused", "peer_age_s", "status_age_s", "link"]
    values = row1.split()
    assert values[columns.index("rx")] == "412"
    assert values[columns.index("ok")] == "409"
    assert values[columns.index("refused")] == "3"
    assert values[columns.index("peer_age_s")] == "1.25"
    assert values[columns.index("status_age_s")] == "0.37"
    assert row2.split()[columns.index("rx")] == "-"  # no status from uav2 yet

"""PeerTable: ordering, restarts, staleness, loss and forgetting (pure, no Zenoh)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from peers.peer_table import PeerTable
from peers.testing import make_state
from peers.wire import MissionState


def _table() -> PeerTable:
    return PeerTable("f", "me", stale_after_s=0.5, forget_after_s=10.0)


def test_latest_state_is_kept_per_peer() -> None:
    """A newer seq from the same boot replaces the older state."""
    table = _table()
    assert table.update(make_state("f", "a", seq=1, boot_id="b"), 0.0)
    assert table.update(make_state("f", "a", seq=2, boot_id="b"), 0.1)
    (entry,) = table.entries(0.1)
    assert entry.state.seq == 2 and entry.age_s == 0.0


def test_duplicate_and_out_of_order_are_dropped_and_counted() -> None:
    """Same seq again, or a lower one, is dropped with its own counter."""
    table = _table()
    table.update(make_state("f", "a", seq=5, boot_id="b"), 0.0)
    assert not table.update(make_state("f", "a", seq=5, boot_id="b"), 0.1)
    assert not table.update(make_state("f", "a", seq=3, boot_id="b"), 0.1)
    assert table.counters["duplicate"] == 1
    assert table.counters["out_of_order"] == 1
    assert table.entries(0.1)[0].state.seq == 5


def test_restart_with_new_boot_id_is_accepted_even_with_lower_seq() -> None:
    """A restarted sender (token gone, new boot_id, seq reset) is recognised, not a replay."""
    table = _table()
    table.update(make_state("f", "a", seq=900, boot_id="old"), 0.0)
    table.mark_lost("a", 0.1)
    table.mark_alive("a")
    assert table.update(make_state("f", "a", seq=0, boot_id="new"), 0.2)
    assert table.counters["restart"] == 1
    assert table.entries(0.2)[0].state.boot_id == "new"


def test_late_message_from_previous_boot_is_dropped() -> None:
    """After a restart, a late message of the old boot cannot overwrite the new state."""
    table = _table()
    table.update(make_state("f", "a", seq=900, boot_id="old"), 0.0)
    table.mark_lost("a", 0.1)
    table.mark_alive("a")
    table.update(make_state("f", "a", seq=0, boot_id="new"), 0.2)
    assert not table.update(make_state("f", "a", seq=901, boot_id="old"), 0.3)
    assert table.counters["retired_boot"] == 1
    assert table.entries(0.3)[0].state.boot_id == "new"


def test_other_fleet_and_self_are_dropped_and_counted() -> None:
    """States of another fleet or of this drone itself never enter the table."""
    table = _table()
    assert not table.update(make_state("g", "a"), 0.0)
    assert not table.update(make_state("f", "me"), 0.0)
    assert len(table) == 0
    assert table.counters["other_fleet"] == 1 and table.counters["self"] == 1


def test_stale_peer_stays_an_obstacle_with_radius_grown_by_max_speed_times_age() -> None:
    """Past stale_after_s the peer is stale, at its last position, radius + max speed x age."""
    table = _table()
    table.update(make_state("f", "a", radius_m=1.0, max_speed_m_s=4.0), 10.0)
    fresh = table.entries(10.4)[0]
    assert not fresh.stale and fresh.obstacle_radius_m == 1.0
    stale = table.entries(12.0)[0]
    assert stale.stale and not stale.lost
    assert stale.obstacle_radius_m == pytest.approx(1.0 + 4.0 * 2.0)
    assert stale.state.lat_deg == fresh.state.lat_deg


def test_peer_is_forgotten_after_forget_time_and_counted() -> None:
    """A peer silent for longer than forget_after_s is removed."""
    table = _table()
    table.update(make_state("f", "a"), 0.0)
    assert table.entries(9.9)
    assert table.entries(10.1) == []
    assert table.counters["forgotten"] == 1


def test_mark_lost_is_immediate_and_peer_stays_an_obstacle() -> None:
    """A liveliness DELETE marks the peer lost (and stale) at once; it is still listed."""
    table = _table()
    table.update(make_state("f", "a", radius_m=2.0, max_speed_m_s=5.0), 0.0)
    table.mark_lost("a", 0.05)
    (entry,) = table.entries(0.1)
    assert entry.lost and entry.stale
    assert entry.obstacle_radius_m == pytest.approx(2.0 + 5.0 * 0.1)
    assert table.counters["lost"] == 1


def test_trailing_state_after_the_delete_keeps_the_peer_lost() -> None:
    """A same-boot state processed just after the DELETE updates the position but stays lost."""
    table = _table()
    table.update(make_state("f", "a", seq=1, boot_id="b"), 0.0)
    table.mark_lost("a", 0.30)
    assert table.update(make_state("f", "a", seq=2, boot_id="b", lat_deg=1.0), 0.29)
    assert table.update(make_state("f", "a", seq=3, boot_id="b", lat_deg=2.0), 0.30 + 0.9)
    (entry,) = table.entries(1.2)
    assert entry.lost and entry.stale and entry.state.lat_deg == 2.0
    assert table.counters["state_while_lost"] == 2 and table.counters["found"] == 0


def test_lost_peer_that_keeps_publishing_past_the_window_is_found() -> None:
    """Same-boot states received after the trailing window clear the lost flag."""
    table = _table()
    table.update(make_state("f", "a", seq=1, boot_id="b"), 0.0)
    table.mark_lost("a", 0.2)
    later_s = 0.2 + PeerTable.TRAILING_STATE_WINDOW_S + 0.01
    table.update(make_state("f", "a", seq=2, boot_id="b"), later_s)
    assert not table.entries(1.3)[0].lost
    assert table.counters["found"] == 1


def test_lost_peer_restarting_is_adopted_once_its_token_is_back() -> None:
    """A new boot right after the DELETE waits for the token (dropped); then it is adopted."""
    table = _table()
    table.update(make_state("f", "a", seq=9, boot_id="old"), 0.0)
    table.mark_lost("a", 0.2)
    assert not table.update(make_state("f", "a", seq=1, boot_id="new"), 0.25)
    assert table.entries(0.25)[0].lost and table.counters["boot_unproven"] == 1
    table.mark_alive("a")
    assert table.update(make_state("f", "a", seq=2, boot_id="new"), 0.3)
    (entry,) = table.entries(0.3)
    assert not entry.lost and entry.state.boot_id == "new"


def test_liveliness_token_back_clears_lost() -> None:
    """mark_alive (the token reappeared) clears lost; on an unknown or live peer it is a no-op."""
    table = _table()
    table.update(make_state("f", "a"), 0.0)
    table.mark_alive("a")
    table.mark_alive("ghost")
    assert table.counters["found"] == 0
    table.mark_lost("a", 0.1)
    table.mark_alive("a")
    assert not table.entries(0.2)[0].lost
    assert table.counters["found"] == 1


def test_mark_lost_of_unknown_peer_is_counted() -> None:
    """Losing a peer never seen is counted, not an error."""
    table = _table()
    table.mark_lost("ghost", 0.0)
    assert table.counters["lost_unknown"] == 1


def test_invalid_timing_parameters_are_refused() -> None:
    """forget_after_s must exceed stale_after_s (error names both)."""
    with pytest.raises(ValueError, match="forget_after_s"):
        PeerTable("f", "me", stale_after_s=1.0, forget_after_s=0.5)


@given(st.lists(st.tuples(st.sampled_from(["b1", "b2", "b3"]), st.integers(0, 20)), max_size=60))
def test_accepted_seq_never_decreases_within_a_boot(messages: list[tuple[str, int]]) -> None:
    """Whatever the arrival order, within one boot the kept seq only increases; all counted."""
    table = _table()
    kept: dict[str, int] = {}
    for index, (boot_id, seq) in enumerate(messages):
        table.mark_lost("a", float(index) * 0.01)  # every boot change has its evidence here
        table.mark_alive("a")
        table.update(make_state("f", "a", seq=seq, boot_id=boot_id), float(index) * 0.01)
        entry = table.entries(float(index) * 0.01)[0]
        if entry.state.boot_id in kept:
            assert entry.state.seq >= kept[entry.state.boot_id]
        kept[entry.state.boot_id] = entry.state.seq
    counters = table.counters
    dropped = sum(
        counters[k] for k in ("duplicate", "out_of_order", "retired_boot", "boot_unproven")
    )
    assert counters["accepted"] + dropped == len(messages)


def test_new_boot_without_token_evidence_is_dropped_and_the_real_boot_kept() -> None:
    """A forged state with a new boot_id while the peer's token never went away changes nothing."""
    table = _table()
    table.update(make_state("f", "a", seq=5, boot_id="real", lat_deg=10.0), 0.0)
    assert not table.update(make_state("f", "a", seq=0, boot_id="forged", lat_deg=20.0), 0.1)
    assert table.update(make_state("f", "a", seq=6, boot_id="real", lat_deg=10.5), 0.2)
    (entry,) = table.entries(0.2)
    assert entry.state.boot_id == "real" and entry.state.lat_deg == 10.5
    assert table.counters["boot_unproven"] == 1 and table.counters["retired_boot"] == 0


def test_a_peer_back_from_radio_loss_spends_the_evidence() -> None:
    """Token gone and back, then a state of the old boot: a forged new boot is refused after."""
    table = _table()
    table.update(make_state("f", "a", seq=5, boot_id="real", lat_deg=10.0), 0.0)
    table.mark_lost("a", 1.0)
    table.mark_alive("a")
    assert table.update(make_state("f", "a", seq=6, boot_id="real", lat_deg=10.0), 1.5)
    assert not table.update(make_state("f", "a", seq=0, boot_id="forged", lat_deg=20.0), 1.6)
    assert table.entries(1.6)[0].state.boot_id == "real"


def test_token_gone_without_coming_back_is_not_evidence() -> None:
    """While the token is deleted (out of range), a new boot id is refused."""
    table = _table()
    table.update(make_state("f", "a", seq=5, boot_id="real"), 0.0)
    table.mark_lost("a", 1.0)
    assert not table.update(make_state("f", "a", seq=0, boot_id="forged"), 2.0)
    assert table.entries(2.0)[0].state.boot_id == "real"


def test_token_cycle_is_the_evidence_a_new_boot_needs_once() -> None:
    """After the token went away and came back one new boot is adopted; a second needs new proof."""
    table = _table()
    table.update(make_state("f", "a", seq=5, boot_id="one"), 0.0)
    table.mark_lost("a", 0.1)
    table.mark_alive("a")
    assert table.update(make_state("f", "a", seq=0, boot_id="two"), 0.3)
    assert not table.update(make_state("f", "a", seq=0, boot_id="three"), 0.4)
    assert table.counters["restart"] == 1 and table.counters["boot_unproven"] == 1


def test_stale_radius_grows_with_the_fleet_speed_when_the_peer_claims_less() -> None:
    """A peer claiming max_speed 0 still grows at the fleet's configured maximum speed."""
    table = PeerTable("f", "me", stale_after_s=0.5, forget_after_s=10.0, fleet_max_speed_m_s=3.0)
    table.update(make_state("f", "a", radius_m=1.0, max_speed_m_s=0.0), 0.0)
    assert table.entries(2.0)[0].obstacle_radius_m == pytest.approx(1.0 + 3.0 * 2.0)


def test_airborne_orphan_is_never_forgotten_and_its_radius_is_bounded() -> None:
    """A peer lost while avoiding stays an obstacle; radius stops at radius + post-loss travel."""
    table = PeerTable("f", "me", stale_after_s=0.5, forget_after_s=10.0,
                      fleet_max_speed_m_s=2.0, post_loss_travel_m=4.0)
    table.update(
        make_state("f", "a", radius_m=1.0, max_speed_m_s=0.5, state=MissionState.AVOIDING), 0.0
    )
    table.mark_lost("a", 0.1)
    (early,) = table.entries(1.0)
    assert early.orphan and early.obstacle_radius_m == pytest.approx(1.0 + 2.0)
    (late,) = table.entries(600.0)
    assert late.orphan and late.obstacle_radius_m == pytest.approx(1.0 + 4.0)
    assert table.counters["forgotten"] == 0


def test_orphan_returning_home_keeps_growing_and_is_kept() -> None:
    """A peer lost while in RTL is kept and grows without the hover bound (it flies on)."""
    table = PeerTable("f", "me", fleet_max_speed_m_s=2.0, post_loss_travel_m=4.0)
    table.update(make_state("f", "a", radius_m=1.0, max_speed_m_s=0.5,
                                 state=MissionState.RETURNING), 0.0)
    (entry,) = table.entries(100.0)
    assert entry.orphan and entry.obstacle_radius_m == pytest.approx(1.0 + 2.0 * 100.0)


def test_landed_state_clears_the_orphan_and_forget_removes_one() -> None:
    """Only a landed state (then the normal forget) or forget() clears an orphan."""
    table = _table()
    table.update(make_state("f", "a", seq=1, boot_id="b", state=MissionState.HOLDING), 0.0)
    table.update(make_state("f", "b", seq=1, boot_id="c", state=MissionState.HOLDING), 0.0)
    table.update(make_state("f", "a", seq=2, boot_id="b", state=MissionState.LANDED), 0.5)
    assert [e.uav_id for e in table.entries(20.0)] == ["b"]
    assert table.forget("b") and not table.forget("b")
    assert table.entries(20.0) == []
    assert table.counters["forgotten_by_command"] == 1


def test_unparsable_states_keep_the_last_position_and_the_peer() -> None:
    """States that cannot be parsed leave the last position (stale) and keep the peer listed."""
    table = _table()
    table.update(make_state("f", "a", lat_deg=1.0, state=MissionState.READY), 0.0)
    for tick in range(1, 40):
        assert table.mark_unparsable("a", tick * 0.5)
    (entry,) = table.entries(19.6)
    assert entry.unparsable and entry.stale and entry.state.lat_deg == 1.0
    assert not table.mark_unparsable("ghost", 1.0)
    assert table.counters["unparsable"] == 39 and table.counters["unparsable_unknown"] == 1
    assert table.entries(40.0) == []  # silence for forget_after_s: forgotten (it was on the ground)

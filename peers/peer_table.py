"""The latest state of every other drone, with ages on the receiver's monotonic clock.

Pure (no Zenoh, no I/O): the bus feeds it, the mission service reads it.

Ordering and restarts: within one ``boot_id`` a message is accepted only if its ``seq`` is higher
than the last accepted one (duplicates and out-of-order messages are dropped and counted). A new
``boot_id`` is a sender restart: accepted, counted, and the old boot id is retired so a late
message from the previous process cannot overwrite the new one.

Restart evidence: a state with a *new* ``boot_id`` is accepted only when the peer's liveliness
token went away (:meth:`PeerTable.mark_lost`) and came back (:meth:`PeerTable.mark_alive`) since
the current boot was adopted, and no state of the current boot arrived after it came back: a
real restart closes the old Zenoh session, whose token Zenoh deletes (FIN: ~3 ms; power loss: the
lease), and the new process declares it again before it publishes. A forged state with a
made-up boot id is dropped (``boot_unproven``), so it can neither retire the real boot nor move
the obstacle -- also not while the real peer is out of radio range, nor after it came back.

Staleness ("never fly blind toward a vanished peer"): ages are ``now_s - received_at_s`` on the
*receiver's* monotonic clock (sender stamps are never compared across hosts). A peer older than
``stale_after_s`` (or lost: its liveliness token went away) stays an obstacle at its last position
with its radius grown by ``speed x age_s`` -- the farthest it can have moved since -- where speed
is the larger of the fleet's configured ``fleet_max_speed_m_s`` and the speed the peer claimed
(a forger or a bug claiming 0 cannot shrink it), until ``forget_after_s``, when it is removed.

Orphans (a drone whose service died in the air): a stale peer whose last state was airborne
(:data:`AIRBORNE_STATES`) is never forgotten. If that state was one in which its own service flew
it in GUIDED (:data:`HOVER_ON_LOSS_STATES`), the FCU stops it within the documented post-loss
travel (velocity targets expire after GUID_TIMEOUT, a position target is at most one look-ahead
ahead), so its radius grows only up to ``radius_m + post_loss_travel_m``. Only a state saying it
landed (or any state that is not airborne) or :meth:`PeerTable.forget` (the signed ``forget_peer``
command) clears it.

Unparsable states (e.g. a newer schema): :meth:`PeerTable.mark_unparsable` keeps the last known
position an obstacle (stale, growing), and the peer is not forgotten while such states keep
arriving; the entry says ``unparsable`` so the service and the GCS can alert.

Lost is cleared by the peer's liveliness token coming back (:meth:`PeerTable.mark_alive`), by an
adopted sender restart (a new ``boot_id``, see above), or by a state of the same boot received
more than ``TRAILING_STATE_WINDOW_S`` after the DELETE. States and liveliness travel on
different paths (priorities, queues), so a state published just before the token was undeclared
can be processed after the DELETE: it must not resurrect a dead peer.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass, field

from peers.wire import MissionState, UavState

_log = logging.getLogger(__name__)

#: Mission states in which a drone may be flying (a peer lost in one of them is an orphan).
AIRBORNE_STATES = frozenset({
    MissionState.TAKEOFF, MissionState.AVOIDING, MissionState.ARRIVED, MissionState.HOLDING,
    MissionState.LANDING, MissionState.RETURNING, MissionState.STOOD_DOWN, MissionState.FAILSAFE,
})
#: Airborne states in which the peer's own service flies it in GUIDED (or holds it): when the
#: service dies the FCU stops it within the post-loss travel (docs/service.md).
HOVER_ON_LOSS_STATES = frozenset({
    MissionState.TAKEOFF, MissionState.AVOIDING, MissionState.ARRIVED, MissionState.HOLDING,
})

#: Retired boot ids remembered per peer.
_RETIRED_BOOTS_KEPT = 8


@dataclass(frozen=True, slots=True)
class PeerEntry:
    """One peer as seen at ``now_s`` (see :meth:`PeerTable.entries`)."""

    state: UavState
    received_at_s: float
    """Receiver monotonic time the state arrived, s."""
    age_s: float
    """``now_s - received_at_s``, s."""
    stale: bool
    """Older than ``stale_after_s``, or lost."""
    lost: bool
    """Its liveliness token was deleted (cleared when the token returns, the sender restarts, or
    it keeps publishing past the trailing-state window)."""
    obstacle_radius_m: float
    """Radius to avoid around the last position: own radius, + max speed x age if stale (capped
    at the post-loss travel for an orphan that hovers)."""
    orphan: bool = False
    """Stale (or lost) while its last state was airborne: kept until it reports landed or a
    ``forget_peer`` command clears it."""
    unparsable: bool = False
    """States arrive for it that this drone cannot parse (newer schema?): position is the last
    known one."""

    @property
    def uav_id(self) -> str:
        """The peer's drone id."""
        return self.state.uav_id


@dataclass(slots=True)
class _Peer:
    state: UavState
    received_at_s: float
    lost: bool = False
    lost_at_s: float = 0.0
    token_gone: bool = False
    """A liveliness DELETE was seen since the current boot was adopted (restart evidence)."""
    token_back: bool = False
    """...and the token came back since (a new session declared it): a new boot may be adopted
    until a state of the current boot shows the peer simply resumed."""
    unparsable_at_s: float | None = None
    retired_boots: deque[str] = field(default_factory=lambda: deque(maxlen=_RETIRED_BOOTS_KEPT))


class PeerTable:
    """Latest :class:`UavState` per peer of one fleet, with drop counters."""

    #: Counter names, always present in :attr:`counters`.
    COUNTER_NAMES = (
        "accepted",
        "new_peer",
        "restart",
        "duplicate",
        "out_of_order",
        "retired_boot",
        "other_fleet",
        "self",
        "lost",
        "lost_unknown",
        "found",
        "state_while_lost",
        "forgotten",
        "forgotten_by_command",
        "boot_unproven",
        "unparsable",
        "unparsable_unknown",
    )

    #: After a liveliness DELETE, states of the same boot received within this window are taken
    #: as trailing (sent before the token went away) and leave the peer lost, s.
    TRAILING_STATE_WINDOW_S = 1.0

    def __init__(
        self,
        fleet: str,
        self_id: str | None,
        *,
        stale_after_s: float = 0.5,
        forget_after_s: float = 10.0,
        fleet_max_speed_m_s: float = 0.0,
        post_loss_travel_m: float = 10.0,
    ) -> None:
        if not stale_after_s > 0.0:
            raise ValueError(f"stale_after_s={stale_after_s!r} must be > 0")
        if not forget_after_s > stale_after_s:
            raise ValueError(
                f"forget_after_s={forget_after_s!r} must be > stale_after_s={stale_after_s!r}"
            )
        if not fleet_max_speed_m_s >= 0.0:
            raise ValueError(f"fleet_max_speed_m_s={fleet_max_speed_m_s!r} must be >= 0")
        if not post_loss_travel_m >= 0.0:
            raise ValueError(f"post_loss_travel_m={post_loss_travel_m!r} must be >= 0")
        self.fleet = fleet
        self.self_id = self_id
        self.fleet_max_speed_m_s = fleet_max_speed_m_s
        """Largest speed any drone of the fleet is configured for, m/s (grows stale radii)."""
        self.post_loss_travel_m = post_loss_travel_m
        """Farthest a hovering orphan can have moved after its service died, m."""
        self._last_unproven_log_s: dict[str, float] = {}
        self.stale_after_s = stale_after_s
        self.forget_after_s = forget_after_s
        self._peers: dict[str, _Peer] = {}
        self._counters: Counter[str] = Counter({name: 0 for name in self.COUNTER_NAMES})

    @property
    def counters(self) -> dict[str, int]:
        """A copy of the counters (accepted, new_peer, restart and every drop reason)."""
        return dict(self._counters)

    def _drop(self, reason: str, state: UavState) -> bool:
        self._counters[reason] += 1
        _log.debug(
            "peer table dropped %s from %s (boot %s seq %d)",
            reason, state.uav_id, state.boot_id, state.seq,
        )
        return False

    def update(self, state: UavState, received_at_s: float) -> bool:
        """Record ``state`` received at monotonic ``received_at_s``; ``False`` if dropped."""
        if state.fleet != self.fleet:
            return self._drop("other_fleet", state)
        if state.uav_id == self.self_id:
            return self._drop("self", state)
        peer = self._peers.get(state.uav_id)
        if peer is None:
            self._peers[state.uav_id] = _Peer(state, received_at_s)
            self._counters["new_peer"] += 1
            self._counters["accepted"] += 1
            _log.info("new peer %s (boot %s)", state.uav_id, state.boot_id)
            return True
        if state.boot_id != peer.state.boot_id:
            if state.boot_id in peer.retired_boots:
                return self._drop("retired_boot", state)
            if not (peer.token_gone and peer.token_back):
                self._warn_unproven(state, received_at_s)
                return self._drop("boot_unproven", state)
            peer.token_gone = peer.token_back = False
            peer.retired_boots.append(peer.state.boot_id)
            self._counters["restart"] += 1
            _log.info(
                "peer %s restarted (boot %s -> %s)", state.uav_id, peer.state.boot_id, state.boot_id
            )
        elif state.seq == peer.state.seq:
            return self._drop("duplicate", state)
        elif state.seq < peer.state.seq:
            return self._drop("out_of_order", state)
        elif peer.token_back:
            # The same boot after its token came back: it only lost its link; the evidence a
            # restart would need is spent (a forger cannot use the window any more).
            peer.token_gone = peer.token_back = False
        if peer.lost:
            new_boot = state.boot_id != peer.state.boot_id
            if new_boot or received_at_s - peer.lost_at_s > self.TRAILING_STATE_WINDOW_S:
                self._found(peer, state.uav_id, "restarted" if new_boot else "publishing again")
            else:
                # Sent before the token went away, processed after the DELETE: keep its position,
                # keep the peer lost.
                self._counters["state_while_lost"] += 1
        peer.state = state
        peer.received_at_s = received_at_s
        self._counters["accepted"] += 1
        return True

    def _warn_unproven(self, state: UavState, now_s: float) -> None:
        last = self._last_unproven_log_s.get(state.uav_id)
        if last is None or now_s - last >= 5.0:
            self._last_unproven_log_s[state.uav_id] = now_s
            _log.warning(
                "state for %s with a new boot %s without its liveliness token going away and "
                "coming back: dropped (forged, or a restart's first state ahead of its token; "
                "counted as boot_unproven)",
                state.uav_id, state.boot_id,
            )

    def _found(self, peer: _Peer, uav_id: str, why: str) -> None:
        peer.lost = False
        self._counters["found"] += 1
        _log.info("peer %s found again (%s)", uav_id, why)

    def mark_lost(self, uav_id: str, now_s: float) -> None:
        """Mark a peer lost at monotonic ``now_s`` (its liveliness token was deleted).

        It stays an obstacle; states of the same boot received up to
        :attr:`TRAILING_STATE_WINDOW_S` after ``now_s`` do not clear the flag.
        """
        peer = self._peers.get(uav_id)
        if peer is None:
            self._counters["lost_unknown"] += 1
            return
        peer.token_gone = True
        if not peer.lost:
            peer.lost = True
            peer.lost_at_s = now_s
            self._counters["lost"] += 1
            _log.warning("peer %s lost (liveliness token deleted)", uav_id)

    def mark_alive(self, uav_id: str) -> None:
        """Clear a peer's lost flag: its liveliness token is present (again)."""
        peer = self._peers.get(uav_id)
        if peer is not None and peer.token_gone:
            peer.token_back = True
        if peer is not None and peer.lost:
            self._found(peer, uav_id, "liveliness token present")

    def mark_unparsable(self, uav_id: str, now_s: float) -> bool:
        """A state for ``uav_id`` arrived that could not be parsed; ``False`` if it is unknown.

        The last known position stays (stale, growing) and the peer is not forgotten while such
        states keep arriving.
        """
        peer = self._peers.get(uav_id)
        if peer is None:
            self._counters["unparsable_unknown"] += 1
            return False
        self._counters["unparsable"] += 1
        peer.unparsable_at_s = now_s
        return True

    def forget(self, uav_id: str) -> bool:
        """Remove ``uav_id`` now (the signed ``forget_peer`` command); ``False`` if unknown."""
        if self._peers.pop(uav_id, None) is None:
            return False
        self._counters["forgotten_by_command"] += 1
        _log.warning("peer %s forgotten by command", uav_id)
        return True

    def _is_orphan(self, peer: _Peer, now_s: float) -> bool:
        stale = peer.lost or now_s - peer.received_at_s > self.stale_after_s
        return stale and peer.state.state in AIRBORNE_STATES

    def _unparsable(self, peer: _Peer) -> bool:
        return peer.unparsable_at_s is not None and peer.unparsable_at_s >= peer.received_at_s

    def _expired(self, peer: _Peer, now_s: float) -> bool:
        if now_s - peer.received_at_s <= self.forget_after_s or self._is_orphan(peer, now_s):
            return False
        return not (
            self._unparsable(peer)
            and peer.unparsable_at_s is not None
            and now_s - peer.unparsable_at_s <= self.forget_after_s
        )

    def forget_expired(self, now_s: float) -> list[str]:
        """Remove peers older than ``forget_after_s`` (never an orphan); return their ids."""
        gone = [uav_id for uav_id, peer in self._peers.items() if self._expired(peer, now_s)]
        for uav_id in gone:
            del self._peers[uav_id]
            self._counters["forgotten"] += 1
            _log.warning("peer %s forgotten (no state for > %.1f s)", uav_id, self.forget_after_s)
        return gone

    def entries(self, now_s: float) -> list[PeerEntry]:
        """Every remembered peer at monotonic ``now_s``, sorted by id (forgets expired ones)."""
        self.forget_expired(now_s)
        out = []
        for uav_id in sorted(self._peers):
            peer = self._peers[uav_id]
            age_s = max(0.0, now_s - peer.received_at_s)
            stale = peer.lost or age_s > self.stale_after_s
            orphan = self._is_orphan(peer, now_s)
            radius_m = peer.state.radius_m
            if stale:
                travel_m = max(peer.state.max_speed_m_s, self.fleet_max_speed_m_s) * age_s
                if orphan and peer.state.state in HOVER_ON_LOSS_STATES:
                    travel_m = min(travel_m, self.post_loss_travel_m)
                radius_m += travel_m
            out.append(
                PeerEntry(
                    peer.state, peer.received_at_s, age_s, stale, peer.lost, radius_m,
                    orphan=orphan, unparsable=self._unparsable(peer),
                )
            )
        return out

    def get(self, uav_id: str, now_s: float) -> PeerEntry | None:
        """One peer's entry at ``now_s``, or ``None`` if unknown (or forgotten)."""
        for entry in self.entries(now_s):
            if entry.uav_id == uav_id:
                return entry
        return None

    def __len__(self) -> int:
        return len(self._peers)

    def __contains__(self, uav_id: object) -> bool:
        return uav_id in self._peers

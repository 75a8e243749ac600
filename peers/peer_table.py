"""The latest state of every other drone, with ages on the receiver's monotonic clock.

Pure (no Zenoh, no I/O): the bus feeds it, the mission service reads it.

Ordering and restarts: within one ``boot_id`` a message is accepted only if its ``seq`` is higher
than the last accepted one (duplicates and out-of-order messages are dropped and counted). A new
``boot_id`` is a sender restart: accepted, counted, and the old boot id is retired so a late
message from the previous process cannot overwrite the new one.

Staleness ("never fly blind toward a vanished peer"): ages are ``now_s - received_at_s`` on the
*receiver's* monotonic clock (sender stamps are never compared across hosts). A peer older than
``stale_after_s`` (or lost: its liveliness token went away) stays an obstacle at its last position
with its radius grown by ``max_speed_m_s * age_s`` -- the farthest it can have moved since -- until
``forget_after_s``, when it is removed.

Lost is cleared by the peer's liveliness token coming back (:meth:`PeerTable.mark_alive`), by a
sender restart (a new ``boot_id``), or by a state of the same boot received more than
``TRAILING_STATE_WINDOW_S`` after the DELETE. States and liveliness travel on different paths
(priorities, queues), so a state published just before the token was undeclared can be processed
after the DELETE: it must not resurrect a dead peer.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass, field

from peers.wire import UavState

_log = logging.getLogger(__name__)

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
    """Radius to avoid around the last position: own radius, + max speed x age if stale."""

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
    ) -> None:
        if not stale_after_s > 0.0:
            raise ValueError(f"stale_after_s={stale_after_s!r} must be > 0")
        if not forget_after_s > stale_after_s:
            raise ValueError(
                f"forget_after_s={forget_after_s!r} must be > stale_after_s={stale_after_s!r}"
            )
        self.fleet = fleet
        self.self_id = self_id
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
            peer.retired_boots.append(peer.state.boot_id)
            self._counters["restart"] += 1
            _log.info(
                "peer %s restarted (boot %s -> %s)", state.uav_id, peer.state.boot_id, state.boot_id
            )
        elif state.seq == peer.state.seq:
            return self._drop("duplicate", state)
        elif state.seq < peer.state.seq:
            return self._drop("out_of_order", state)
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
        if not peer.lost:
            peer.lost = True
            peer.lost_at_s = now_s
            self._counters["lost"] += 1
            _log.warning("peer %s lost (liveliness token deleted)", uav_id)

    def mark_alive(self, uav_id: str) -> None:
        """Clear a peer's lost flag: its liveliness token is present (again)."""
        peer = self._peers.get(uav_id)
        if peer is not None and peer.lost:
            self._found(peer, uav_id, "liveliness token present")

    def forget_expired(self, now_s: float) -> list[str]:
        """Remove peers older than ``forget_after_s``; return their ids."""
        gone = [
            uav_id
            for uav_id, peer in self._peers.items()
            if now_s - peer.received_at_s > self.forget_after_s
        ]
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
            radius_m = peer.state.radius_m
            if stale:
                radius_m += peer.state.max_speed_m_s * age_s
            out.append(PeerEntry(peer.state, peer.received_at_s, age_s, stale, peer.lost, radius_m))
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

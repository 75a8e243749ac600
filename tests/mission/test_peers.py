"""Drones as each other's obstacles over real Zenoh: avoidance, vanished peers, the deadlock."""

from __future__ import annotations

import asyncio
import math
import time

from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import Fleet, wait_for, wait_state

S = MissionState
V = CommandVerb


async def test_avoids_a_peer_drone(fleet: Fleet) -> None:
    """A drone flying past a hovering peer (known only over Zenoh) keeps out of r_m."""
    parked = await fleet.launch(fleet.config("uav2", start=(5.0, 0.0), goal=None))
    flyer = await fleet.launch(fleet.config("uav1", start=(0.0, 0.0), goal=(10.0, 0.3)))
    await wait_state(flyer, S.READY)
    await wait_for(lambda: "uav2" in flyer.service.peer_table, 3, "peer state over Zenoh")
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(flyer, S.AVOIDING, 5)
    closest = math.inf
    while flyer.state == S.AVOIDING:
        closest = min(closest, math.dist(flyer.position(), parked.position()))
        await asyncio.sleep(0.02)
    assert flyer.state == S.ARRIVED, flyer.service.reason
    # r_m = 2 around the peer, grown by both radii (0.5 + 0.5): the law keeps ~3 m.
    assert closest > 2.5, closest


async def test_vanished_peer_stays_an_obstacle(fleet: Fleet) -> None:
    """A peer whose service dies stays an obstacle at its last position (radius grown)."""
    parked = await fleet.launch(fleet.config("uav2", start=(6.0, 0.0), goal=None))
    flyer = await fleet.launch(
        fleet.config("uav1", start=(0.0, 0.0), goal=(12.0, 0.3), peer_forget_after_s=30.0)
    )
    await wait_state(flyer, S.READY)
    await wait_for(lambda: "uav2" in flyer.service.peer_table, 3, "peer state over Zenoh")
    last_position = parked.position()
    await fleet.stop_drone("uav2")  # token deleted: lost at once
    def lost() -> bool:
        entry = flyer.service.peer_table.get("uav2", time.monotonic())
        return entry is not None and entry.lost

    await wait_for(lost, 3, "peer marked lost")
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(flyer, S.AVOIDING, 5)
    closest = math.inf
    radius_seen = 0.0
    while flyer.state == S.AVOIDING:
        closest = min(closest, math.dist(flyer.position(), last_position))
        tick = flyer.service.last_tick
        if tick is not None and tick.law is not None and tick.law.partition is not None:
            radius_seen = max(radius_seen, tick.law.partition.security_radius_m)
        await asyncio.sleep(0.02)
    assert closest > 2.5, closest  # never flew blind through the vanished peer's last position
    assert radius_seen > 3.0  # r_m + own radii, grown with the peer's age
    # The grown circle may swallow the goal: the drone then holds as stuck, a defined end.
    assert flyer.state in (S.ARRIVED, S.HOLDING), flyer.service.reason


async def test_symmetric_crossing_deadlock_is_caught_as_stuck(fleet: Fleet) -> None:
    """Two drones in an exactly symmetric 90° crossing deadlock (seed note 10): both hold."""
    a = await fleet.launch(fleet.config("uav1", start=(-6.0, 0.0), goal=(6.0, 0.0),
                                        failsafe={"stuck_time_s": 3.0}))
    b = await fleet.launch(fleet.config("uav2", start=(0.0, -6.0), goal=(0.0, 6.0),
                                        failsafe={"stuck_time_s": 3.0}))
    await wait_state(a, S.READY)
    await wait_state(b, S.READY)
    await wait_for(lambda: "uav2" in a.service.peer_table and "uav1" in b.service.peer_table,
                   3, "peers see each other")
    assert fleet.gcs is not None
    results = await fleet.gcs.send(V.START, ["uav1", "uav2"], timeout_s=3.0)
    assert all(r.accepted for r in results), results
    await wait_for(lambda: a.state != S.TAKEOFF and b.state != S.TAKEOFF
                   and a.state != S.AVOIDING and b.state != S.AVOIDING, 25,
                   f"both out of avoiding (a {a.state}, b {b.state})")
    states = {a.state, b.state}
    assert states == {S.HOLDING}, (a.service.reason, b.service.reason)
    assert "stuck" in a.service.reason and "stuck" in b.service.reason
    assert math.dist(a.position(), b.position()) > 2.0

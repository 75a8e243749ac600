"""Drones as each other's obstacles over real Zenoh: avoidance, vanished peers, the deadlock."""

from __future__ import annotations

import asyncio
import math
import time

from peers.bus import FleetBus
from peers.config import SigningConfig
from peers.peer_table import PeerTable
from peers.testing import free_tcp_port, loopback_zenoh_config
from peers.wire import CommandAck, CommandVerb, MissionCommand, MissionState
from tests.mission.conftest import FLEET, FRAME, Fleet, closest_while_avoiding, wait_for, wait_state

S = MissionState
V = CommandVerb


async def test_avoids_a_peer_drone(fleet: Fleet) -> None:
    """A drone flying past a hovering peer (known only over Zenoh) keeps out of r_m."""
    parked = await fleet.launch(fleet.config("uav2", start=(4.5, 0.0), goal=None))
    flyer = await fleet.launch(fleet.config("uav1", start=(0.0, 0.0), goal=(9.0, 0.3)))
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
    parked = await fleet.launch(fleet.config("uav2", start=(5.0, 0.0), goal=None))
    flyer = await fleet.launch(
        fleet.config("uav1", start=(0.0, 0.0), goal=(10.0, 0.3), peer_forget_after_s=30.0)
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


async def _mirror(bus: FleetBus, source: str, stop: asyncio.Event) -> int:
    """Publish, as uav2, the reflection (x, y) → (y, x) of ``source``'s latest state at 50 Hz."""
    seq = 0
    while not stop.is_set():
        entry = bus.peer_table.get(source, time.monotonic())
        if entry is not None:
            state = entry.state
            x, y = FRAME.to_local(state.lat_deg, state.lon_deg)
            lat, lon = FRAME.to_geodetic(y, x)
            seq += 1
            bus.publish_state(state.model_copy(update={
                "uav_id": "uav2", "seq": seq, "boot_id": "mirror", "lat_deg": lat,
                "lon_deg": lon, "velocity_north_m_s": state.velocity_east_m_s,
                "velocity_east_m_s": state.velocity_north_m_s,
            }))
        await asyncio.sleep(0.02)
    return seq


async def _refuse(command: MissionCommand) -> CommandAck:
    return CommandAck(command_id=command.command_id, uav_id="uav2", accepted=False,
                      reason="mirror", state=S.HOLDING)


async def test_symmetric_crossing_deadlock_is_caught_as_stuck(fleet: Fleet) -> None:
    """An exactly symmetric 90° crossing deadlocks the paper's law (note 10); stuck holds.

    The other drone is the exact mirror image (x, y) → (y, x) of the one under test, published
    over real Zenoh: the geometry of two drones running the same law, start and goal swapped by
    the reflection, without the timing asymmetry two separately started services would add.
    """
    port = free_tcp_port()
    mirror_bus = FleetBus(loopback_zenoh_config(port, [fleet.gcs_port]), fleet=FLEET,
                          uav_id="uav2", signing=SigningConfig(insecure=True),
                          command_handler=_refuse, peer_table=PeerTable(FLEET, "uav2"))
    async with mirror_bus:
        fleet.ports.append(port)
        drone = await fleet.launch(fleet.config("uav1", start=(-6.0, 0.0), goal=(6.0, 0.0),
                                                failsafe={"stuck_time_s": 3.0},
                                                control_law="mapof"))
        stop = asyncio.Event()
        mirror = asyncio.create_task(_mirror(mirror_bus, "uav1", stop))
        try:
            await wait_state(drone, S.READY)
            await wait_for(lambda: "uav2" in drone.service.peer_table, 3, "mirror seen")
            assert (await fleet.send(V.START, "uav1")).accepted
            await wait_state(drone, S.AVOIDING, 5)
            closest = await closest_while_avoiding(drone, lambda x, y: math.dist((x, y), (y, x)))
        finally:
            stop.set()
            await mirror
    assert drone.state == S.HOLDING, drone.service.reason
    assert drone.service.reason.startswith("stuck"), drone.service.reason
    assert drone.service.counters.get("region_switch", 0) > 10  # the chattering of note 10
    assert closest > 2.0, closest  # never inside r_m of its mirror image

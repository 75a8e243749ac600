"""Airborne orphans, forget_peer and the supervising-GCS failsafe (machine and real Zenoh)."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from dataclasses import replace
from pathlib import Path

import pytest

from mapof_service.core.geometry import Vec2
from mapof_service.mission import machine
from mapof_service.mission.machine import ForgetPeer, GcsLost, Orphan, Tick
from peers.gcs import GcsClient
from peers.testing import loopback_zenoh_config
from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import FLEET, Fleet, open_fleet, wait_for, wait_state
from tests.mission.test_machine import CONFIG, T0, cmd, reach, telemetry

S = MissionState
V = CommandVerb


def _tick(now_s: float, *orphans: Orphan, gcs_present: bool | None = None) -> Tick:
    return Tick(telemetry(now_s), Vec2(0.0, 0.0), (), gcs_present=gcs_present, orphans=orphans)


def test_a_near_orphan_silent_long_enough_makes_an_avoiding_drone_hold_once() -> None:
    """Within the distance after orphan_hold_after_s: hold (once per orphan, not again)."""
    config = replace(CONFIG, orphan_hold_after_s=10.0, orphan_hold_distance_m=20.0,
                     stuck_time_s=1e6)
    m = reach(S.AVOIDING, config)
    m, _ = machine.step(m, _tick(T0, Orphan("uav2", Vec2(15.0, 0.0), 9.0)), T0)
    assert m.mission == S.AVOIDING  # not silent long enough yet
    m, _ = machine.step(m, _tick(T0, Orphan("uav3", Vec2(25.0, 0.0), 30.0)), T0)
    assert m.mission == S.AVOIDING  # too far
    m, effects = machine.step(m, _tick(T0, Orphan("uav2", Vec2(15.0, 0.0), 10.5)), T0)
    assert m.mission == S.HOLDING and "airborne orphan uav2" in m.reason
    assert any(isinstance(e, machine.RunAction) and e.kind.value == "hold" for e in effects)
    m, _ = machine.step(m, cmd(V.RESUME, T0), T0)
    m, _ = machine.step(m, machine.ActionDone(m.epoch, machine.FlightMode.BRAKE), T0)
    m, _ = machine.step(m, _tick(T0 + 1, Orphan("uav2", Vec2(15.0, 0.0), 11.5)), T0 + 1)
    assert m.mission == S.AVOIDING  # the operator resumed: the same orphan does not hold again


def test_forget_peer_is_acked_in_every_state_but_stopped_and_forgets() -> None:
    """forget_peer yields a ForgetPeer effect and an accepting ack; no state change."""
    for state in S:
        m = reach(state)
        after, effects = machine.step(m, cmd(V.FORGET_PEER, T0), T0)
        assert after.mission == state
        acks = [e for e in effects if isinstance(e, machine.Ack)]
        assert len(acks) == 1 and acks[0].accepted == (state != S.STOPPED), state
        assert any(isinstance(e, ForgetPeer) and e.peer_id == "uav2" for e in effects) == (
            state != S.STOPPED
        )


def test_gcs_failsafe_needs_a_supervising_gcs_seen_first() -> None:
    """Never seen (one-shot commands only): no GcsLost ever; seen then gone: after the grace."""
    config = replace(CONFIG, gcs_lost_action="hold", gcs_lost_grace_s=2.0, stuck_time_s=1e6)
    m = reach(S.AVOIDING, config)
    for second in range(10):
        m, _ = machine.step(m, _tick(T0 + second, gcs_present=None), T0 + second)
        assert m.mission == S.AVOIDING
    m, _ = machine.step(m, _tick(T0 + 10, gcs_present=True), T0 + 10)
    m, _ = machine.step(m, _tick(T0 + 11, gcs_present=False), T0 + 11)
    assert m.mission == S.AVOIDING  # within the grace
    m, _ = machine.step(m, _tick(T0 + 13.5, gcs_present=False), T0 + 13.5)
    assert m.mission == S.HOLDING and "gcs presence lost" in m.reason
    assert GcsLost.key in machine.EVENT_KEYS


@pytest.fixture
async def one_shot_fleet(tmp_path: Path) -> AsyncIterator[Fleet]:
    """Like ``fleet``, but the GCS the drones connect to holds no token (one-shot commands)."""
    async with open_fleet(tmp_path, supervising=False) as fleet:
        yield fleet


async def test_one_shot_commands_neither_arm_nor_trip_the_gcs_failsafe(
    one_shot_fleet: Fleet,
) -> None:
    """gcs_lost_action hold: a start from a one-shot GCS flies on; a supervisor then arms it."""
    fleet = one_shot_fleet
    drone = await fleet.launch(fleet.config(
        "uav1", goal=(30.0, 0.0), failsafe={"gcs_lost_action": "hold", "gcs_lost_grace_s": 0.3},
        control={"max_speed_m_s": 0.5}, obstacles=[{"x_m": 12.0, "y_m": 0.0, "radius_m": 0.5}],
    ))
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    bus = drone.service._bus
    assert bus is not None
    await asyncio.sleep(1.0)  # > grace: a one-shot GCS's exit must not look like a loss
    assert drone.state == S.AVOIDING and bus.gcs_present is None
    assert fleet.gcs is not None  # the running service's status key reaches the GCS
    await wait_for(lambda: "uav1" in fleet.gcs.statuses, 2, "uav1 status")  # type: ignore[union-attr]
    gcs = fleet.gcs
    await wait_for(lambda: bool(gcs.statuses["uav1"].waypoint_count), 3, "route in the status")
    status = gcs.statuses["uav1"]
    assert status.state == S.AVOIDING and status.region is not None and status.goal_distance_m
    assert status.temporary_target is not None and status.waypoint_index is not None
    assert status.counters["state_published"] > 0
    plus = drone.service._plus  # the status shows the route being flown, its last point kept
    assert plus is not None and plus.route is not None
    flown = [(p.x, p.y) for p in plus.route.points]
    shown = [(p.x_m, p.y_m) for p in status.route]
    assert 2 <= len(shown) <= min(64, len(flown)) and shown[-1] == flown[-1]
    assert shown[0] == flown[0] and set(shown) <= set(flown)
    supervisor = GcsClient(loopback_zenoh_config(None, [fleet.ports[0]]), fleet=FLEET,
                           gcs_id="supervisor", signer=None, supervising=True)
    async with supervisor:
        await wait_for(lambda: bus.gcs_present is True, 3, "supervising GCS seen")
        assert drone.state == S.AVOIDING
    await wait_state(drone, S.HOLDING, 3)
    assert "gcs presence lost" in drone.service.reason


async def test_killed_peer_in_the_air_stays_an_obstacle_and_near_drones_hold(
    fleet: Fleet,
) -> None:
    """A peer killed while avoiding is never forgotten; after orphan_hold_after_s uav1 holds;
    a signed forget_peer (acked) removes it and resume flies on."""
    common = {"peer_forget_after_s": 0.8, "orphan_hold_after_s": 1.5,
              "orphan_hold_distance_m": 40.0, "control": {"max_speed_m_s": 0.6}}
    uav1 = await fleet.launch(fleet.config("uav1", start=(0.0, 0.0), goal=(30.0, 0.0), **common))
    uav2 = await fleet.launch(fleet.config("uav2", start=(0.0, 12.0), goal=(30.0, 12.0),
                                           **common))
    for drone in (uav1, uav2):
        await wait_state(drone, S.READY)
    for uav_id in ("uav1", "uav2"):
        assert (await fleet.send(V.START, uav_id)).accepted
    for drone in (uav1, uav2):
        await wait_state(drone, S.AVOIDING, 5)
    await wait_for(lambda: "uav2" in uav1.service.peer_table, 3, "uav2 seen by uav1")
    uav2.task.cancel()  # SIGKILL-like: its copter hovers on (GUID_TIMEOUT), its service is gone
    with contextlib.suppress(asyncio.CancelledError):
        await uav2.task
    fleet.drones.pop("uav2")
    await wait_state(uav1, S.HOLDING, 4)
    assert "airborne orphan uav2" in uav1.service.reason
    entry = uav1.service.peer_table.get("uav2", uav1.service._clock())
    assert entry is not None and entry.orphan and entry.age_s > 0.8  # past peer_forget_after_s
    assert uav1.service.peer_table.counters["forgotten"] == 0
    result = await fleet.send(V.FORGET_PEER, "uav1", peer_id="uav2")
    assert result.accepted
    assert "uav2" not in uav1.service.peer_table
    assert (await fleet.send(V.RESUME, "uav1")).accepted
    await wait_state(uav1, S.AVOIDING, 3)
    await asyncio.sleep(0.5)
    assert uav1.state == S.AVOIDING
    await uav2.vehicle.close()

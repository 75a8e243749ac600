"""A start to a drone whose autopilot cannot arm is refused in its ack, naming the reason."""

from __future__ import annotations

from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import Fleet, wait_state


async def test_start_refused_while_the_autopilot_cannot_arm(fleet: Fleet) -> None:
    """cannot_arm: <reason> in the ack, nothing commanded; once it can arm, start is accepted."""
    drone = await fleet.launch(fleet.config("uav1"))
    await wait_state(drone, MissionState.READY)
    drone.vehicle.block_arming("EKF: no absolute horizontal position")
    result = await fleet.send(CommandVerb.START, "uav1")
    assert not result.accepted
    assert result.reason == "cannot_arm: EKF: no absolute horizontal position", result.reason
    assert drone.state == MissionState.READY
    assert not {"arm", "set_guided"} & set(drone.vehicle.actions)
    drone.vehicle.block_arming(None)
    assert (await fleet.send(CommandVerb.START, "uav1")).accepted
    await wait_state(drone, MissionState.AVOIDING, 10)

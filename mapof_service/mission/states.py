"""The mission states, the GCS verbs each state accepts, and the flight modes each state expects.

The state enum itself is the wire's ``peers.wire.MissionState`` (one enum for the whole fleet).
"""

from __future__ import annotations

from mapof_service.vehicle.protocol import FlightMode
from peers.wire import CommandVerb, MissionState

S = MissionState
V = CommandVerb

_VEHICLE_VERBS_AIRBORNE = frozenset({V.ABORT, V.HOLD, V.LAND, V.RTL})
_MAP_VERBS = frozenset({V.SET_GOAL, V.SET_OBSTACLES})

#: Verbs accepted in each state (everything else is refused with the state in the reason).
ACCEPTED_VERBS: dict[MissionState, frozenset[CommandVerb]] = {
    S.CONNECTING: _MAP_VERBS,
    S.READY: _MAP_VERBS | {V.START},
    S.TAKEOFF: _MAP_VERBS | _VEHICLE_VERBS_AIRBORNE,
    S.AVOIDING: _MAP_VERBS | _VEHICLE_VERBS_AIRBORNE,
    S.ARRIVED: _MAP_VERBS | _VEHICLE_VERBS_AIRBORNE | {V.RESUME},
    S.HOLDING: _MAP_VERBS | _VEHICLE_VERBS_AIRBORNE | {V.RESUME},
    S.LANDING: _MAP_VERBS | {V.HOLD, V.RTL},
    S.LANDED: _MAP_VERBS | {V.START},
    S.RETURNING: _MAP_VERBS | {V.ABORT, V.HOLD, V.LAND},
    S.STOOD_DOWN: _MAP_VERBS | _VEHICLE_VERBS_AIRBORNE | {V.RESUME},
    S.FAILSAFE: _MAP_VERBS | _VEHICLE_VERBS_AIRBORNE | {V.RESUME},
    S.STOPPED: frozenset(),
}

#: States in which the vehicle is (or may be) flying under this service's responsibility.
AIRBORNE_STATES = frozenset(
    {S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING, S.LANDING, S.RETURNING, S.STOOD_DOWN, S.FAILSAFE}
)

#: States in which the service itself flies the vehicle (its failsafes may take over).
COMMANDING_STATES = frozenset({S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING})

HOLD_MODES = frozenset({FlightMode.BRAKE, FlightMode.LOITER, FlightMode.POSHOLD})

#: Modes the vehicle is expected in, per state, once the state's action has completed. Any other
#: (known) mode means a pilot or an autopilot failsafe took over: the service stands down.
EXPECTED_MODES: dict[MissionState, frozenset[FlightMode]] = {
    S.TAKEOFF: frozenset({FlightMode.GUIDED}),
    S.AVOIDING: frozenset({FlightMode.GUIDED}),
    S.ARRIVED: HOLD_MODES | {FlightMode.GUIDED},
    S.HOLDING: HOLD_MODES,
    S.LANDING: frozenset({FlightMode.LAND}),
    S.RETURNING: frozenset({FlightMode.RTL, FlightMode.LAND}),
}


def refusal_reason(state: MissionState, verb: CommandVerb) -> str | None:
    """``None`` if ``verb`` is accepted in ``state``, else the reason to put in the ack."""
    if verb in ACCEPTED_VERBS[state]:
        return None
    accepted = ", ".join(sorted(v.value for v in ACCEPTED_VERBS[state])) or "none"
    return (
        f"state_refused: '{verb.value}' not accepted in state '{state.value}' (accepts: {accepted})"
    )

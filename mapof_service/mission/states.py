"""Groups of mission states and the flight modes each state expects.

The state enum itself is the wire's ``peers.wire.MissionState`` (one enum for the whole fleet).
The GCS verbs each state accepts come from the transition table (``mission.machine``).
"""

from __future__ import annotations

from mapof_service.vehicle.protocol import FlightMode
from peers.wire import MissionState

S = MissionState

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

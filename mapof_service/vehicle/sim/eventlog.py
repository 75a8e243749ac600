"""Reading the simulated autopilot's own log: the ticks until the FCU heard the stop.

The deadman's acceptance figure is taken on the autopilot side, from ``CopterSimulator.events()``
(:class:`~mapof_service.vehicle.sim.autopilot.SimEvent`, stamped with simulator ticks): the ticks
from the *first* receipt of the last valid (non-zero) setpoint to the first zero-velocity
setpoint or BRAKE the autopilot received after it. MAVSDK re-sends the last setpoint every 50 ms,
so a valid setpoint arrives many times; a caller who wants the figure makes consecutive setpoints
distinct (the benchmark varies the speed by a millimetre per second each tick).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from mapof_service.vehicle.sim.autopilot import SimEvent

#: Modes whose entry counts as "the FCU was told to stop".
STOP_MODES = frozenset({"BRAKE"})

_VALUE_KEYS = ("target", "vn", "ve", "vd", "east", "north", "up")


@dataclass(frozen=True, slots=True)
class StopLatency:
    """How long the autopilot went between the last valid setpoint and the stop it heard."""

    last_setpoint: SimEvent
    """First receipt of the last valid (non-zero) setpoint."""
    stop: SimEvent
    """The first zero-velocity setpoint or BRAKE entry after it."""

    @property
    def ticks(self) -> int:
        """Simulator ticks between the two."""
        return self.stop.tick - self.last_setpoint.tick

    @property
    def seconds(self) -> float:
        """Simulation seconds between the two."""
        return self.stop.time_s - self.last_setpoint.time_s


def _values(event: SimEvent) -> tuple[object, ...]:
    return tuple(event.data.get(k) for k in _VALUE_KEYS)


def is_stop(event: SimEvent) -> bool:
    """A zero-velocity setpoint or an entry into BRAKE."""
    if event.kind == "mode":
        return event.data.get("mode") in STOP_MODES
    return event.is_zero_velocity


def _first_stop_index(events: Sequence[SimEvent], after_tick: int) -> int | None:
    return next((i for i, e in enumerate(events) if e.tick >= after_tick and is_stop(e)), None)


def first_stop(events: Sequence[SimEvent], after_tick: int = 0) -> SimEvent | None:
    """The first stop (zero setpoint or BRAKE) at or after ``after_tick``, else ``None``."""
    index = _first_stop_index(events, after_tick)
    return None if index is None else events[index]


def stop_latency(events: Sequence[SimEvent], after_tick: int = 0) -> StopLatency | None:
    """The latency of the first stop at or after ``after_tick``.

    ``None`` when there is no stop, or no valid setpoint before it.
    """
    index = _first_stop_index(events, after_tick)
    if index is None:
        return None
    before = [e for e in events[:index] if e.kind == "setpoint"]
    if not before:
        return None
    last = before[-1]
    first_receipt = last
    for event in reversed(before):  # walk back over MAVSDK's identical re-sends
        if _values(event) != _values(last):
            break
        first_receipt = event
    return StopLatency(first_receipt, events[index])

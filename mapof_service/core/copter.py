"""Multicopter dynamics as ArduCopter's GUIDED position controller flies them (pure, floats).

This module is the motion half of the project's vehicle simulator. It knows nothing of MAVLink,
sockets or clocks: every function takes a state, a command and a time step and returns a new
state, so the same inputs always give the same outputs.

Frame: local east/north/up in metres (x = east, y = north, z = up), velocities in m/s in the same
frame, heading in degrees clockwise from north.

The horizontal model follows ArduCopter's ``AC_PosControl``: a target position is turned into a
desired velocity by a *square-root controller* (linear near the target, ``sqrt(2·a·d)`` further
out, so the vehicle can always stop inside its acceleration limit), clipped to the speed limit
(``WPNAV_SPEED`` / ``WP_SPD``); the flown velocity then moves towards the desired one no faster
than the horizontal acceleration limit (``WPNAV_ACCEL``). That acceleration limit is what bends
flown paths 1.5-1.8 m wide of a second-order point model (notes §7), and it is why a simulator
that only integrated velocity commands would not predict real flights. Vertical motion uses the
same scheme with climb/descent rate limits and its own acceleration limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

GRAVITY_M_S2 = 9.80665
"""Standard gravity, m/s² (a disarmed copter in the air falls)."""

CEP_TO_SIGMA = 1.0 / math.sqrt(2.0 * math.log(2.0))
"""Per-axis standard deviation of a circular Gaussian whose CEP (50 % radius) is 1 m."""


@dataclass(frozen=True, slots=True)
class CopterLimits:
    """Controller limits and gains; defaults are ArduCopter's parameter defaults."""

    speed_limit_m_s: float = 10.0
    """Horizontal speed limit, m/s (``WPNAV_SPEED`` 1000 cm/s / ``WP_SPD`` 10 m/s)."""
    accel_limit_m_s2: float = 2.5
    """Horizontal acceleration limit, m/s² (``WPNAV_ACCEL`` 250 cm/s²)."""
    climb_rate_m_s: float = 2.5
    """Maximum climb rate, m/s (``WPNAV_SPEED_UP`` 250 cm/s)."""
    descent_rate_m_s: float = 1.5
    """Maximum descent rate, m/s (``WPNAV_SPEED_DN`` 150 cm/s)."""
    vertical_accel_limit_m_s2: float = 2.5
    """Vertical acceleration limit, m/s² (``WPNAV_ACCEL_Z`` 250 cm/s² in recent firmware)."""
    position_gain_1_s: float = 1.0
    """Position-to-velocity gain of the square-root controller, 1/s (``PSC_POSXY_P`` = 1)."""
    vertical_position_gain_1_s: float = 1.0
    """Altitude-to-climb-rate gain, 1/s (``PSC_POSZ_P`` = 1)."""
    yaw_rate_deg_s: float = 90.0
    """Maximum yaw rate when turning to a commanded heading, deg/s."""

    def __post_init__(self) -> None:
        for name in (
            "speed_limit_m_s",
            "accel_limit_m_s2",
            "climb_rate_m_s",
            "descent_rate_m_s",
            "vertical_accel_limit_m_s2",
            "position_gain_1_s",
            "vertical_position_gain_1_s",
            "yaw_rate_deg_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"CopterLimits.{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class CopterState:
    """Kinematic state of the simulated copter (true position, not the estimate)."""

    east_m: float = 0.0
    """Position east of the local origin, m."""
    north_m: float = 0.0
    """Position north of the local origin, m."""
    up_m: float = 0.0
    """Height above the (flat) ground, m; never negative."""
    velocity_east_m_s: float = 0.0
    """Velocity east, m/s."""
    velocity_north_m_s: float = 0.0
    """Velocity north, m/s."""
    velocity_up_m_s: float = 0.0
    """Velocity up, m/s."""
    heading_deg: float = 0.0
    """Heading, degrees clockwise from north, in [0, 360)."""

    @property
    def horizontal_speed_m_s(self) -> float:
        """Horizontal ground speed, m/s."""
        return math.hypot(self.velocity_east_m_s, self.velocity_north_m_s)


@dataclass(frozen=True, slots=True)
class MotionCommand:
    """What the flight controller asks of the vehicle for one step.

    ``horizontal`` selects the horizontal behaviour:

    * ``"position"``: fly to (``east_m``, ``north_m``) and hold there;
    * ``"velocity"``: fly at (``velocity_east_m_s``, ``velocity_north_m_s``) (clipped to the speed
      limit);
    * ``"position_velocity"``: track the position with the velocity as feed-forward;
    * ``"brake"``: decelerate to zero at the acceleration limit and stay where it stops.

    ``vertical`` selects: ``"altitude"`` (climb/descend to ``up_m``), ``"climb_rate"`` (fly at
    ``velocity_up_m_s``), ``"ground"`` (motors idle on the ground: no motion at all) or ``"fall"``
    (disarmed in the air: free fall until the ground).
    """

    horizontal: Literal["position", "velocity", "position_velocity", "brake"] = "brake"
    vertical: Literal["altitude", "climb_rate", "ground", "fall"] = "ground"
    east_m: float = 0.0
    """Target east, m (position modes)."""
    north_m: float = 0.0
    """Target north, m (position modes)."""
    up_m: float = 0.0
    """Target height above ground, m (``vertical = "altitude"``)."""
    velocity_east_m_s: float = 0.0
    """Target velocity east, m/s (velocity modes)."""
    velocity_north_m_s: float = 0.0
    """Target velocity north, m/s (velocity modes)."""
    velocity_up_m_s: float = 0.0
    """Target climb rate, m/s (``vertical = "climb_rate"``; negative descends)."""
    heading_deg: float | None = None
    """Heading to turn to, degrees; ``None`` keeps the current heading."""
    speed_limit_m_s: float | None = None
    """Override of the horizontal speed limit for this command (e.g. RTL_SPEED), m/s."""


def sqrt_controller(error: float, gain: float, accel_limit: float) -> float:
    """ArduPilot's square-root controller: the velocity that closes ``error`` without overshoot.

    Linear (``gain · error``) close to the target and ``sqrt(2 · a · (|e| − a / (2 · gain²)))``
    beyond ``a / gain²``, so that the demanded velocity can always be cancelled within the
    acceleration limit ``accel_limit``. Sign follows ``error``; units follow the arguments.
    """
    linear_limit = accel_limit / (gain * gain)
    magnitude = abs(error)
    if magnitude <= linear_limit:
        return gain * error
    speed = math.sqrt(2.0 * accel_limit * (magnitude - linear_limit / 2.0))
    return math.copysign(speed, error)


def _clip_vector(x: float, y: float, limit: float) -> tuple[float, float]:
    norm = math.hypot(x, y)
    if norm <= limit or norm == 0.0:
        return x, y
    scale = limit / norm
    return x * scale, y * scale


def _approach(current: float, desired: float, max_change: float) -> float:
    if desired > current:
        return min(desired, current + max_change)
    return max(desired, current - max_change)


def _wrap_deg(angle_deg: float) -> float:
    wrapped = angle_deg % 360.0
    # A tiny negative angle wraps to exactly 360.0 in floating point; keep [0, 360).
    return 0.0 if wrapped >= 360.0 else wrapped


def _turn_heading(current_deg: float, target_deg: float, max_change_deg: float) -> float:
    delta = (target_deg - current_deg + 180.0) % 360.0 - 180.0
    if abs(delta) <= max_change_deg:
        return _wrap_deg(target_deg)
    return _wrap_deg(current_deg + math.copysign(max_change_deg, delta))


def desired_horizontal_velocity(
    state: CopterState, command: MotionCommand, limits: CopterLimits
) -> tuple[float, float]:
    """The horizontal velocity (east, north) m/s the controller asks for, before accel limiting."""
    speed_limit = limits.speed_limit_m_s
    if command.speed_limit_m_s is not None and command.speed_limit_m_s > 0.0:
        speed_limit = command.speed_limit_m_s
    if command.horizontal == "brake":
        return 0.0, 0.0
    if command.horizontal == "velocity":
        return _clip_vector(command.velocity_east_m_s, command.velocity_north_m_s, speed_limit)
    error_east = command.east_m - state.east_m
    error_north = command.north_m - state.north_m
    distance = math.hypot(error_east, error_north)
    if distance > 0.0:
        speed = sqrt_controller(distance, limits.position_gain_1_s, limits.accel_limit_m_s2)
        want_east = error_east / distance * speed
        want_north = error_north / distance * speed
    else:
        want_east = want_north = 0.0
    if command.horizontal == "position_velocity":
        want_east += command.velocity_east_m_s
        want_north += command.velocity_north_m_s
    return _clip_vector(want_east, want_north, speed_limit)


def _desired_climb_rate(state: CopterState, command: MotionCommand, limits: CopterLimits) -> float:
    if command.vertical == "climb_rate":
        rate = command.velocity_up_m_s
    else:  # altitude
        rate = sqrt_controller(
            command.up_m - state.up_m,
            limits.vertical_position_gain_1_s,
            limits.vertical_accel_limit_m_s2,
        )
    return min(limits.climb_rate_m_s, max(-limits.descent_rate_m_s, rate))


def step(
    state: CopterState,
    command: MotionCommand,
    dt_s: float,
    limits: CopterLimits,
    disturbance_east_m_s: float = 0.0,
    disturbance_north_m_s: float = 0.0,
) -> CopterState:
    """Advance the copter by ``dt_s`` seconds under ``command``.

    The controller's velocity changes by at most ``accel_limit · dt`` per step and never exceeds
    the speed limit. ``disturbance_*`` (m/s, e.g. a wind gust) moves the vehicle on top of the
    controlled velocity; the position controller then sees the displacement and corrects it,
    which is how a real copter rejects wind.
    """
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    if command.vertical == "ground":
        return replace(
            state,
            up_m=0.0,
            velocity_east_m_s=0.0,
            velocity_north_m_s=0.0,
            velocity_up_m_s=0.0,
        )

    # Horizontal: accel-limited approach of the desired velocity.
    if command.vertical == "fall":
        want_east, want_north = state.velocity_east_m_s, state.velocity_north_m_s
    else:
        want_east, want_north = desired_horizontal_velocity(state, command, limits)
    change_east = want_east - state.velocity_east_m_s
    change_north = want_north - state.velocity_north_m_s
    change_east, change_north = _clip_vector(
        change_east, change_north, limits.accel_limit_m_s2 * dt_s
    )
    velocity_east = state.velocity_east_m_s + change_east
    velocity_north = state.velocity_north_m_s + change_north

    # Vertical.
    if command.vertical == "fall":
        velocity_up = state.velocity_up_m_s - GRAVITY_M_S2 * dt_s
    else:
        velocity_up = _approach(
            state.velocity_up_m_s,
            _desired_climb_rate(state, command, limits),
            limits.vertical_accel_limit_m_s2 * dt_s,
        )

    # Trapezoidal integration of the controlled velocity, plus the disturbance.
    east = (
        state.east_m
        + 0.5 * (state.velocity_east_m_s + velocity_east) * dt_s
        + disturbance_east_m_s * dt_s
    )
    north = (
        state.north_m
        + 0.5 * (state.velocity_north_m_s + velocity_north) * dt_s
        + disturbance_north_m_s * dt_s
    )
    up = state.up_m + 0.5 * (state.velocity_up_m_s + velocity_up) * dt_s
    if up <= 0.0:
        up = 0.0
        velocity_up = max(velocity_up, 0.0)
        if command.vertical == "fall":
            velocity_east = velocity_north = 0.0

    heading = state.heading_deg
    if command.heading_deg is not None and math.isfinite(command.heading_deg):
        heading = _turn_heading(heading, command.heading_deg, limits.yaw_rate_deg_s * dt_s)

    return CopterState(
        east_m=east,
        north_m=north,
        up_m=up,
        velocity_east_m_s=velocity_east,
        velocity_north_m_s=velocity_north,
        velocity_up_m_s=velocity_up,
        heading_deg=heading,
    )


def stopping_distance_m(speed_m_s: float, limits: CopterLimits) -> float:
    """Distance, m, the controller needs to stop from ``speed_m_s`` at the acceleration limit."""
    return speed_m_s * speed_m_s / (2.0 * limits.accel_limit_m_s2)


@dataclass(frozen=True, slots=True)
class GustState:
    """A horizontal wind gust velocity, m/s (a first-order Gauss-Markov process)."""

    east_m_s: float = 0.0
    """Gust velocity east, m/s."""
    north_m_s: float = 0.0
    """Gust velocity north, m/s."""


def step_gust(
    gust: GustState,
    noise_east: float,
    noise_north: float,
    dt_s: float,
    sigma_m_s: float,
    time_constant_s: float = 2.0,
) -> GustState:
    """Advance a gust by ``dt_s`` given two standard-normal samples (the caller's seeded RNG).

    An Ornstein-Uhlenbeck process: stationary per-axis standard deviation ``sigma_m_s`` and
    correlation time ``time_constant_s``. With ``sigma_m_s = 0`` the gust decays to calm.
    """
    decay = math.exp(-dt_s / time_constant_s)
    spread = sigma_m_s * math.sqrt(max(0.0, 1.0 - decay * decay))
    return GustState(
        east_m_s=gust.east_m_s * decay + spread * noise_east,
        north_m_s=gust.north_m_s * decay + spread * noise_north,
    )


def step_position_error(
    error_east_m: float,
    error_north_m: float,
    noise_east: float,
    noise_north: float,
    dt_s: float,
    cep_m: float,
    time_constant_s: float = 30.0,
) -> tuple[float, float]:
    """Advance a slowly wandering GPS position error, m (east, north), with the given CEP.

    GPS errors are strongly correlated in time, so the error is an Ornstein-Uhlenbeck process whose
    stationary distribution is a circular Gaussian with 50 % of its mass inside ``cep_m``.
    ``noise_*`` are standard-normal samples from the caller's seeded RNG.
    """
    sigma = cep_m * CEP_TO_SIGMA
    decay = math.exp(-dt_s / time_constant_s)
    spread = sigma * math.sqrt(max(0.0, 1.0 - decay * decay))
    return (
        error_east_m * decay + spread * noise_east,
        error_north_m * decay + spread * noise_north,
    )

"""Multicopter dynamics as ArduCopter's GUIDED position controller flies them (pure, floats).

This module is the motion half of the project's vehicle simulator. It knows nothing of MAVLink,
sockets or clocks: every function takes a state, a command and a time step and returns a new
state, so the same inputs always give the same outputs.

Frame: local east/north/up in metres (x = east, y = north, z = up), velocities in m/s in the same
frame, heading in degrees clockwise from north.

The horizontal model is ArduCopter's kinematic input shaping (``AP_Math/control.cpp``, used by
``AC_PosControl::input_vel_accel_NE_m`` / ``input_pos_NEU_m`` in GUIDED and BRAKE): the vehicle's
acceleration is a *jerk-limited* state. A velocity target is reached through ``shape_vel_accel_xy``
(a square-root controller on the velocity error with gain ``jerk / accel``, the correction clipped
to the acceleration limit ``WPNAV_ACCEL`` / ``WP_ACC``, the acceleration moving towards it no faster
than the jerk limit ``PSC_JERK_XY`` / ``PSC_JERK_NE``); a position target through
``shape_pos_vel_accel_xy`` (a square-root controller on the position error with gain
``jerk / (2·accel)`` and acceleration ``accel / 2``, clipped to the speed limit ``WPNAV_SPEED`` /
``WP_SPD``, then the velocity shaper). BRAKE shapes to zero velocity with the firmware's fixed
7.5 m/s² (``BRAKE_MODE_DECEL_RATE``) and the same jerk limit.
The flown state is the shaped one (the vehicle tracks it closely); how well that predicts real
ArduCopter is checked against SITL traces (tests/data/ardupilot/, docs/simulator.md).
Vertical motion uses the same shapers with the climb/descent rate limits, ``WPNAV_ACCEL_Z`` and
``PSC_JERK_Z``.

Pure helpers for the speed bound: :func:`response_lag_s` (how late the vehicle follows a
velocity setpoint, the τ of ``2·v·(L + τ) + v²/a``), :func:`braking_deceleration_m_s2` (the a) and
:func:`stopping_distance_m`, all consistent with :func:`step` by construction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Literal

GRAVITY_M_S2 = 9.80665
"""Standard gravity, m/s² (a disarmed copter in the air falls)."""

CEP_TO_SIGMA = 1.0 / math.sqrt(2.0 * math.log(2.0))
"""Per-axis standard deviation of a circular Gaussian whose CEP (50 % radius) is 1 m."""


BRAKE_DECEL_M_S2 = 7.5
"""BRAKE mode's horizontal deceleration limit, m/s² (``BRAKE_MODE_DECEL_RATE``, not a parameter)."""

TRACKING_TIME_CONSTANT_S = 0.04
"""Default of :attr:`CopterLimits.tracking_time_constant_s`, s (fitted to the SITL fixtures)."""

TAKEOFF_SPOOL_UP_S = 2.25
"""Seconds from NAV_TAKEOFF to lift-off on ArduCopter SITL (motor spool-up, MOT_SPOOL_TIME 0.5 s,
and the takeoff throttle ramp until the vehicle leaves the ground), measured on the fixtures."""

#: FCU parameter names per :class:`CopterLimits` field, newest generation first, with the factor
#: that turns the FCU's value into the field's SI unit (ArduPilot 4.7 renamed the WPNAV_* cm
#: parameters to WP_* SI ones and PSC_JERK_XY/Z to PSC_JERK_NE/D; this 4.7.0-dev build still has
#: the old names).
FCU_PARAM_NAMES: dict[str, tuple[tuple[str, float], ...]] = {
    "speed_limit_m_s": (("WP_SPD", 1.0), ("WPNAV_SPEED", 0.01)),
    "accel_limit_m_s2": (("WP_ACC", 1.0), ("WPNAV_ACCEL", 0.01)),
    "jerk_limit_m_s3": (("PSC_JERK_NE", 1.0), ("PSC_NE_JERK", 1.0), ("PSC_JERK_XY", 1.0)),
    "climb_rate_m_s": (("WP_SPD_UP", 1.0), ("WPNAV_SPEED_UP", 0.01)),
    "descent_rate_m_s": (("WP_SPD_DN", 1.0), ("WPNAV_SPEED_DN", 0.01)),
    "vertical_accel_limit_m_s2": (("WP_ACC_Z", 1.0), ("WPNAV_ACCEL_Z", 0.01)),
    "vertical_jerk_limit_m_s3": (("PSC_JERK_D", 1.0), ("PSC_D_JERK", 1.0), ("PSC_JERK_Z", 1.0)),
    "position_gain_1_s": (("PSC_NE_POS_P", 1.0), ("PSC_POSXY_P", 1.0)),
    "velocity_gain_1_s": (("PSC_NE_VEL_P", 1.0), ("PSC_VELXY_P", 1.0)),
}


@dataclass(frozen=True, slots=True)
class CopterLimits:
    """Controller limits and gains; defaults are ArduCopter's parameter defaults."""

    speed_limit_m_s: float = 10.0
    """Horizontal speed limit of position targets, m/s (``WPNAV_SPEED`` 1000 cm/s / ``WP_SPD``)."""
    accel_limit_m_s2: float = 2.5
    """Horizontal acceleration limit, m/s² (``WPNAV_ACCEL`` 250 cm/s² / ``WP_ACC``)."""
    climb_rate_m_s: float = 2.5
    """Maximum climb rate, m/s (``WPNAV_SPEED_UP`` 250 cm/s / ``WP_SPD_UP``)."""
    descent_rate_m_s: float = 1.5
    """Maximum descent rate, m/s (``WPNAV_SPEED_DN`` 150 cm/s / ``WP_SPD_DN``)."""
    vertical_accel_limit_m_s2: float = 2.5
    """Vertical acceleration limit, m/s² (``WPNAV_ACCEL_Z`` 250 cm/s² / ``WP_ACC_Z``)."""
    position_gain_1_s: float = 1.0
    """Gain of the simplified position hold (``PSC_POSXY_P`` = 1), 1/s: only used by
    :func:`sqrt_controller` callers; the shapers derive their gains from accel and jerk."""
    vertical_position_gain_1_s: float = 1.0
    """Altitude-to-climb-rate gain, 1/s (``PSC_POSZ_P`` = 1)."""
    yaw_rate_deg_s: float = 90.0
    """Maximum yaw rate when turning to a commanded heading, deg/s."""
    jerk_limit_m_s3: float | None = 5.0
    """Horizontal jerk limit of the input shaping, m/s³ (``PSC_JERK_XY`` / ``PSC_JERK_NE``).

    ``None`` selects the pre-calibration model (no jerk limit, no shaping: the velocity moves
    towards a square-root-controller demand at the acceleration limit), kept for callers that
    have not moved to the calibrated one yet."""
    vertical_jerk_limit_m_s3: float = 5.0
    """Vertical jerk limit of the input shaping, m/s³ (``PSC_JERK_Z`` / ``PSC_JERK_D``)."""
    brake_accel_limit_m_s2: float = BRAKE_DECEL_M_S2
    """BRAKE mode's deceleration limit, m/s² (firmware constant ``BRAKE_MODE_DECEL_RATE``)."""
    velocity_gain_1_s: float = 2.0
    """Velocity-error gain of the tracking loop, 1/s (``PSC_VELXY_P`` / ``PSC_NE_VEL_P`` = 2)."""
    tracking_time_constant_s: float = TRACKING_TIME_CONSTANT_S
    """How late the airframe's acceleration follows the controller's demand, s (attitude and
    thrust response; calibrated on SITL, no single FCU parameter)."""
    lean_accel_limit_m_s2: float = GRAVITY_M_S2 * math.tan(math.radians(30.0))
    """Largest horizontal acceleration the lean-angle limit allows, m/s² (``ANGLE_MAX`` 30°)."""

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
            "vertical_jerk_limit_m_s3",
            "brake_accel_limit_m_s2",
            "velocity_gain_1_s",
            "tracking_time_constant_s",
            "lean_accel_limit_m_s2",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"CopterLimits.{name} must be finite and > 0, got {value!r}")
        jerk = self.jerk_limit_m_s3
        if jerk is not None and not (math.isfinite(jerk) and jerk > 0.0):
            raise ValueError(f"CopterLimits.jerk_limit_m_s3 must be finite and > 0, got {jerk!r}")

    @classmethod
    def from_fcu_params(
        cls, params: Mapping[str, float], base: CopterLimits | None = None
    ) -> CopterLimits:
        """Limits from an ArduCopter parameter list (either naming generation, FCU units).

        For each field the first name of :data:`FCU_PARAM_NAMES` present in ``params`` wins;
        fields with no parameter keep ``base``'s value (default: ArduCopter's defaults). A zero
        ``WPNAV_ACCEL`` means "default" in the firmware (``get_wp_acceleration_cmss``) and keeps
        the base value too. The jerk limit is capped as ``AC_PosControl`` caps it for the
        acceleration limit (never above what ``ATC_ACCEL_R/P_MAX`` allow when those are in
        ``params``). Raises ``ValueError`` naming the parameter for a non-finite or negative
        value.
        """
        limits = base or cls()
        values: dict[str, float] = {}
        for field, names in FCU_PARAM_NAMES.items():
            for name, scale in names:
                if name not in params:
                    continue
                raw = float(params[name])
                if not math.isfinite(raw) or raw < 0.0:
                    raise ValueError(f"FCU parameter {name} = {raw!r} must be finite and >= 0")
                if raw > 0.0:
                    values[field] = raw * scale
                break
        limits = replace(limits, **values)
        snap_rad_s2 = _attitude_accel_limit_rad_s2(params)
        if snap_rad_s2 is not None and limits.jerk_limit_m_s3 is not None:
            # AC_PosControl::set_max_speed_accel_NE_m: jerk ≤ ½·√(accel · snap),
            # snap = angular acceleration limit · g.
            cap = 0.5 * math.sqrt(limits.accel_limit_m_s2 * snap_rad_s2 * GRAVITY_M_S2)
            limits = replace(limits, jerk_limit_m_s3=min(limits.jerk_limit_m_s3, cap))
        return limits


def _attitude_accel_limit_rad_s2(params: Mapping[str, float]) -> float | None:
    rates = [
        float(params[name]) for name in ("ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX") if name in params
    ]
    rates = [rate for rate in rates if math.isfinite(rate) and rate > 0.0]
    if not rates:
        return None
    return math.radians(min(rates) / 100.0)  # centi-degrees/s² → rad/s²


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
    accel_east_m_s2: float = 0.0
    """Shaped acceleration east, m/s² (the jerk-limited state of the input shaping)."""
    accel_north_m_s2: float = 0.0
    """Shaped acceleration north, m/s²."""
    accel_up_m_s2: float = 0.0
    """Shaped acceleration up, m/s²."""
    lead_east_m: float = 0.0
    """Where the shaped (desired) path is, east of the vehicle, m: the tracking error."""
    lead_north_m: float = 0.0
    """Shaped path north of the vehicle, m."""
    lead_velocity_east_m_s: float = 0.0
    """Shaped velocity minus the vehicle's, east, m/s."""
    lead_velocity_north_m_s: float = 0.0
    """Shaped velocity minus the vehicle's, north, m/s."""
    flown_accel_east_m_s2: float = 0.0
    """The vehicle's own acceleration east, m/s² (it follows the controller's demand late)."""
    flown_accel_north_m_s2: float = 0.0
    """The vehicle's own acceleration north, m/s²."""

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
    * ``"brake"``: decelerate to zero at BRAKE's limits and stay where it stops.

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


def sqrt_controller(error: float, gain: float, accel_limit: float, dt_s: float = 0.0) -> float:
    """ArduPilot's square-root controller: the rate that closes ``error`` without overshoot.

    Linear (``gain · error``) close to the target and ``sqrt(2 · a · (|e| − a / (2 · gain²)))``
    beyond ``a / gain²``, so that the demanded rate can always be cancelled within the second
    order limit ``accel_limit``. With ``dt_s > 0`` the rate is clamped to ``|error| / dt_s`` so one
    step never overshoots (``AP_Math/control.cpp``). Sign follows ``error``; units follow the
    arguments.
    """
    linear_limit = accel_limit / (gain * gain)
    magnitude = abs(error)
    if magnitude <= linear_limit:
        rate = gain * magnitude
    else:
        rate = math.sqrt(2.0 * accel_limit * (magnitude - linear_limit / 2.0))
    if dt_s > 0.0:
        rate = min(rate, magnitude / dt_s)
    return math.copysign(rate, error)


def _clip_vector(x: float, y: float, limit: float) -> tuple[float, float]:
    norm = math.hypot(x, y)
    if norm <= limit or norm == 0.0:
        return x, y
    scale = limit / norm
    return x * scale, y * scale


def _sqrt_controller_xy(
    x: float, y: float, gain: float, accel_limit: float, dt_s: float
) -> tuple[float, float]:
    length = math.hypot(x, y)
    if length <= 0.0:
        return 0.0, 0.0
    scale = sqrt_controller(length, gain, accel_limit, dt_s) / length
    return x * scale, y * scale


_CORNER_ACCELERATION_RATIO = 1.0 / math.sqrt(2.0)


def shape_vel_accel_xy(
    velocity_input: tuple[float, float],
    velocity: tuple[float, float],
    accel: tuple[float, float],
    accel_limit_m_s2: float,
    jerk_limit_m_s3: float,
    dt_s: float,
) -> tuple[float, float]:
    """ArduPilot's ``shape_vel_accel_xy`` (no feed-forward): the next jerk-limited acceleration.

    The acceleration that corrects the velocity error comes from a square-root controller with
    gain ``jerk / accel`` and second-order limit ``jerk``; it is clipped to ``accel_limit`` (with
    at most 1/√2 of it lateral to a non-zero velocity input, as the firmware reserves it for
    cross-track correction), and the acceleration moves towards it by at most ``jerk · dt``.
    Vectors are (east, north).
    """
    gain = jerk_limit_m_s3 / accel_limit_m_s2
    error_x = velocity_input[0] - velocity[0]
    error_y = velocity_input[1] - velocity[1]
    target_x, target_y = _sqrt_controller_xy(error_x, error_y, gain, jerk_limit_m_s3, dt_s)
    input_norm = math.hypot(*velocity_input)
    if input_norm == 0.0:
        target_x, target_y = _clip_vector(target_x, target_y, accel_limit_m_s2)
    else:
        unit_x, unit_y = velocity_input[0] / input_norm, velocity_input[1] / input_norm
        along = unit_x * target_x + unit_y * target_y
        cross_x, cross_y = target_x - unit_x * along, target_y - unit_y * along
        if along * along <= cross_x * cross_x + cross_y * cross_y:
            target_x, target_y = _clip_vector(target_x, target_y, accel_limit_m_s2)
        else:
            cross_x, cross_y = _clip_vector(
                cross_x, cross_y, _CORNER_ACCELERATION_RATIO * accel_limit_m_s2
            )
            along_limit = math.sqrt(
                max(0.0, accel_limit_m_s2**2 - cross_x * cross_x - cross_y * cross_y)
            )
            along = min(along_limit, max(-along_limit, along))
            target_x, target_y = cross_x + unit_x * along, cross_y + unit_y * along
    change_x, change_y = _clip_vector(
        target_x - accel[0], target_y - accel[1], jerk_limit_m_s3 * dt_s
    )
    return accel[0] + change_x, accel[1] + change_y


def shape_pos_vel_accel_xy(
    position_input: tuple[float, float],
    velocity_input: tuple[float, float],
    position: tuple[float, float],
    velocity: tuple[float, float],
    accel: tuple[float, float],
    speed_limit_m_s: float,
    accel_limit_m_s2: float,
    jerk_limit_m_s3: float,
    dt_s: float,
    limit_total: bool = False,
) -> tuple[float, float]:
    """ArduPilot's ``shape_pos_vel_accel_xy`` (no feed-forward accel): the next acceleration.

    The velocity that closes the position error comes from a square-root controller with gain
    ``jerk / (2·accel)`` and second-order limit ``accel / 2``, clipped to ``speed_limit``, plus
    ``velocity_input`` (the sum clipped again with ``limit_total``, as ArduPilot's argument of
    that name does); :func:`shape_vel_accel_xy` then shapes the acceleration towards it.
    """
    gain = 0.5 * jerk_limit_m_s3 / accel_limit_m_s2
    want_x, want_y = _sqrt_controller_xy(
        position_input[0] - position[0],
        position_input[1] - position[1],
        gain,
        0.5 * accel_limit_m_s2,
        dt_s,
    )
    want_x, want_y = _clip_vector(want_x, want_y, speed_limit_m_s)
    want = (want_x + velocity_input[0], want_y + velocity_input[1])
    if limit_total:
        want = _clip_vector(want[0], want[1], speed_limit_m_s)
    return shape_vel_accel_xy(want, velocity, accel, accel_limit_m_s2, jerk_limit_m_s3, dt_s)


def _shape_vel_accel(
    velocity_input: float,
    velocity: float,
    accel: float,
    accel_min: float,
    accel_max: float,
    jerk_limit: float,
    dt_s: float,
) -> float:
    """ArduPilot's one-axis ``shape_vel_accel`` (accel_min < 0 < accel_max)."""
    error = velocity_input - velocity
    gain = jerk_limit / (accel_max if error > 0.0 else -accel_min)
    target = sqrt_controller(error, gain, jerk_limit, dt_s)
    target = min(accel_max, max(accel_min, target))
    change = min(jerk_limit * dt_s, max(-jerk_limit * dt_s, target - accel))
    return accel + change


def _shape_pos_vel_accel(
    position_input: float,
    position: float,
    velocity: float,
    accel: float,
    velocity_min: float,
    velocity_max: float,
    accel_max: float,
    jerk_limit: float,
    dt_s: float,
) -> float:
    """ArduPilot's one-axis ``shape_pos_vel_accel`` with symmetric acceleration limits."""
    gain = 0.5 * jerk_limit / accel_max
    want = sqrt_controller(position_input - position, gain, 0.5 * accel_max, dt_s)
    want = min(velocity_max, max(velocity_min, want))
    return _shape_vel_accel(want, velocity, accel, -accel_max, accel_max, jerk_limit, dt_s)


def _wrap_deg(angle_deg: float) -> float:
    wrapped = angle_deg % 360.0
    # A tiny negative angle wraps to exactly 360.0 in floating point; keep [0, 360).
    return 0.0 if wrapped >= 360.0 else wrapped


def _turn_heading(current_deg: float, target_deg: float, max_change_deg: float) -> float:
    delta = (target_deg - current_deg + 180.0) % 360.0 - 180.0
    if abs(delta) <= max_change_deg:
        return _wrap_deg(target_deg)
    return _wrap_deg(current_deg + math.copysign(max_change_deg, delta))


def _next_heading(
    state: CopterState, command: MotionCommand, limits: CopterLimits, dt_s: float
) -> float:
    """The heading after ``dt_s``: towards the commanded one at the yaw-rate limit, if any."""
    if command.heading_deg is None or not math.isfinite(command.heading_deg):
        return state.heading_deg
    return _turn_heading(state.heading_deg, command.heading_deg, limits.yaw_rate_deg_s * dt_s)


def _speed_limit(command: MotionCommand, limits: CopterLimits) -> float:
    if command.speed_limit_m_s is not None and command.speed_limit_m_s > 0.0:
        return command.speed_limit_m_s
    return limits.speed_limit_m_s


def desired_horizontal_velocity(
    state: CopterState, command: MotionCommand, limits: CopterLimits
) -> tuple[float, float]:
    """The horizontal velocity (east, north) m/s the shaper steers towards, before shaping."""
    jerk = limits.jerk_limit_m_s3
    if jerk is None:
        return _legacy_desired_velocity(state, command, limits)
    speed_limit = _speed_limit(command, limits)
    if command.horizontal == "brake":
        return 0.0, 0.0
    if command.horizontal == "velocity":
        return _clip_vector(command.velocity_east_m_s, command.velocity_north_m_s, speed_limit)
    gain = 0.5 * jerk / limits.accel_limit_m_s2
    want_east, want_north = _sqrt_controller_xy(
        command.east_m - state.east_m,
        command.north_m - state.north_m,
        gain,
        0.5 * limits.accel_limit_m_s2,
        0.0,
    )
    want_east, want_north = _clip_vector(want_east, want_north, speed_limit)
    if command.horizontal == "position_velocity":
        want_east += command.velocity_east_m_s
        want_north += command.velocity_north_m_s
    return _clip_vector(want_east, want_north, speed_limit)


def _horizontal_accel(
    state: CopterState, command: MotionCommand, limits: CopterLimits, dt_s: float
) -> tuple[float, float]:
    jerk = limits.jerk_limit_m_s3
    assert jerk is not None  # the pre-calibration model never gets here
    velocity = (state.velocity_east_m_s, state.velocity_north_m_s)
    accel = (state.accel_east_m_s2, state.accel_north_m_s2)
    if command.horizontal == "brake":
        return shape_vel_accel_xy(
            (0.0, 0.0),
            velocity,
            accel,
            limits.brake_accel_limit_m_s2,
            jerk,
            dt_s,
        )
    speed_limit = _speed_limit(command, limits)
    if command.horizontal == "velocity":
        want = _clip_vector(command.velocity_east_m_s, command.velocity_north_m_s, speed_limit)
        return shape_vel_accel_xy(want, velocity, accel, limits.accel_limit_m_s2, jerk, dt_s)
    feed_forward = (
        (command.velocity_east_m_s, command.velocity_north_m_s)
        if command.horizontal == "position_velocity"
        else (0.0, 0.0)
    )
    return shape_pos_vel_accel_xy(
        (command.east_m, command.north_m),
        feed_forward,
        (state.east_m, state.north_m),
        velocity,
        accel,
        speed_limit,
        limits.accel_limit_m_s2,
        jerk,
        dt_s,
        # ArduCopter's GUIDED does not limit position + velocity targets' total speed
        # (limit_output false); the simulator does, like its velocity targets: the speed limit
        # stays a hard bound of what the service can command.
        limit_total=True,
    )


def _vertical_accel(
    state: CopterState, command: MotionCommand, limits: CopterLimits, dt_s: float
) -> float:
    accel_max = limits.vertical_accel_limit_m_s2
    jerk = limits.vertical_jerk_limit_m_s3
    if command.vertical == "climb_rate":
        rate = min(limits.climb_rate_m_s, max(-limits.descent_rate_m_s, command.velocity_up_m_s))
        return _shape_vel_accel(
            rate, state.velocity_up_m_s, state.accel_up_m_s2, -accel_max, accel_max, jerk, dt_s
        )
    return _shape_pos_vel_accel(
        command.up_m,
        state.up_m,
        state.velocity_up_m_s,
        state.accel_up_m_s2,
        -limits.descent_rate_m_s,
        limits.climb_rate_m_s,
        accel_max,
        jerk,
        dt_s,
    )


def step(
    state: CopterState,
    command: MotionCommand,
    dt_s: float,
    limits: CopterLimits,
    disturbance_east_m_s: float = 0.0,
    disturbance_north_m_s: float = 0.0,
) -> CopterState:
    """Advance the copter by ``dt_s`` seconds under ``command``.

    As ``AC_PosControl`` does each loop: the shaped (desired) path moves on with its acceleration
    and the shaper computes the next one from the command (bounded by the acceleration limit,
    changing by at most ``jerk · dt``); the position and velocity loops turn the vehicle's
    distance from that path into an extra acceleration demand, which the airframe follows with
    ``tracking_time_constant_s``. ``disturbance_*`` (m/s, e.g. a wind gust) moves the vehicle
    on top of its controlled velocity; the loops then see the displacement and correct it,
    which is how a real copter rejects wind.
    """
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    if limits.jerk_limit_m_s3 is None:
        return _legacy_step(
            state, command, dt_s, limits, disturbance_east_m_s, disturbance_north_m_s
        )
    if command.vertical == "ground":
        return CopterState(
            east_m=state.east_m, north_m=state.north_m, heading_deg=state.heading_deg
        )

    falling = command.vertical == "fall"
    half_dt2 = 0.5 * dt_s * dt_s
    if falling:
        return _fall(state, dt_s, disturbance_east_m_s, disturbance_north_m_s, command, limits)

    # 1. The shaped (desired) path moves on with its own acceleration.
    desired_east = state.east_m + state.lead_east_m
    desired_north = state.north_m + state.lead_north_m
    desired_ve = state.velocity_east_m_s + state.lead_velocity_east_m_s
    desired_vn = state.velocity_north_m_s + state.lead_velocity_north_m_s
    desired_east += desired_ve * dt_s + state.accel_east_m_s2 * half_dt2
    desired_north += desired_vn * dt_s + state.accel_north_m_s2 * half_dt2
    desired_ve += state.accel_east_m_s2 * dt_s
    desired_vn += state.accel_north_m_s2 * dt_s
    # 2. The vehicle moves on with its own acceleration (plus any disturbance).
    east = (
        state.east_m
        + state.velocity_east_m_s * dt_s
        + state.flown_accel_east_m_s2 * half_dt2
        + disturbance_east_m_s * dt_s
    )
    north = (
        state.north_m
        + state.velocity_north_m_s * dt_s
        + state.flown_accel_north_m_s2 * half_dt2
        + disturbance_north_m_s * dt_s
    )
    velocity_east = state.velocity_east_m_s + state.flown_accel_east_m_s2 * dt_s
    velocity_north = state.velocity_north_m_s + state.flown_accel_north_m_s2 * dt_s
    up = state.up_m + state.velocity_up_m_s * dt_s + state.accel_up_m_s2 * half_dt2
    velocity_up = state.velocity_up_m_s + state.accel_up_m_s2 * dt_s
    # 3. The input shaping acts on the desired path (AC_PosControl's pos/vel/accel_desired).
    desired = replace(
        state,
        east_m=desired_east,
        north_m=desired_north,
        up_m=up,
        velocity_east_m_s=desired_ve,
        velocity_north_m_s=desired_vn,
        velocity_up_m_s=velocity_up,
    )
    next_accel_east, next_accel_north = _horizontal_accel(desired, command, limits, dt_s)
    next_accel_up = _vertical_accel(desired, command, limits, dt_s)
    # 4. The position and velocity loops (PSC_POSXY_P, PSC_VELXY_P) turn the tracking error
    #    into an acceleration demand on top of the shaped one; the airframe follows it late.
    gain_v = limits.velocity_gain_1_s
    gain_p = limits.position_gain_1_s
    demand_east = next_accel_east + gain_v * (
        desired_ve - velocity_east + gain_p * (desired_east - east)
    )
    demand_north = next_accel_north + gain_v * (
        desired_vn - velocity_north + gain_p * (desired_north - north)
    )
    demand_east, demand_north = _clip_vector(
        demand_east, demand_north, limits.lean_accel_limit_m_s2
    )
    follow = 1.0 - math.exp(-dt_s / limits.tracking_time_constant_s)
    flown_east = state.flown_accel_east_m_s2 + (demand_east - state.flown_accel_east_m_s2) * follow
    flown_north = (
        state.flown_accel_north_m_s2 + (demand_north - state.flown_accel_north_m_s2) * follow
    )
    if up <= 0.0:
        up = 0.0
        velocity_up = max(velocity_up, 0.0)
        next_accel_up = max(next_accel_up, 0.0)

    heading = _next_heading(state, command, limits, dt_s)

    return CopterState(
        east_m=east,
        north_m=north,
        up_m=up,
        velocity_east_m_s=velocity_east,
        velocity_north_m_s=velocity_north,
        velocity_up_m_s=velocity_up,
        heading_deg=heading,
        accel_east_m_s2=next_accel_east,
        accel_north_m_s2=next_accel_north,
        accel_up_m_s2=next_accel_up,
        lead_east_m=desired_east - east,
        lead_north_m=desired_north - north,
        lead_velocity_east_m_s=desired_ve - velocity_east,
        lead_velocity_north_m_s=desired_vn - velocity_north,
        flown_accel_east_m_s2=flown_east,
        flown_accel_north_m_s2=flown_north,
    )


def reinitialise_controller(state: CopterState) -> CopterState:
    """The state as a mode change leaves it (``AC_PosControl::init_NE_controller``).

    The shaped path restarts where the vehicle is, at its velocity, with zero shaped
    acceleration (the vehicle's own acceleration carries on). ArduCopter does this on entering
    GUIDED, BRAKE, LOITER …
    """
    return replace(
        state,
        accel_east_m_s2=0.0,
        accel_north_m_s2=0.0,
        lead_east_m=0.0,
        lead_north_m=0.0,
        lead_velocity_east_m_s=0.0,
        lead_velocity_north_m_s=0.0,
    )


def _fall(
    state: CopterState,
    dt_s: float,
    disturbance_east_m_s: float,
    disturbance_north_m_s: float,
    command: MotionCommand,
    limits: CopterLimits,
) -> CopterState:
    """Disarmed in the air: ballistic, horizontal velocity kept, until the ground."""
    east = state.east_m + (state.velocity_east_m_s + disturbance_east_m_s) * dt_s
    north = state.north_m + (state.velocity_north_m_s + disturbance_north_m_s) * dt_s
    up = state.up_m + state.velocity_up_m_s * dt_s - 0.5 * GRAVITY_M_S2 * dt_s * dt_s
    velocity_up = state.velocity_up_m_s - GRAVITY_M_S2 * dt_s
    velocity_east, velocity_north = state.velocity_east_m_s, state.velocity_north_m_s
    if up <= 0.0:
        up = 0.0
        velocity_up = 0.0
        velocity_east = velocity_north = 0.0
    heading = _next_heading(state, command, limits, dt_s)
    return CopterState(
        east_m=east,
        north_m=north,
        up_m=up,
        velocity_east_m_s=velocity_east,
        velocity_north_m_s=velocity_north,
        velocity_up_m_s=velocity_up,
        heading_deg=heading,
    )


# ----------------------------------------------------------------- the pre-calibration model
def _approach(current: float, desired: float, max_change: float) -> float:
    if desired > current:
        return min(desired, current + max_change)
    return max(desired, current - max_change)


def _legacy_desired_velocity(
    state: CopterState, command: MotionCommand, limits: CopterLimits
) -> tuple[float, float]:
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


def _legacy_climb_rate(state: CopterState, command: MotionCommand, limits: CopterLimits) -> float:
    if command.vertical == "climb_rate":
        rate = command.velocity_up_m_s
    else:  # altitude
        rate = sqrt_controller(
            command.up_m - state.up_m,
            limits.vertical_position_gain_1_s,
            limits.vertical_accel_limit_m_s2,
        )
    return min(limits.climb_rate_m_s, max(-limits.descent_rate_m_s, rate))


def _legacy_step(
    state: CopterState,
    command: MotionCommand,
    dt_s: float,
    limits: CopterLimits,
    disturbance_east_m_s: float = 0.0,
    disturbance_north_m_s: float = 0.0,
) -> CopterState:
    """The pre-calibration model: velocity accel-limited, no jerk (``jerk_limit_m_s3=None``)."""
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
        want_east, want_north = _legacy_desired_velocity(state, command, limits)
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
            _legacy_climb_rate(state, command, limits),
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

    heading = _next_heading(state, command, limits, dt_s)

    return CopterState(
        east_m=east,
        north_m=north,
        up_m=up,
        velocity_east_m_s=velocity_east,
        velocity_north_m_s=velocity_north,
        velocity_up_m_s=velocity_up,
        heading_deg=heading,
    )


_ANALYSIS_DT_S = 0.0025
"""Step of the helper simulations below, s (ArduCopter's 400 Hz loop)."""


def _stop_from(
    speed_m_s: float, limits: CopterLimits, horizontal: Literal["velocity", "brake"]
) -> tuple[float, float]:
    """(distance m, time s) to stop from steady ``speed_m_s`` north under a zero command."""
    state = CopterState(up_m=10.0, velocity_north_m_s=speed_m_s)
    command = MotionCommand(horizontal=horizontal, vertical="altitude", up_m=10.0)
    elapsed = 0.0
    limit_s = 60.0 + 10.0 * speed_m_s
    while elapsed < limit_s:
        state = step(state, command, _ANALYSIS_DT_S, limits)
        elapsed += _ANALYSIS_DT_S
        if abs(state.velocity_north_m_s) < 1e-3 and abs(state.accel_north_m_s2) < 1e-2:
            break
    return state.north_m, elapsed


def stopping_distance_m(
    speed_m_s: float, limits: CopterLimits, mode: Literal["guided", "brake"] = "guided"
) -> float:
    """Distance, m, the shaped controller flies from steady ``speed_m_s`` to a stop.

    ``mode="guided"``: a zero velocity setpoint in GUIDED (what the law, the adapter's deadman and
    ``GUID_TIMEOUT`` do): the acceleration limit with the jerk-limited ramp.
    ``mode="brake"``: BRAKE (MAVSDK ``hold()``), 7.5 m/s² and the same jerk limit.
    Equals ``speed · response_lag_s + speed² / (2 · braking_deceleration_m_s2)``.
    """
    if not (math.isfinite(speed_m_s) and speed_m_s >= 0.0):
        raise ValueError(f"speed_m_s must be finite and >= 0, got {speed_m_s!r}")
    if speed_m_s == 0.0:
        return 0.0
    distance, _ = _stop_from(speed_m_s, limits, "velocity" if mode == "guided" else "brake")
    return distance


def braking_deceleration_m_s2(
    limits: CopterLimits, mode: Literal["guided", "brake"] = "guided"
) -> float:
    """The constant deceleration, m/s², of the speed bound's ``v²/(2a)`` term.

    GUIDED: ``WPNAV_ACCEL`` / ``WP_ACC``; BRAKE: the firmware's 7.5 m/s². The jerk-limited
    ramp on top of it is :func:`response_lag_s`.
    """
    return limits.accel_limit_m_s2 if mode == "guided" else limits.brake_accel_limit_m_s2


def response_lag_s(
    limits: CopterLimits,
    speed_m_s: float = 2.0,
    mode: Literal["guided", "brake"] = "guided",
) -> float:
    """How late, s, the vehicle follows a velocity setpoint: the τ of ``v·τ + v²/(2a)``.

    Defined so that stopping from ``speed_m_s`` flies exactly
    ``speed · τ + speed² / (2 · braking_deceleration_m_s2)``: τ is the distance the shaped
    controller flies beyond a constant-deceleration stop, divided by the speed. It grows with
    ``accel / jerk`` (the jerk-limited ramps at both ends) and with the square-root controller's
    soft approach. Always ≥ 0.
    """
    if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
        raise ValueError(f"speed_m_s must be finite and > 0, got {speed_m_s!r}")
    decel = braking_deceleration_m_s2(limits, mode)
    distance = stopping_distance_m(speed_m_s, limits, mode)
    return max(0.0, (distance - speed_m_s * speed_m_s / (2.0 * decel)) / speed_m_s)


def time_to_fraction_s(
    speed_change_m_s: float, limits: CopterLimits, fraction: float = 0.9
) -> float:
    """Time, s, a GUIDED velocity step from hover takes to reach ``fraction`` of the new speed.

    The model's 90 % rise time for a step of ``speed_change_m_s``.
    """
    if not (math.isfinite(speed_change_m_s) and speed_change_m_s > 0.0):
        raise ValueError(f"speed_change_m_s must be finite and > 0, got {speed_change_m_s!r}")
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction must be in (0, 1), got {fraction!r}")
    state = CopterState(up_m=10.0)
    command = MotionCommand(
        horizontal="velocity", vertical="altitude", up_m=10.0, velocity_north_m_s=speed_change_m_s
    )
    elapsed = 0.0
    while state.velocity_north_m_s < fraction * speed_change_m_s and elapsed < 60.0:
        state = step(state, command, _ANALYSIS_DT_S, limits)
        elapsed += _ANALYSIS_DT_S
    return elapsed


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

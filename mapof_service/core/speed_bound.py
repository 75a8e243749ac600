"""The speed bound: how fast a drone may fly so that the law can still keep r_m (pure, floats).

Two drones closing head-on, each at ``v``: what they see is up to the latency budget ``L`` old,
each vehicle follows a new setpoint only ``τ`` late (its response lag), then each brakes at ``a``.
From the moment they come within the law's acting distance ``D_act`` the gap shrinks by
``2·v·(L + τ)`` before either starts to brake and by ``2 · v²/(2a) = v²/a`` while both brake:

    2·v·(L + τ) + v²/a ≤ D_act − r_m             (peer, the binding case)
    v·(L + τ) + v²/(2a) ≤ D_act − r_m            (static obstacle)

A law that acts earlier earns a higher speed through a larger ``D_act``, never through a smaller
``τ``: ``τ`` and ``a`` describe the vehicle (the calibrated copter model's
``core.copter.response_lag_s``, floored by the lag measured on SITL, ``velocity_response_lag_s``
below, both from the autopilot's acceleration and jerk limits), not the law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

ARDUCOPTER_ACCEL_M_S2 = 2.5
"""ArduCopter's default horizontal acceleration limit of GUIDED (``WPNAV_ACCEL`` 250 cm/s²)."""
ARDUCOPTER_JERK_M_S3 = 5.0
"""ArduCopter's default horizontal jerk limit of the position controller (``PSC_JERK_XY``)."""
ARDUCOPTER_VELOCITY_LOOP_LAG_S = 0.75
"""The part of ArduCopter's lag behind a velocity setpoint that the jerk ramp does not explain, s.

Real ArduCopter 4.7.0-dev SITL followed the service's velocity setpoints about 1.0 s late at the
default limits (shared notes ardupilot-sitl.md); the jerk-limited acceleration ramp accounts for
``a / (2·j)`` = 0.25 s of it, the velocity and attitude loops for the rest.
"""


def velocity_response_lag_s(accel_m_s2: float, jerk_m_s3: float) -> float:
    """ArduCopter's lag behind the service's velocity setpoints as measured on SITL, s.

    ``τ = ARDUCOPTER_VELOCITY_LOOP_LAG_S + a / (2·j)``: a lower jerk limit ramps the acceleration
    in more slowly and so delays the response (1.0 s at ArduCopter's defaults, what SITL showed
    in the crossing). The speed bound uses it as a floor under the calibrated model's stopping
    lag (0.39-0.49 s at the defaults), which does not yet reproduce that 1 s. Raises
    ``ValueError`` naming a non-positive or non-finite argument.
    """
    for name, value in (("accel_m_s2", accel_m_s2), ("jerk_m_s3", jerk_m_s3)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name}={value!r} must be a positive number")
    return ARDUCOPTER_VELOCITY_LOOP_LAG_S + accel_m_s2 / (2.0 * jerk_m_s3)


@dataclass(frozen=True, slots=True)
class SpeedBoundTerms:
    """The quantities the speed bound is computed from."""

    latency_s: float
    """L: worst-case age of what the law acts on, s."""
    response_lag_s: float
    """τ: how late the vehicle follows a new setpoint, s."""
    accel_m_s2: float
    """a: the vehicle's braking acceleration, m/s²."""
    acting_distance_m: float
    """D_act: the distance at which the law starts to act, m."""
    security_radius_m: float
    """r_m: the distance that must never be entered, m."""

    def __post_init__(self) -> None:
        for name in ("latency_s", "response_lag_s", "acting_distance_m", "security_radius_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"SpeedBoundTerms.{name}={value!r} must be finite and >= 0")
        if not (math.isfinite(self.accel_m_s2) and self.accel_m_s2 > 0.0):
            raise ValueError(f"SpeedBoundTerms.accel_m_s2={self.accel_m_s2!r} must be > 0")

    @property
    def margin_m(self) -> float:
        """D_act − r_m: the room the law has to stop in, m."""
        return self.acting_distance_m - self.security_radius_m

    @property
    def delay_s(self) -> float:
        """L + τ: how long a closing drone keeps its speed before it brakes, s."""
        return self.latency_s + self.response_lag_s

    def peer_closing_m(self, speed_m_s: float) -> float:
        """Distance two drones at ``speed_m_s`` close before they stop: 2·v·(L+τ) + v²/a, m."""
        return 2.0 * speed_m_s * self.delay_s + speed_m_s * speed_m_s / self.accel_m_s2

    def static_closing_m(self, speed_m_s: float) -> float:
        """Distance a drone closes on a static obstacle before it stops: v·(L+τ) + v²/(2a), m."""
        return speed_m_s * self.delay_s + speed_m_s * speed_m_s / (2.0 * self.accel_m_s2)

    @property
    def peer_limit_m_s(self) -> float:
        """Largest speed with ``peer_closing_m(v) ≤ margin_m``, m/s (0 when there is no room)."""
        # v²/a + 2·d·v − m = 0  ⇒  v = a·(−d + √(d² + m/a))
        return _positive_root(self.accel_m_s2, self.delay_s, self.margin_m / self.accel_m_s2)

    @property
    def static_limit_m_s(self) -> float:
        """Largest speed with ``static_closing_m(v) ≤ margin_m``, m/s (0 when there is no room)."""
        # v²/(2a) + d·v − m = 0  ⇒  v = a·(−d + √(d² + 2·m/a))
        return _positive_root(self.accel_m_s2, self.delay_s, 2.0 * self.margin_m / self.accel_m_s2)

    @property
    def largest_safe_speed_m_s(self) -> float:
        """The smaller of the peer and the static-obstacle limit, m/s."""
        return min(self.peer_limit_m_s, self.static_limit_m_s)


def _positive_root(accel: float, delay: float, scaled_margin: float) -> float:
    if scaled_margin <= 0.0:
        return 0.0
    # a·(√(d² + s) − d), written as a·s / (√(d² + s) + d) to stay exact for a tiny s.
    return accel * scaled_margin / (math.sqrt(delay * delay + scaled_margin) + delay)

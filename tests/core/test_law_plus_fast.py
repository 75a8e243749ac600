"""mapof_plus's per-tick helpers on plain floats give the commands their numpy versions gave.

Issue 12 §5 (round 3) moved the tick's static-disc geometry off numpy (a cold numpy call on a
few elements costs more than the whole law). ``NumpyReferenceLaw`` keeps those helpers as they
were, on arrays; the law and the reference must agree bit for bit, call after call.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import REGION_AVOID_P1, MapofParams, PaperConditionWarning
from mapof_service.core.law_plus import (
    MapofPlusLaw,
    MapofPlusParams,
    PeerState,
    _allowed_closing,
    _Predicted,
    _wrap,
    plan_route,
)

with warnings.catch_warnings():
    warnings.simplefilter("ignore", PaperConditionWarning)
    PARAMS = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=3, r_d=6, temp_target_distance_m=8)


def _numpy_first_blocking(
    wx: np.ndarray, wy: np.ndarray, dx: float, dy: float, security: np.ndarray, mask: np.ndarray
) -> int:
    length_sq = dx * dx + dy * dy
    t = np.clip((wx * dx + wy * dy) / length_sq, 0.0, 1.0)
    qx = wx - t * dx
    qy = wy - t * dy
    blocking = (qx * qx + qy * qy < security * security) & mask
    if not blocking.any():
        return -1
    candidates = np.flatnonzero(blocking)
    return int(candidates[np.argmin(t[candidates])])


def _numpy_angular_extent(
    members: Sequence[int],
    wx: np.ndarray,
    wy: np.ndarray,
    radius: np.ndarray,
    heading: float,
    tangent_cone: bool,
) -> tuple[float, float]:
    left, right = -math.inf, math.inf
    for index in members:
        ox, oy = float(wx[index]), float(wy[index])
        distance = math.hypot(ox, oy)
        r = float(radius[index])
        if distance <= r:
            half = math.pi / 2.0
        elif tangent_cone:
            half = math.asin(r / distance)
        else:
            half = math.atan(r / distance)
        centre = _wrap(math.atan2(oy, ox) - heading)
        left = max(left, centre + half)
        right = min(right, centre - half)
    return left, right


class NumpyReferenceLaw(MapofPlusLaw):
    """mapof_plus with the static-disc helpers on numpy arrays, as before round 3."""

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        data = np.array([tuple(o) for o in self.obstacles], dtype=float).reshape(-1, 3)
        return data[:, 0].copy(), data[:, 1].copy(), self.params.r_m + data[:, 2]

    def _offsets(self, px: float, py: float) -> int | None:
        ox, oy, security = self._arrays()
        off_x = px - ox
        off_y = py - oy
        distance = np.sqrt(off_x * off_x + off_y * off_y)
        self._numpy_near = (off_x, off_y, distance)
        self._near = list(
            zip(off_x.tolist(), off_y.tolist(), distance.tolist(), security.tolist(), strict=True)
        )
        depth = security - distance
        index = int(depth.argmax())
        return index if depth[index] > 0.0 else None

    def _furthest_visible(self, position: Vec2, points: Sequence[Vec2]) -> int | None:
        array = np.array(points, dtype=float).reshape(-1, 2)
        if not len(array):
            return None
        if not self.obstacles:
            return len(array) - 1
        _, _, security = self._arrays()
        px, py = position
        dx = array[:, 0:1] - px
        dy = array[:, 1:2] - py
        length_sq = dx * dx + dy * dy
        radius = security + 0.5 * self.plus.route_margin_m
        off_x, off_y, distance = self._numpy_near
        near = np.flatnonzero(distance < math.sqrt(float(length_sq.max())) + radius)
        if not len(near):
            return len(array) - 1
        wx = -off_x[near]
        wy = -off_y[near]
        t = np.clip((wx * dx + wy * dy) / np.maximum(length_sq, 1e-12), 0.0, 1.0)
        qx = wx - t * dx
        qy = wy - t * dy
        limit = radius[near]
        clear = ~((qx * qx + qy * qy) < limit * limit).any(axis=1)
        indices = np.flatnonzero(clear)
        return int(indices[-1]) if len(indices) else None

    def _static_constraints(self, hard: list[tuple[float, float, float]], reach: float) -> bool:
        plus = self.plus
        lag = plus.response_lag_s
        brake = plus.accel_limit_m_s2 * plus.braking_fraction
        _, _, security = self._arrays()
        off_x, off_y, distance = self._numpy_near
        gap = distance - security - plus.static_margin_m
        escaping = False
        for index in np.flatnonzero(gap < reach).tolist():
            d = float(distance[index])
            if d > 0.0:
                nx, ny = float(off_x[index]) / d, float(off_y[index]) / d
            else:
                nx, ny = 1.0, 0.0
            h = float(gap[index])
            hard.append((nx, ny, -_allowed_closing(h, lag, brake, plus.max_speed_m_s)))
            escaping = escaping or h < 0.0
        return escaping

    def _avoid_static(
        self, position: Vec2, target: Vec2, hovering: Sequence[_Predicted]
    ) -> tuple[Vec2, int, str] | None:
        statics_x, statics_y, statics_security = self._arrays()
        if hovering:
            ox = np.concatenate((statics_x, [p.x for p in hovering]))
            oy = np.concatenate((statics_y, [p.y for p in hovering]))
            security = np.concatenate((statics_security, [p.separation_m for p in hovering]))
        elif self.obstacles:
            ox, oy, security = statics_x, statics_y, statics_security
        else:
            return None
        px, py = position
        dx, dy = target[0] - px, target[1] - py
        length_sq = dx * dx + dy * dy
        if length_sq == 0.0:
            return None
        wx = ox - px
        wy = oy - py
        detect = self.params.r_d + (security - self.params.r_m)
        in_range = wx * wx + wy * wy < detect * detect
        first = _numpy_first_blocking(wx, wy, dx, dy, security, in_range)
        if first < 0:
            return None
        heading = math.atan2(dy, dx)
        members = self._numpy_members(first, ox, oy, security)
        static_count = len(self.obstacles)
        for _ in range(3):
            left, right = _numpy_angular_extent(
                members, wx, wy, security + self.plus.route_margin_m, heading,
                self.plus.tangent_cone,
            )
            key = min(
                f"s{i:04d}" if i < static_count else f"p{hovering[i - static_count].uav_id}"
                for i in members
            )
            side = self._choose_side(key, left, right)
            angle = heading + (left if side == REGION_AVOID_P1 else right)
            reach = max(self.plus.lookahead_m, math.sqrt(length_sq))
            ax_, ay_ = math.cos(angle) * reach, math.sin(angle) * reach
            outside = np.ones(len(security), dtype=bool)
            outside[members] = False
            other = _numpy_first_blocking(wx, wy, ax_, ay_, security, in_range & outside)
            if other < 0 or not self.plus.clusters:
                break
            members = sorted(set(members) | set(self._numpy_members(other, ox, oy, security)))
        return Vec2(px + ax_, py + ay_), side, key

    def _numpy_members(
        self, first: int, ox: np.ndarray, oy: np.ndarray, security: np.ndarray
    ) -> list[int]:
        if not self.plus.clusters:
            return [first]
        if len(security) == len(self.obstacles):
            return self._members[self._cluster[first]]
        members, frontier = {first}, [first]
        while frontier:
            index = frontier.pop()
            gap = np.hypot(ox - ox[index], oy - oy[index]) - security - security[index]
            for raw in np.flatnonzero(gap < 0.0):
                if int(raw) not in members:
                    members.add(int(raw))
                    frontier.append(int(raw))
        return sorted(members)


coordinate = st.floats(-15.0, 15.0)
obstacle = st.builds(Obstacle, coordinate, coordinate, st.sampled_from([0.0, 0.5, 1.5]))
peer = st.tuples(
    coordinate, coordinate, st.floats(-2.0, 2.0), st.floats(-2.0, 2.0),
    st.sampled_from([0.0, 0.1]), st.booleans(), st.booleans(),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    obstacles=st.lists(obstacle, max_size=8),
    peers=st.lists(peer, max_size=3),
    start=st.tuples(st.floats(-25.0, -18.0), st.floats(-8.0, 8.0)),
    goal=st.tuples(st.floats(18.0, 25.0), st.floats(-8.0, 8.0)),
    features=st.fixed_dictionaries(
        {"clusters": st.booleans(), "tangent_cone": st.booleans(), "route": st.booleans()}
    ),
    jumps=st.lists(st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0)), min_size=1, max_size=3),
)
def test_plain_float_helpers_command_as_the_numpy_ones_did(
    obstacles: list[Obstacle],
    peers: list[tuple[float, float, float, float, float, bool, bool]],
    start: tuple[float, float],
    goal: tuple[float, float],
    features: dict[str, bool],
    jumps: list[tuple[float, float]],
) -> None:
    """Any statics, peers (hovering too), route or none: every command equals the numpy one."""
    plus = MapofPlusParams(**features)
    fast, reference = MapofPlusLaw(PARAMS, plus, "uav1"), NumpyReferenceLaw(PARAMS, plus, "uav1")
    target = Vec2(*goal)
    for law in (fast, reference):
        law.set_static_obstacles(obstacles)
        law.set_route(plan_route(Vec2(*start), target, obstacles, PARAMS, plus))
    position, velocity = Vec2(*start), Vec2(0.0, 0.0)
    states = [
        PeerState(f"uav{j + 2}", Vec2(x, y), Vec2(vx, vy) if moving else Vec2(0.0, 0.0), age,
                  0.5, cooperative)
        for j, (x, y, vx, vy, age, moving, cooperative) in enumerate(peers)
    ]
    for step in range(45):
        if step % 15 == 14:  # pushed off the route: string pulling and re-plans
            dx, dy = jumps[(step // 15) % len(jumps)]
            position = Vec2(position.x + dx, position.y + dy)
        expected = reference.command(position, velocity, target, states)
        assert fast.command(position, velocity, target, states) == expected, step
        velocity = expected.velocity
        position = Vec2(position.x + 0.25 * velocity.x, position.y + 0.25 * velocity.y)
        states = [s._replace(position=Vec2(s.position.x + 0.25 * s.velocity.x,
                                           s.position.y + 0.25 * s.velocity.y)) for s in states]


def test_replaced_parameters_reach_the_derived_radii() -> None:
    """law.plus / law.params replaced after set-up: commands still equal the numpy ones."""
    obstacles = [Obstacle(0.0, 0.4, 0.5), Obstacle(4.0, -3.0, 0.0)]
    fast, reference = MapofPlusLaw(PARAMS, MapofPlusParams(), "uav1"), NumpyReferenceLaw(
        PARAMS, MapofPlusParams(), "uav1"
    )
    for law in (fast, reference):
        law.set_static_obstacles(obstacles)
        law.plus = MapofPlusParams(route_margin_m=2.0, tangent_cone=False)
        law.params = PARAMS.model_copy(update={"r_d": 9.0})
    position, goal, modes = Vec2(-9.0, 0.0), Vec2(9.0, 0.0), set()
    for _ in range(30):
        expected = reference.command(position, Vec2(0.0, 0.0), goal)
        assert fast.command(position, Vec2(0.0, 0.0), goal) == expected
        modes.add(expected.mode)
        step = expected.velocity
        position = Vec2(position.x + 0.3 * step.x, position.y + 0.3 * step.y)
    assert "avoid_static" in modes  # the replaced radii were used

"""``mapof_plus``: the fleet-grade MAPOF law (pure, I/O-free).

The paper's law steers one drone around the nearest obstacle; ``mapof_plus`` keeps its idea (a
partition of the plane, an attraction to a temporary target on the chosen side) and adds what a
fleet needs. Each addition has a switch in ``MapofPlusParams`` so it can be turned off for
ablation (docs/mapof-law.md, "mapof_plus"):

``route``
    The shortest collision-free route around the known static obstacles' inflated discs
    (``r_m + radius + route_margin_m``; core/shortest_path.py), flown by pure pursuit: the
    temporary target is the point ``lookahead_m`` further along the route. Planned by
    ``plan_route`` (pure, milliseconds: run it off the control loop) only when the goal or the
    obstacle set changes, or when the drone was pushed more than ``replan_deviation_m`` off it.
``clusters`` / ``tangent_cone``
    The obstacle that blocks the straight way to the current target (not merely the nearest),
    overlapping security circles as one cluster, and the shadow as the true tangent cone of the
    inflated disc (``sin θ = R / D``; the paper's ``tan θ`` leaves a sliver from which the straight
    line still cuts the circle). The temporary target lies on the tangent outside every circle.
``peer_intent``
    Peers are predicted from their published velocity (position advanced by the message age), the
    closest approach over ``horizon_s`` decides whether one is in conflict, and the radius grows by
    ``position_uncertainty_m`` plus the distance the peer may have flown since its message.
``reciprocal``
    Both drones apply the same rule: pass on the right (each turns its relative velocity to the
    right edge of the other's collision cone, and takes half the change); a drone whose direction
    to the other is undefined breaks the tie by id. A peer that does not cooperate is passed on
    the nearer side with all of the change (a hovering one is a disc of the static layer).
    Without the switch each drone picks the nearer side and takes all the change.
``safety_filter``
    The last line: the commanded velocity is the one nearest the nominal velocity that satisfies,
    for every peer and static obstacle near enough to matter, a half-plane constraint
    ``n·v >= b`` keeping the separation above ``r_m + safety_margin_m`` (static obstacles:
    ``static_margin_m``) given the drone's response
    lag and braking acceleration; solved exactly by the incremental 2-D linear program RVO2 uses
    (closed-form, no iterations). Inside the separation the constraint demands a separating speed
    proportional to the depth, so the escape never vanishes (not even with a peer right on top).
    When the constraints cannot all hold, the velocity with the least worst violation is taken
    (static obstacles stay hard); braking is always feasible unless an escape is demanded.

Output: ``PlusCommand.velocity`` is a horizontal velocity command, m/s, east/north in the local
frame. The paper's second-order model (eqs. 9-10) consumes it as the force ``F = k_d · v``
(its steady state is then exactly ``v``, reached with the time constant ``m / k_d``);
core/copter.py as ``MotionCommand(horizontal="velocity", velocity_east_m_s=v.x,
velocity_north_m_s=v.y)``; the service sends it as a velocity setpoint (NED north = ``v.y``,
east = ``v.x``) or, in position modes, as the target ``ξ + v · position_lookahead_s``.

Typical use (one ``MapofPlusLaw`` per drone)::

    law = MapofPlusLaw(params, plus, uav_id="uav1")
    law.set_static_obstacles(obstacles)                 # clusters; cheap
    law.set_route(plan_route(start, goal, obstacles, params, plus))   # off the loop
    command = law.command(position, velocity, goal, peers)   # every tick
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal, NamedTuple

from pydantic import BaseModel, ConfigDict, Field

from mapof_service.core.geometry import NonFiniteInputError, Obstacle, Vec2
from mapof_service.core.law import (
    REGION_ATTRACT,
    REGION_AVOID_P1,
    REGION_AVOID_P2,
    REGION_REPEL,
    MapofParams,
)
from mapof_service.core.shortest_path import Disc, shortest_path

Mode = Literal["goal", "route", "avoid_static", "avoid_peer", "filtered", "escape", "hold_short"]
"""What shaped the command: flying to the goal, along the route, around a static cluster, around
a peer (the reciprocal rule), clipped by the safety filter, escaping from inside a separation, or
holding short of a goal occupied by a hovering peer."""


FEATURES = ("route", "clusters", "tangent_cone", "peer_intent", "reciprocal", "safety_filter")
"""The switchable additions of ``mapof_plus`` (``MapofPlusParams`` fields), for ablations."""


class MapofPlusParams(BaseModel):
    """Parameters of ``mapof_plus`` beyond the paper's (``MapofParams`` keeps r_m, r_d, gains)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    route: bool = Field(default=True, description="Fly the shortest route around static obstacles.")
    clusters: bool = Field(
        default=True, description="Treat overlapping security circles as one obstacle."
    )
    tangent_cone: bool = Field(
        default=True, description="Shadow cone sin θ = R/D (off: the paper's tan θ)."
    )
    peer_intent: bool = Field(
        default=True,
        description="Predict peers from their velocity and message age (off: peers as points).",
    )
    reciprocal: bool = Field(
        default=True, description="Pass on the right, half the change each (off: nearer side)."
    )
    safety_filter: bool = Field(default=True, description="Last-line half-plane velocity filter.")

    max_speed_m_s: float = Field(default=2.0, gt=0, le=15, description="Speed limit, m/s.")
    approach_gain_1_s: float = Field(
        default=1.0,
        gt=0,
        description="Speed per metre to the goal when near it, 1/s (at most 1/(4·lag)).",
    )
    accel_limit_m_s2: float = Field(
        default=2.5, gt=0, description="The vehicle's horizontal acceleration limit, m/s²."
    )
    braking_fraction: float = Field(
        default=0.5,
        gt=0,
        le=1,
        description="Share of the acceleration limit the filter counts on for braking.",
    )
    response_lag_s: float = Field(
        default=0.45,
        ge=0,
        le=5,
        description="Command-to-motion lag the filter allows for (loop + telemetry + FCU), s.",
    )
    safety_margin_m: float = Field(
        default=0.5,
        ge=0,
        description="Extra separation the filter keeps from peers beyond r_m, metres.",
    )
    static_margin_m: float = Field(
        default=0.2,
        ge=0,
        description="Extra clearance the filter keeps from static obstacles beyond r_m, metres "
        "(below route_margin_m, so the filter never blocks a planned route).",
    )
    route_margin_m: float = Field(
        default=0.3, ge=0, description="Planning inflation of static discs beyond r_m, metres."
    )
    lookahead_m: float = Field(
        default=1.0, gt=0, description="Pure-pursuit distance along the route, metres."
    )
    replan_deviation_m: float = Field(
        default=3.0, gt=0, description="Off the route by more than this → re-plan, metres."
    )
    horizon_s: float = Field(
        default=4.0, gt=0, le=30, description="Prediction horizon for peer conflicts, seconds."
    )
    position_uncertainty_m: float = Field(
        default=0.2, ge=0, description="Peer position uncertainty added to its radius, metres."
    )
    peer_conflict_margin_m: float = Field(
        default=1.0,
        ge=0,
        description="A peer is in conflict when its predicted miss distance is below the "
        "separation plus this, metres.",
    )
    side_hysteresis_rad: float = Field(
        default=0.3, ge=0, description="Keep the chosen side of a cluster unless the other is "
        "better by this much, radians."
    )
    hover_speed_m_s: float = Field(
        default=0.3, ge=0, description="A peer slower than this counts as hovering, m/s."
    )


class PeerState(NamedTuple):
    """A peer as the law sees it (from its published ``UavState``)."""

    uav_id: str
    position: Vec2
    """Position at the time of its message, local metres."""
    velocity: Vec2
    """Published velocity, m/s (east, north)."""
    age_s: float = 0.0
    """Age of the message, seconds."""
    radius_m: float = 0.0
    """The peer's own radius (its size, our size, a stale peer's grown uncertainty), metres."""
    cooperative: bool = True
    """The peer is flying ``mapof_plus`` right now (its state is avoiding), so it takes its half
    of every change; False for hovering, holding or landing peers: this drone takes all of it."""


class Route(NamedTuple):
    """A planned route: points from the start to the goal (arcs sampled), for one obstacle set."""

    points: tuple[Vec2, ...]
    length_m: float
    """Length of the exact shortest path (segments and arcs), metres."""
    goal: Vec2


class PlusCommand(NamedTuple):
    """One evaluation of ``mapof_plus``."""

    velocity: Vec2
    """Commanded horizontal velocity, m/s (east, north)."""
    nominal_velocity: Vec2
    """The velocity before the safety filter, m/s."""
    mode: Mode
    region: int
    """The paper's σ for logs and plots: 1 attract (goal, route), 2/3 avoiding a cluster or a peer
    on the right/left, 4 escaping from inside a separation."""
    temporary_target: Vec2
    """The point the nominal velocity aims at (route carrot, tangent point, hold-short point)."""
    route: tuple[Vec2, ...]
    """The route being flown (empty: none)."""
    filter_active: bool
    """The safety filter changed the nominal velocity."""
    replan_needed: bool
    """The drone is far off its route: plan a new one from here (off the loop)."""
    peer_id: str | None = None
    """The peer that shaped the command (reciprocal rule or hold short), if any."""
    cluster: str | None = None
    """The cluster being avoided (key of its first member: ``s<index>`` static, ``p<id>`` a
    hovering peer), if any."""
    giving_way: bool = False
    """A moving peer (faster than 0.2 m/s, ``_MOVING_SPEED_M_S``) shaped this command: the
    reciprocal rule's conflict peer, or one within the safety filter's reach while the filter
    changed the command. Time spent so is no deadlock: the stuck detector does not count it
    (core/progress.py)."""


def acting_distance_m(params: MapofParams, plus: MapofPlusParams, speed_m_s: float) -> float:
    """Centre distance, m, at which ``mapof_plus`` starts acting on a peer flying at its speed.

    A head-on peer closes at ``2 v``; a conflict is acted on when predicted within ``horizon_s``,
    so the law acts from ``r_m + margin + 2 v · horizon_s``. The speed bound of config.py
    (``2·v·(L+τ) + v²/a ≤ D_act − r_m``) holds at every speed with
    ``2·(horizon_s − L − τ) ≥ v / a``.
    """
    separation = params.r_m + plus.safety_margin_m + plus.peer_conflict_margin_m
    return separation + 2.0 * speed_m_s * plus.horizon_s


def largest_speed_for_acting_m_s(
    params: MapofParams, plus: MapofPlusParams, latency_s: float, accel_m_s2: float
) -> float:
    """Largest speed, m/s, with ``2·v·(L+τ) + v²/a ≤ D_act(v) − r_m`` (τ = ``response_lag_s``)."""
    reach = 2.0 * (plus.horizon_s - latency_s - plus.response_lag_s)
    if reach <= 0.0:
        return 0.0
    return accel_m_s2 * reach


def plan_route(
    start: Vec2,
    goal: Vec2,
    static_obstacles: Sequence[Obstacle],
    params: MapofParams,
    plus: MapofPlusParams,
) -> Route | None:
    """The shortest route around the inflated discs, as points (pure; ~10 ms for 30 discs).

    Discs are inflated to ``r_m + radius + route_margin_m``; arcs are sampled so no chord cuts
    more than a fifth of the margin into a disc. A start inside an inflated disc plans from the
    nearest point outside it. Returns None when the goal is unreachable (inside a disc or
    enclosed).
    """
    discs = [
        Disc(o.x_m, o.y_m, params.r_m + o.radius_m + plus.route_margin_m) for o in static_obstacles
    ]
    origin = _outside_discs(start, discs)
    path = shortest_path(origin, goal, discs)
    if path is None:
        return None
    sag = max(0.02, plus.route_margin_m / 5.0)
    points = [Vec2(x, y) for x, y in path.polyline(sag)]
    if origin != (start.x, start.y):
        points.insert(0, start)
    return Route(tuple(points), path.length_m, goal)


def plan_route_yielding(
    start: Vec2,
    goal: Vec2,
    static_obstacles: Sequence[Obstacle],
    yield_discs: Sequence[Obstacle],
    params: MapofParams,
    plus: MapofPlusParams,
) -> tuple[Route | None, bool]:
    """``plan_route`` around the statics and the peers yielded to; (route, yield discs dropped).

    When the yielded-to peers' discs close every way to the goal (the goal inside one, or the
    corridor shut), the route is planned around the statics alone and the second value is True:
    the caller then drops those discs (``MapofPlusLaw.drop_yield_discs``) so the leg keeps a
    route instead of flying on the reactive layers only.
    """
    route = plan_route(start, goal, (*static_obstacles, *yield_discs), params, plus)
    if route is not None or not yield_discs:
        return route, False
    return plan_route(start, goal, static_obstacles, params, plus), True


def _outside_discs(point: Vec2, discs: Sequence[Disc]) -> tuple[float, float]:
    x, y = point
    for _ in range(4):
        moved = False
        for cx, cy, radius in discs:
            dx, dy = x - cx, y - cy
            distance = math.hypot(dx, dy)
            if distance < radius:
                if distance == 0.0:
                    dx, dy, distance = 1.0, 0.0, 1.0
                scale = (radius + 1e-6) / distance
                x, y = cx + dx * scale, cy + dy * scale
                moved = True
        if not moved:
            break
    return x, y


class MapofPlusLaw:
    """The per-drone ``mapof_plus`` law: holds the route, the clusters and the chosen sides."""

    def __init__(self, params: MapofParams, plus: MapofPlusParams, uav_id: str = "") -> None:
        """Create the law for drone ``uav_id`` (the id breaks ties of the reciprocal rule)."""
        self.params = params
        self.plus = plus
        self.uav_id = uav_id
        self.route: Route | None = None
        self._near: list[tuple[float, float, float, float]] = []
        """Per static disc this tick: offset of the drone from it (x, y), distance, security."""
        self._segment = 0
        self._on_route = False
        self._wedged = 0
        self._best_to_goal = math.inf
        self._yield_discs: tuple[Obstacle, ...] = ()
        self._last_position = Vec2(0.0, 0.0)
        self._sides: dict[str, int] = {}
        self._peer_sides: dict[str, int] = {}
        self._statics: tuple[_Disc, ...] = ()
        self._derive()
        self.set_static_obstacles(())

    # ----------------------------------------------------------------- set-up (off the loop)

    def set_static_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Install the static obstacles: discs and clusters (union of overlapping circles)."""
        self.obstacles = tuple(Obstacle(*o) for o in obstacles)
        count = len(self.obstacles)
        r_m, r_d = self.params.r_m, self.params.r_d
        margin = self.plus.route_margin_m
        # Everything the tick needs of a disc that depends on the obstacle set only.
        self._statics = tuple(
            _disc(f"s{i:04d}", float(x), float(y), r_m + float(radius), r_d, r_m, margin)
            for i, (x, y, radius) in enumerate(self.obstacles)
        )
        parent = list(range(count))

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        if self.plus.clusters:
            discs = self._statics
            for i in range(count):
                for j in range(i + 1, count):
                    reach = discs[i].security_m + discs[j].security_m
                    if math.hypot(discs[i].x - discs[j].x, discs[i].y - discs[j].y) < reach:
                        parent[find(i)] = find(j)
        self._cluster = [find(i) for i in range(count)]
        self._yield_discs = ()
        self._members: dict[int, list[int]] = {}
        for i, label in enumerate(self._cluster):
            self._members.setdefault(label, []).append(i)
        self._sides.clear()

    def set_route(self, route: Route | None) -> None:
        """Install a route from ``plan_route`` (None: fly straight at the goal)."""
        self.route = route if self.plus.route else None
        self._best_to_goal = math.inf
        self._wedged = 0
        self._segment = 0

    def plan(self, start: Vec2, goal: Vec2) -> Route | None:
        """Plan and install the route from ``start`` to ``goal`` (synchronous; for simulations)."""
        yielded = self._yield_discs
        route, dropped = plan_route_yielding(
            start, goal, self.obstacles, yielded, self.params, self.plus
        )
        if dropped:
            self.drop_yield_discs(yielded)
        self.set_route(route)
        return route

    @property
    def planning_obstacles(self) -> tuple[Obstacle, ...]:
        """What a re-plan routes around: the statics and any peer yielded to in a deadlock."""
        return self.obstacles + self._yield_discs

    @property
    def yield_discs(self) -> tuple[Obstacle, ...]:
        """The discs of the peers this drone yields to in a corridor deadlock (often none)."""
        return self._yield_discs

    def drop_yield_discs(self, planned_with: tuple[Obstacle, ...]) -> None:
        """Forget the yielded-to discs a re-plan could not route around (if still the same).

        ``planned_with`` is what the re-plan saw; a later deadlock may have replaced them while
        it ran off the loop, and those newer discs are kept.
        """
        if self._yield_discs == planned_with:
            self._yield_discs = ()

    def _yield_if_deadlocked(self, to_goal_m: float, peers: Sequence[_Predicted]) -> bool:
        """Corridor deadlock: no progress among static obstacles, a cooperating peer in the way.

        After ``_DEADLOCK_EVALUATIONS`` evaluations without getting ``_PROGRESS_M`` closer to
        the goal, with a cooperating peer within the conflict reach, the drone with the lower id
        yields: it asks for a route that treats that peer as an obstacle (the other way round);
        the other drone keeps its way. True: re-plan now.
        """
        if not self.obstacles or self.route is None:
            return False
        if to_goal_m < self._best_to_goal - _PROGRESS_M:
            self._best_to_goal = to_goal_m
            self._wedged = 0
            return False
        self._wedged += 1
        if self._wedged < _DEADLOCK_EVALUATIONS:
            return False
        self._wedged = 0
        self._best_to_goal = to_goal_m
        px, py = self._last_position
        reach = self.plus.safety_margin_m + self.plus.peer_conflict_margin_m
        blockers = [
            p for p in peers
            if p.cooperative and math.hypot(p.x - px, p.y - py) < p.separation_m + reach
        ]
        if not blockers or min(p.uav_id for p in blockers) < self.uav_id:
            return False
        self._yield_discs = tuple(
            Obstacle(p.x, p.y, p.separation_m - self.params.r_m) for p in blockers
        )
        return True

    # ----------------------------------------------------------------------- every tick

    def command(
        self,
        position: Vec2,
        velocity: Vec2,
        goal: Vec2,
        peers: Sequence[PeerState] = (),
    ) -> PlusCommand:
        """The velocity command for this tick (m/s, east/north) and what shaped it.

        ``position`` (m) and ``velocity`` (m/s) are the drone's own; ``goal`` the mission goal;
        ``peers`` the other drones. Raises ``NonFiniteInputError`` on NaN/inf input.
        """
        px, py = position
        vx, vy = velocity
        checksum = px + py + vx + vy + goal[0] + goal[1]
        if checksum - checksum != 0.0:  # NaN/inf somewhere (or an overflow: checked one by one)
            for name, value in (("position", position), ("velocity", velocity), ("goal", goal)):
                if not (math.isfinite(value[0]) and math.isfinite(value[1])):
                    raise NonFiniteInputError(name, tuple(value))
        plus = self.plus
        if plus is not self._derived_plus or self.params is not self._derived_params:
            self._derive()
        self._last_position = position
        predicted: list[_Predicted] = []
        hovering: list[_Predicted] = []
        terms, hover_speed = self._peer_terms, plus.hover_speed_m_s
        for peer in peers:
            predicted_peer = _predict(peer, terms)
            predicted.append(predicted_peer)
            if not predicted_peer.cooperative and predicted_peer.speed_m_s <= hover_speed:
                hovering.append(predicted_peer)
        inside = self._offsets(px, py) if self._statics else None

        # 1. The target: the route's carrot, or the goal; held short of a hovering peer.
        mode: Mode = "goal"
        peer_id: str | None = None
        target, replan = self._carrot(position, goal)
        if self.route is not None and target != goal:
            mode = "route"
        hold = self._hold_short(position, goal, predicted)
        if hold is not None:
            target, peer_id = hold
            mode = "hold_short"

        # 2. Static obstacles: the cluster blocking the way to the target.
        region = REGION_ATTRACT
        cluster: str | None = None
        aim = target
        if inside is not None:
            region, mode = REGION_REPEL, "escape"
            ox, oy = self._statics[inside].x, self._statics[inside].y
            away = _unit(px - ox, py - oy, goal[1] - oy, ox - goal[0])
            aim = Vec2(px + away[0] * plus.lookahead_m, py + away[1] * plus.lookahead_m)
        else:
            # On the route with no hovering peer, the way to the carrot is clear by construction.
            skip = self._on_route and target != goal and not hovering
            avoided = None if skip else self._avoid_static(position, target, hovering)
            if avoided is not None:
                aim, region, cluster = avoided
                mode = "avoid_static"

        # Speed: proportional to the distance left (to the hold-short point or the goal), with a
        # gain no larger than 1 / (4 τ) so that the lagging vehicle settles without overshoot
        # (critical damping of d'' τ + d' + k d = 0).
        gain = self._gain
        settle = target if mode == "hold_short" else goal
        speed = min(plus.max_speed_m_s, gain * math.hypot(settle[0] - px, settle[1] - py))
        direction = _unit(aim[0] - px, aim[1] - py, 0.0, 0.0)
        nominal = Vec2(direction[0] * speed, direction[1] * speed)

        # 3. Peers: the reciprocal rule turns the nominal velocity to pass on the right.
        if predicted and region != REGION_REPEL:
            turned, conflict, turn = self._pass_peers(
                position, nominal, predicted, peer_id, math.hypot(goal[0] - px, goal[1] - py)
            )
            if conflict is not None:
                nominal = turned
                peer_id = conflict
                if mode != "hold_short":
                    mode = "avoid_peer"
                    # σ as in the paper: 2 passing on the right, 3 on the left.
                    region = REGION_AVOID_P2 if turn < 0.0 else REGION_AVOID_P1

        # 4. The last line.
        command = nominal
        filtered = False
        if plus.safety_filter:
            command, filtered, escaping = self._filter(position, velocity, nominal, predicted)
            if (
                filtered
                and not escaping
                and mode != "hold_short"
                and math.hypot(*command) < _STUCK_FRACTION * speed
            ):
                # Wedged (the filter cancels the way chosen): try turning the straight course
                # either way and keep what makes the most progress, remembering the side.
                unstuck = self._unstick(position, velocity, direction, speed, predicted)
                if unstuck is not None:
                    command, nominal = unstuck
                    mode = "avoid_peer"
            if escaping:
                mode, region = "escape", REGION_REPEL
            elif filtered and mode in ("goal", "route"):
                mode = "filtered"
        to_goal = math.hypot(goal[0] - px, goal[1] - py)
        replan = self._yield_if_deadlocked(to_goal, predicted) or replan
        route = self.route.points if self.route is not None else ()
        giving_way = self._giving_way(position, predicted, peer_id, filtered)
        return PlusCommand(
            command, nominal, mode, region, aim, route, filtered, replan, peer_id, cluster,
            giving_way,
        )

    def _static_constraints(self, hard: list[tuple[float, float, float]], reach: float) -> bool:
        """Append the filter's constraint for each static disc within ``reach``; True: inside one.

        A disc's constraint ``n·v >= b``: ``n`` the unit vector from the disc to the drone,
        ``b`` minus the closing speed allowed at the gap (``static_margin_m`` beyond security).
        """
        plus = self.plus
        lag = plus.response_lag_s
        brake = plus.accel_limit_m_s2 * plus.braking_fraction
        vmax = plus.max_speed_m_s
        margin = plus.static_margin_m
        escaping = False
        for off_x, off_y, d, security in self._near:
            h = d - security - margin
            if h >= reach:
                continue
            if d > 0.0:
                nx, ny = off_x / d, off_y / d
            else:
                nx, ny = 1.0, 0.0
            allowed = _allowed_closing(h, lag, brake, vmax)
            hard.append((nx, ny, -allowed))
            escaping = escaping or h < 0.0
        return escaping

    def _giving_way(
        self, position: Vec2, peers: Sequence[_Predicted], peer_id: str | None, filtered: bool
    ) -> bool:
        """Whether a moving peer shaped this command (see ``PlusCommand.giving_way``)."""
        plus = self.plus
        px, py = position
        reach = 2.0 * self._reach
        for peer in peers:
            if peer.speed_m_s <= _MOVING_SPEED_M_S:
                continue
            if peer.uav_id == peer_id:
                return True
            if filtered:
                gap = math.hypot(px - peer.x, py - peer.y) - peer.separation_m
                if gap - plus.safety_margin_m <= reach:
                    return True
        return False

    def _derive(self) -> None:
        """Recompute what the tick derives from ``params`` and ``plus`` alone (once per pair)."""
        plus = self.plus
        self._derived_params, self._derived_plus = self.params, plus
        self._gain = min(plus.approach_gain_1_s, 0.25 / max(plus.response_lag_s, 1e-3))
        self._peer_terms = _PeerTerms(
            self.params.r_m, plus.peer_intent, plus.position_uncertainty_m,
            0.5 * plus.accel_limit_m_s2,
        )
        self._reach = self._filter_reach()
        # The discs' derived radii follow the parameters as they are now (security: r_m as of
        # set_static_obstacles, as the clusters).
        r_m, r_d, margin = self.params.r_m, self.params.r_d, plus.route_margin_m
        self._statics = tuple(
            _disc(d.key, d.x, d.y, d.security_m, r_d, r_m, margin) for d in self._statics
        )

    def _filter_reach(self) -> float:
        """Gap, m, below which an obstacle enters the safety filter (peers: twice this)."""
        plus = self.plus
        brake = plus.accel_limit_m_s2 * plus.braking_fraction
        vmax = plus.max_speed_m_s
        return plus.safety_margin_m + vmax * (plus.response_lag_s + 1.0) + vmax * vmax / brake

    # ------------------------------------------------------------------------ pieces

    def _offsets(self, px: float, py: float) -> int | None:
        """Fill ``_near`` for the drone at ``(px, py)``; the disc it is deepest inside, if any.

        Plain floats here and in every per-tick helper: on a handful of discs numpy's per-call
        cost (a cold call's above all) dwarfs the arithmetic. Of equally deep discs, the first.
        """
        near: list[tuple[float, float, float, float]] = []
        inside: int | None = None
        deepest = 0.0
        for disc in self._statics:
            off_x = px - disc.x
            off_y = py - disc.y
            distance = math.sqrt(off_x * off_x + off_y * off_y)
            if disc.security_m - distance > deepest:
                inside, deepest = len(near), disc.security_m - distance
            near.append((off_x, off_y, distance, disc.security_m))
        self._near = near
        return inside

    def _carrot(self, position: Vec2, goal: Vec2) -> tuple[Vec2, bool]:
        route = self.route
        self._on_route = False
        if route is None or route.goal != goal or len(route.points) < 2:
            return goal, False
        points = route.points
        px, py = position
        best = (math.inf, self._segment, 0.0)
        last = len(points) - 2
        end = self._segment + 4 if self._segment + 4 < last + 1 else last + 1
        for k in range(self._segment, end):
            ax, ay = points[k]
            bx, by = points[k + 1]
            dx, dy = bx - ax, by - ay
            length_sq = dx * dx + dy * dy
            t = 0.0 if length_sq == 0.0 else ((px - ax) * dx + (py - ay) * dy) / length_sq
            t = 0.0 if t <= 0.0 else 1.0 if t >= 1.0 else t  # min(1, max(0, t)): -0.0 → 0.0
            distance = math.hypot(ax + t * dx - px, ay + t * dy - py)
            if distance < best[0] - 1e-9:
                best = (distance, k, t)
        distance, k, t = best
        self._segment = k
        # Walk lookahead_m along the route from the projection.
        remaining = self.plus.lookahead_m
        ax, ay = points[k]
        bx, by = points[k + 1]
        cx, cy = ax + t * (bx - ax), ay + t * (by - ay)
        while True:
            bx, by = points[k + 1]
            piece = math.hypot(bx - cx, by - cy)
            if piece >= remaining:
                scale = remaining / piece if piece > 0.0 else 0.0
                carrot = Vec2(cx + (bx - cx) * scale, cy + (by - cy) * scale)
                break
            remaining -= piece
            k += 1
            cx, cy = bx, by
            if k > last:
                carrot = goal
                break
        # String pulling: aim at the furthest route point ahead in plain sight (the segment to it
        # clear of every circle inflated by half the route margin), if beyond the carrot.
        # On the route (within half its margin) the carrot is in sight by construction.
        self._on_route = distance <= 0.5 * self.plus.route_margin_m
        if self._on_route:
            return carrot, False
        first = self._segment + 1
        visible = self._furthest_visible(position, points[first : first + _VISIBLE_AHEAD])
        if visible is not None and first + visible > k:
            carrot = points[first + visible]
        off_route = distance > self.plus.replan_deviation_m and visible is None
        return carrot, off_route

    def _furthest_visible(self, position: Vec2, points: Sequence[Vec2]) -> int | None:
        """Index of the furthest of ``points`` whose segment from ``position`` is clear."""
        if not points:
            return None
        if not self._statics:
            return len(points) - 1
        px, py = position
        segments = []
        longest_sq = 0.0
        for x, y in points:
            dx, dy = x - px, y - py
            length_sq = dx * dx + dy * dy
            segments.append((dx, dy, length_sq))
            longest_sq = max(longest_sq, length_sq)
        # Only discs within reach of the furthest candidate can cut a segment.
        reach = math.sqrt(longest_sq)
        near = []
        statics = self._statics
        for i, (off_x, off_y, distance, _) in enumerate(self._near):
            sight = statics[i].sight_m
            if distance < reach + sight:
                near.append((-off_x, -off_y, sight))
        if not near:
            return len(points) - 1
        for index in range(len(points) - 1, -1, -1):
            dx, dy, length_sq = segments[index]
            length_sq = max(length_sq, 1e-12)
            for wx, wy, limit in near:
                t = (wx * dx + wy * dy) / length_sq
                t = 0.0 if t <= 0.0 else 1.0 if t >= 1.0 else t
                qx = wx - t * dx
                qy = wy - t * dy
                if qx * qx + qy * qy < limit * limit:
                    break
            else:
                return index
        return None

    def _hold_short(
        self, position: Vec2, goal: Vec2, peers: Sequence[_Predicted]
    ) -> tuple[Vec2, str] | None:
        px, py = position
        for peer in peers:
            if peer.speed_m_s > self.plus.hover_speed_m_s:
                continue
            reach = peer.separation_m + self.plus.safety_margin_m
            if math.hypot(goal[0] - peer.x, goal[1] - peer.y) < reach:
                # The allowed point nearest the goal (towards this drone if the peer is on it).
                ux, uy = _unit(goal[0] - peer.x, goal[1] - peer.y, px - peer.x, py - peer.y)
                return Vec2(peer.x + ux * reach, peer.y + uy * reach), peer.uav_id
        return None

    def _avoid_static(
        self, position: Vec2, target: Vec2, hovering: Sequence[_Predicted]
    ) -> tuple[Vec2, int, str] | None:
        """The tangent aim point around the cluster blocking the way to ``target``, if any.

        Hovering (non-cooperative) peers count as static discs here, with their separation as
        radius. Clusters are the connected overlaps of security circles; a cluster met on the
        way to the tangent point joins the first (so the aim is never into another circle).
        """
        statics = self._statics
        if not statics and not hovering:
            return None
        px, py = position
        tx, ty = target
        dx, dy = tx - px, ty - py
        length_sq = dx * dx + dy * dy
        if length_sq == 0.0:
            return None
        # The discs within detection range, as (index, offset x, offset y, security); a
        # hovering peer's index follows the statics'.
        in_range: list[tuple[int, float, float, float]] = []
        index = 0
        for disc in statics:
            wx = disc.x - px
            wy = disc.y - py
            if wx * wx + wy * wy < disc.detect_m * disc.detect_m:
                in_range.append((index, wx, wy, disc.security_m))
            index += 1
        r_m, r_d = self.params.r_m, self.params.r_d
        for peer in hovering:
            wx = peer.x - px
            wy = peer.y - py
            detect = r_d + (peer.separation_m - r_m)
            if wx * wx + wy * wy < detect * detect:
                in_range.append((index, wx, wy, peer.separation_m))
            index += 1
        first = _first_blocking(in_range, dx, dy)
        if first < 0:
            return None
        discs = statics
        if hovering:
            margin = self.plus.route_margin_m
            discs = statics + tuple(
                _disc("p" + p.uav_id, p.x, p.y, p.separation_m, r_d, r_m, margin)
                for p in hovering
            )
        heading = math.atan2(dy, dx)
        members = self._cluster_members(first, discs)
        for _ in range(3):
            left, right = _angular_extent(
                [discs[i] for i in members], px, py, heading, self.plus.tangent_cone
            )
            key = min([discs[i].key for i in members])
            side = self._choose_side(key, left, right)
            angle = heading + (left if side == REGION_AVOID_P1 else right)
            reach = max(self.plus.lookahead_m, math.sqrt(length_sq))
            ax_, ay_ = math.cos(angle) * reach, math.sin(angle) * reach
            others = [entry for entry in in_range if entry[0] not in members]
            other = _first_blocking(others, ax_, ay_)
            if other < 0 or not self.plus.clusters:
                break
            members = sorted(set(members) | set(self._cluster_members(other, discs)))
        return Vec2(px + ax_, py + ay_), side, key

    def _cluster_members(self, first: int, discs: Sequence[_Disc]) -> list[int]:
        """Indices (ascending) of the cluster of ``discs[first]``: the connected overlaps."""
        if not self.plus.clusters:
            return [first]
        if len(discs) == len(self._statics):
            return self._members[self._cluster[first]]
        members = {first}
        frontier = [first]
        while frontier:
            seed = discs[frontier.pop()]
            for other in range(len(discs)):
                disc = discs[other]
                # abs(complex) is the C library's hypot, as numpy's was: the same last bit.
                gap = abs(complex(disc.x - seed.x, disc.y - seed.y)) - disc.security_m
                if gap - seed.security_m < 0.0 and other not in members:
                    members.add(other)
                    frontier.append(other)
        return sorted(members)

    def _choose_side(self, key: str, left: float, right: float) -> int:
        """The smaller turn, kept unless the other is better by the hysteresis."""
        left_turn, right_turn = abs(left), abs(right)
        previous = self._sides.get(key)
        margin = self.plus.side_hysteresis_rad
        if previous == REGION_AVOID_P1:
            side = REGION_AVOID_P1 if left_turn <= right_turn + margin else REGION_AVOID_P2
        elif previous == REGION_AVOID_P2:
            side = REGION_AVOID_P2 if right_turn <= left_turn + margin else REGION_AVOID_P1
        else:
            side = REGION_AVOID_P1 if left_turn < right_turn else REGION_AVOID_P2
        self._sides[key] = side
        return side

    def _pass_peers(
        self,
        position: Vec2,
        nominal: Vec2,
        peers: Sequence[_Predicted],
        skip: str | None,
        to_goal_m: float,
    ) -> tuple[Vec2, str | None, float]:
        plus = self.plus
        px, py = position
        vx, vy = nominal
        conflict: str | None = None
        first_turn = 0.0
        for _ in range(2):
            worst: tuple[float, float, float, str] | None = None
            for peer in peers:
                if peer.uav_id == skip or (
                    not peer.cooperative and peer.speed_m_s <= plus.hover_speed_m_s
                ):
                    continue  # a hovering peer is a disc of the static layer
                rx, ry = peer.x - px, peer.y - py
                distance = math.hypot(rx, ry)
                reach = peer.separation_m + plus.peer_conflict_margin_m
                acting = reach + 2.0 * plus.max_speed_m_s * plus.horizon_s
                if distance > acting or distance < 1e-9:
                    continue
                wx, wy = vx - peer.vx, vy - peer.vy
                closing_sq = wx * wx + wy * wy
                if closing_sq < 1e-12:
                    continue
                approach = rx * wx + ry * wy
                if approach <= 0.0:
                    continue
                t = approach / closing_sq
                if distance > reach:
                    if t > plus.horizon_s:
                        continue
                    # A conflict after this drone has arrived is not its to solve.
                    if math.hypot(vx, vy) * t > to_goal_m + reach:
                        continue
                    if math.hypot(rx - wx * t, ry - wy * t) >= reach:
                        continue
                if worst is None or t < worst[0]:
                    # The cone's half-angle aims past the separation by half the margin; inside
                    # the reach it is a right angle: slide round the peer, not into it.
                    aim = reach + 0.5 * plus.peer_conflict_margin_m
                    cone = math.asin(min(1.0, aim / distance))
                    offset = _wrap(math.atan2(wy, wx) - math.atan2(ry, rx))
                    if plus.reciprocal and peer.cooperative:
                        turn = -(offset + cone)  # onto the right edge (clockwise)
                    else:
                        # The nearer edge, kept (per peer) unless the other is much nearer.
                        left, right = cone - offset, offset + cone
                        kept = self._peer_sides.get(peer.uav_id)
                        margin = plus.side_hysteresis_rad
                        if kept == REGION_AVOID_P1:
                            go_left = left <= right + margin
                        elif kept == REGION_AVOID_P2:
                            go_left = left + margin < right
                        else:
                            go_left = left < right
                        self._peer_sides[peer.uav_id] = (
                            REGION_AVOID_P1 if go_left else REGION_AVOID_P2
                        )
                        turn = left if go_left else -right
                    worst = (t, turn, math.sqrt(closing_sq), peer.uav_id)
            if worst is None:
                break
            _, turn, _, conflict = worst
            first_turn = first_turn or turn
            # The relative velocity turned onto the cone's edge; this drone's share of the change.
            peer = next(p for p in peers if p.uav_id == conflict)
            wx, wy = vx - peer.vx, vy - peer.vy
            cos_t, sin_t = math.cos(turn), math.sin(turn)
            new_wx = wx * cos_t - wy * sin_t
            new_wy = wx * sin_t + wy * cos_t
            share = 0.5 if plus.reciprocal and peer.cooperative else 1.0
            vx += share * (new_wx - wx)
            vy += share * (new_wy - wy)
            speed = math.hypot(vx, vy)
            if speed > plus.max_speed_m_s:
                vx, vy = vx * plus.max_speed_m_s / speed, vy * plus.max_speed_m_s / speed
        return Vec2(vx, vy), conflict, first_turn

    def _unstick(
        self,
        position: Vec2,
        velocity: Vec2,
        direction: tuple[float, float],
        speed: float,
        peers: Sequence[_Predicted],
    ) -> tuple[Vec2, Vec2] | None:
        best: tuple[float, Vec2, Vec2, float] | None = None
        dx, dy = direction
        for angle in _UNSTICK_TURNS_RAD:
            cos_a, sin_a = math.cos(angle), math.sin(angle)
            candidate = Vec2(speed * (dx * cos_a - dy * sin_a), speed * (dx * sin_a + dy * cos_a))
            result, _, _ = self._filter(position, velocity, candidate, peers)
            score = result.x * dx + result.y * dy + 0.5 * math.hypot(*result)
            if best is None or score > best[0] + 1e-9:
                best = (score, result, candidate, angle)
        if best is None or math.hypot(*best[1]) < 0.05 * speed:
            return None
        side = REGION_AVOID_P1 if best[3] > 0.0 else REGION_AVOID_P2
        for peer in peers:
            self._peer_sides[peer.uav_id] = side
        return best[1], best[2]

    def _filter(
        self,
        position: Vec2,
        velocity: Vec2,
        nominal: Vec2,
        peers: Sequence[_Predicted],
    ) -> tuple[Vec2, bool, bool]:
        plus = self.plus
        px, py = position
        lag = plus.response_lag_s
        brake = plus.accel_limit_m_s2 * plus.braking_fraction
        vmax = plus.max_speed_m_s
        reach = self._reach
        hard: list[tuple[float, float, float]] = []
        soft: list[tuple[float, float, float]] = []
        escaping = False
        if self._statics:
            escaping = self._static_constraints(hard, reach)
        for peer in peers:
            dx = px - peer.x
            dy = py - peer.y
            d = math.hypot(dx, dy)
            h = d - peer.separation_m - plus.safety_margin_m
            if h > reach * 2.0:
                continue
            if d > 1e-9:
                nx, ny = dx / d, dy / d
            else:
                # Right on top: split deterministically by id (the escape never vanishes).
                nx, ny = (1.0, 0.0) if self.uav_id > peer.uav_id else (-1.0, 0.0)
            peer_normal = nx * peer.vx + ny * peer.vy
            if plus.reciprocal and peer.cooperative:
                allowed = _allowed_closing(h, lag, 2.0 * brake, 2.0 * vmax)
                own_normal = nx * velocity[0] + ny * velocity[1]
                bound = 0.5 * (own_normal + peer_normal) - 0.5 * allowed
                # Never ask less than the full-responsibility bound against a receding peer.
                bound = max(bound, peer_normal - allowed) if peer_normal > 0.0 else bound
            else:
                allowed = _allowed_closing(h, lag, brake, vmax)
                bound = peer_normal - allowed
            soft.append((nx, ny, min(bound, vmax)))
            escaping = escaping or h < 0.0
        if not hard and not soft:
            return nominal, False, False
        result = _solve(hard, soft, nominal, vmax)
        changed = math.hypot(result[0] - nominal[0], result[1] - nominal[1]) > 1e-6
        return result, changed, escaping and changed


class _Disc(NamedTuple):
    """A disc the tick steers around (a static obstacle or a hovering peer), radii derived."""

    key: str
    """Its cluster key: ``s<index>`` a static obstacle, ``p<id>`` a hovering peer."""
    x: float
    y: float
    security_m: float
    """r_m + the obstacle's radius (a peer: its separation), metres."""
    detect_m: float
    """r_d + (security − r_m): the range from which it is avoided, metres."""
    extent_m: float
    """security + route_margin_m: the radius of the shadow steered around, metres."""
    sight_m: float
    """security + route_margin_m / 2: what a line of sight along the route must clear, metres."""


def _disc(
    key: str, x: float, y: float, security_m: float, r_d: float, r_m: float, margin_m: float
) -> _Disc:
    return _Disc(
        key, x, y, security_m, r_d + (security_m - r_m), security_m + margin_m,
        security_m + 0.5 * margin_m,
    )


class _Predicted(NamedTuple):
    uav_id: str
    x: float
    y: float
    vx: float
    vy: float
    speed_m_s: float
    separation_m: float
    """r_m + the peer's radius + uncertainty (the centre distance to keep), metres."""
    cooperative: bool


class _PeerTerms(NamedTuple):
    """What predicting a peer takes from the parameters."""

    r_m: float
    peer_intent: bool
    position_uncertainty_m: float
    half_accel_m_s2: float
    """Half the acceleration limit, m/s²."""


_new_tuple = tuple.__new__
"""Builds a NamedTuple from a tuple without its generated Python ``__new__`` (per peer, per
tick)."""


def _predict(peer: PeerState, terms: _PeerTerms) -> _Predicted:
    x, y = peer.position
    vx, vy = peer.velocity
    age = peer.age_s
    radius = peer.radius_m
    checksum = x + y + vx + vy + age + radius
    if checksum - checksum != 0.0:  # finite only if every term is
        raise NonFiniteInputError(f"peer {peer.uav_id}", tuple(peer))
    age = max(0.0, age)
    r_m, peer_intent, uncertainty, half_accel = terms
    separation = r_m + radius
    if peer_intent:
        # Advanced along its velocity by the message age; the radius grows by the uncertainty
        # and by how far a change of velocity since the message could have taken it.
        x += vx * age
        y += vy * age
        separation += uncertainty + half_accel * age * age
    else:
        vx = vy = 0.0
    return _new_tuple(
        _Predicted,
        (peer.uav_id, x, y, vx, vy, math.hypot(vx, vy), separation, peer.cooperative),
    )


def _first_blocking(discs: Sequence[tuple[int, float, float, float]], dx: float, dy: float) -> int:
    """Index of the first disc that the segment ``d`` from the drone cuts; -1 if none.

    ``discs`` are ``(index, offset x, offset y, radius)``, the offsets from the drone.
    """
    length_sq = dx * dx + dy * dy
    first = -1
    first_t = math.inf
    for index, wx, wy, radius in discs:
        t = (wx * dx + wy * dy) / length_sq
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
        qx = wx - t * dx
        qy = wy - t * dy
        if qx * qx + qy * qy < radius * radius and t < first_t:
            first, first_t = index, t
    return first


def _angular_extent(
    discs: Sequence[_Disc], px: float, py: float, heading: float, tangent_cone: bool
) -> tuple[float, float]:
    """Left and right edges (radians from ``heading``) of the discs' shadow seen from the drone.

    The shadow's radius is ``extent_m`` (security + route margin). The half-angle of each disc
    is the true tangent ``asin(R / D)`` (the paper's ``atan(R / D)`` with ``tangent_cone``
    off; a right angle when the drone is inside the disc).
    """
    left = -math.inf
    right = math.inf
    for disc in discs:
        ox, oy = disc.x - px, disc.y - py
        distance = math.hypot(ox, oy)
        r = disc.extent_m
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


_VISIBLE_AHEAD = 12
"""Route points ahead checked for a straight, clear line of sight each tick."""
_DEADLOCK_EVALUATIONS = 80
"""Evaluations without progress next to a peer (4 s at 20 Hz) before the lower id yields."""
_PROGRESS_M = 0.3
"""Getting this much closer to the goal counts as progress, metres."""
_MOVING_SPEED_M_S = 0.2
"""A peer faster than this is moving (giving way to it is no deadlock), m/s."""
_STUCK_FRACTION = 0.2
"""A filtered command below this fraction of the nominal speed counts as wedged."""
_UNSTICK_TURNS_RAD = (math.radians(60), math.radians(-60), math.radians(110), math.radians(-110))
"""Turns of the straight course tried when wedged (left first: the right rule's mirror)."""


def _allowed_closing(gap_m: float, lag_s: float, brake_m_s2: float, cap_m_s: float) -> float:
    """Closing speed, m/s, from which braking after ``lag_s`` still stops within ``gap_m``.

    Solves ``w·lag + w²/(2·a) = gap`` for ``w``; a negative gap (inside the separation) gives a
    negative value: the separating speed demanded, ``gap / lag`` (at least ``gap / 0.2 s``),
    capped at ``cap_m_s``.
    """
    if gap_m >= 0.0:
        return brake_m_s2 * (-lag_s + math.sqrt(lag_s * lag_s + 2.0 * gap_m / brake_m_s2))
    return max(-cap_m_s, gap_m / max(lag_s, 0.2))


def _unit(x: float, y: float, fallback_x: float, fallback_y: float) -> tuple[float, float]:
    norm = math.hypot(x, y)
    if norm > 1e-12:
        return x / norm, y / norm
    norm = math.hypot(fallback_x, fallback_y)
    if norm > 1e-12:
        return fallback_x / norm, fallback_y / norm
    return 1.0, 0.0


def _wrap(angle: float) -> float:
    return (angle + math.pi) % math.tau - math.pi


# ---------------------------------------------------------------------------------------------
# The incremental 2-D linear program (after RVO2's linearProgram1-3), on half-planes n·v >= b.
# A half-plane is stored as RVO2's directed line: point b·n, direction (n_y, -n_x); the valid
# side is the left of the direction.

_EPSILON = 1e-9
_Line = tuple[float, float, float, float]  # point x, y, direction x, y


def _line(nx: float, ny: float, b: float) -> _Line:
    return (b * nx, b * ny, ny, -nx)


def _det(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


def _lp1(
    lines: Sequence[_Line],
    index: int,
    radius: float,
    opt: tuple[float, float],
    direction_opt: bool,
) -> tuple[float, float] | None:
    qx, qy, ux, uy = lines[index]
    dot = qx * ux + qy * uy
    discriminant = dot * dot + radius * radius - (qx * qx + qy * qy)
    if discriminant < 0.0:
        return None
    root = math.sqrt(discriminant)
    t_left = -dot - root
    t_right = -dot + root
    for i in range(index):
        px, py, dx, dy = lines[i]
        denominator = _det(ux, uy, dx, dy)
        numerator = _det(dx, dy, qx - px, qy - py)
        if abs(denominator) <= _EPSILON:
            if numerator < 0.0:
                return None
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if opt[0] * ux + opt[1] * uy > 0.0 else t_left
    else:
        t = ux * (opt[0] - qx) + uy * (opt[1] - qy)
        t = min(t_right, max(t_left, t))
    return (qx + t * ux, qy + t * uy)


def _lp2(
    lines: Sequence[_Line],
    radius: float,
    opt: tuple[float, float],
    direction_opt: bool,
) -> tuple[int, tuple[float, float]]:
    ox, oy = opt
    if direction_opt:
        result = (ox * radius, oy * radius)
    elif ox * ox + oy * oy > radius * radius:
        norm = math.hypot(ox, oy)
        result = (ox / norm * radius, oy / norm * radius)
    else:
        result = (ox, oy)
    for i, (px, py, dx, dy) in enumerate(lines):
        if _det(dx, dy, px - result[0], py - result[1]) > 0.0:
            found = _lp1(lines, i, radius, opt, direction_opt)
            if found is None:
                return i, result
            result = found
    return len(lines), result


def _lp3(
    lines: Sequence[_Line], hard_count: int, begin: int, radius: float, result: tuple[float, float]
) -> tuple[float, float]:
    distance = 0.0
    for i in range(begin, len(lines)):
        px, py, dx, dy = lines[i]
        if _det(dx, dy, px - result[0], py - result[1]) > distance:
            projected = list(lines[:hard_count])
            for j in range(hard_count, i):
                qx, qy, ex, ey = lines[j]
                determinant = _det(dx, dy, ex, ey)
                if abs(determinant) <= _EPSILON:
                    if dx * ex + dy * ey > 0.0:
                        continue
                    point = (0.5 * (px + qx), 0.5 * (py + qy))
                else:
                    s = _det(ex, ey, px - qx, py - qy) / determinant
                    point = (px + s * dx, py + s * dy)
                wx, wy = ex - dx, ey - dy
                norm = math.hypot(wx, wy)
                if norm <= _EPSILON:
                    continue
                projected.append((point[0], point[1], wx / norm, wy / norm))
            count, candidate = _lp2(projected, radius, (-dy, dx), True)
            if count == len(projected):
                result = candidate
            distance = _det(dx, dy, px - result[0], py - result[1])
    return result


def _solve(
    hard: Sequence[tuple[float, float, float]],
    soft: Sequence[tuple[float, float, float]],
    preferred: Vec2,
    max_speed_m_s: float,
) -> Vec2:
    """The velocity nearest ``preferred`` within ``max_speed_m_s`` meeting every ``n·v >= b``.

    ``hard`` constraints (static obstacles) are kept whenever they can be; when the ``soft`` ones
    (peers) cannot all hold, the velocity with the smallest worst violation among them is taken.
    """
    lines = [_line(*c) for c in hard] + [_line(*c) for c in soft]
    count, result = _lp2(lines, max_speed_m_s, (preferred[0], preferred[1]), False)
    if count < len(lines):
        hard_count = len(hard) if count >= len(hard) else 0
        result = _lp3(lines, hard_count, count, max_speed_m_s, result)
    return Vec2(result[0], result[1])

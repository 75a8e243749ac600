"""The benchmark's baselines that need the ``bench`` extra: ORCA (pyrvo) and a CBF-QP (osqp).

Both see the true state of every drone (position and velocity), as MAPOF does.

ORCA (RVO2 through ``pyrvo``): the Circle example's values (neighbour distance 15 m, 10
neighbours, horizons 10 s, radius r_m / 2, the scenario's speed) unless a horizon is given, and
RVO2's own preferred-velocity perturbation (a random vector of length ≤ 1e-4, seeded per
scenario). Each step the simulator's agents are set to the drones' true positions and velocities,
one ORCA step gives the new velocity, and that velocity is the drone's command (first order: on
``copter`` it is the velocity set-point a companion computer would send). A point obstacle
becomes an octagon that contains its disc of radius r_m / 2 (so that centre distances stay ≥ r_m);
a drone that has arrived (and holds) becomes such an octagon too, so that the others take the
whole avoidance instead of expecting it to do half. With ``route``, the preferred velocity points
at the next waypoint of the drone's shortest collision-free route.

CBF-QP (Wang, Ames, Egerstedt 2017): double integrators with acceleration bound α per axis; for
a pair i, j ``h = sqrt(2·α_sum·(‖Δp‖ − D_s)) + Δpᵀ·Δv / ‖Δp‖`` (D_s = r_m) and the filter keeps
``ḣ ≥ −γ·h³`` by minimally changing the go-to-goal acceleration; each drone enforces half of a
drone-drone constraint (reciprocal shares) and the whole of a constraint to a static or
non-cooperating obstacle. Solved with osqp per drone and evaluation. On the copter the
acceleration a is sent as the velocity set-point ``v + a·accel/jerk``, which the jerk-limited
shaper turns back into about a.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import numpy as np
import pyrvo

from benchmarks.fleet_runner import CONTROL_PERIOD_S, Command, FleetView, copter_limits
from benchmarks.scenarios import DT_S, BenchScenario
from mapof_service.core.geometry import Vec2

ORCA_NEIGHBOR_DIST_M = 15.0
ORCA_MAX_NEIGHBORS = 10
ORCA_CIRCLE_HORIZON_S = 10.0
PERTURBATION_M_S = 1e-4
WAYPOINT_REACHED_M = 1.0

RouteFn = Callable[[BenchScenario, int], list[Vec2]]
"""The waypoints (ending at the goal) of drone ``i``'s shortest collision-free route."""


def _octagon(x: float, y: float, inner_radius_m: float) -> list[tuple[float, float]]:
    circumradius = inner_radius_m / math.cos(math.pi / 8.0)
    return [(x + circumradius * math.cos(k * math.pi / 4.0 + math.pi / 8.0),
             y + circumradius * math.sin(k * math.pi / 4.0 + math.pi / 8.0)) for k in range(8)]


class OrcaMethod:
    """ORCA on every drone (see the module docstring)."""

    def __init__(self, scenario: BenchScenario, dynamics: str,
                 horizon_s: float = ORCA_CIRCLE_HORIZON_S, route: RouteFn | None = None) -> None:
        self.scenario = scenario
        self.radius_m = scenario.params.r_m / 2.0
        self.sim = pyrvo.RVOSimulator()
        self.sim.set_time_step(CONTROL_PERIOD_S[dynamics])  # one ORCA step per evaluation
        self.sim.set_agent_defaults(ORCA_NEIGHBOR_DIST_M, ORCA_MAX_NEIGHBORS, horizon_s,
                                    horizon_s, self.radius_m, scenario.max_speed_m_s)
        starts = list(scenario.starts) + [p.start for p in scenario.passive]
        for start in starts:
            self.sim.add_agent((start.x, start.y))
        for obstacle in scenario.obstacles:
            self.sim.add_obstacle(_octagon(obstacle.x_m, obstacle.y_m,
                                           scenario.params.r_m - self.radius_m + obstacle.radius_m))
        self.sim.process_obstacles()
        self.rng = random.Random(f"orca-{scenario.name}-{horizon_s}")
        self.parked = [False] * scenario.drones
        self.waypoints = ([route(scenario, i) for i in range(scenario.drones)] if route
                          else [[goal] for goal in scenario.goals])
        self.next_waypoint = [0] * scenario.drones
        self.avoiding = [False] * scenario.drones
        self.counts = [0] * scenario.drones

    def _park(self, index: int, x: float, y: float) -> None:
        # The arrived drone holds: a static obstacle now; its agent moves far away.
        self.sim.add_obstacle(_octagon(x, y, self.scenario.params.r_m - self.radius_m))
        self.sim.process_obstacles()
        self.sim.set_agent_position(index, (1e6 + 100.0 * index, 1e6))
        self.sim.set_agent_velocity(index, (0.0, 0.0))
        self.sim.set_agent_pref_velocity(index, (0.0, 0.0))
        self.parked[index] = True

    def commands(self, view: FleetView) -> list[Command | None]:
        """One ORCA step from the true state; the new velocities are the commands."""
        sim = self.sim
        positions = view.positions.tolist()
        velocities = view.velocities.tolist()
        n = self.scenario.drones
        vmax = self.scenario.max_speed_m_s
        prefs: list[tuple[float, float]] = []
        for k, ((x, y), (vx, vy)) in enumerate(zip(positions, velocities, strict=True)):
            if k < n and view.arrived[k]:
                if not self.parked[k]:
                    self._park(k, x, y)
                prefs.append((0.0, 0.0))
                continue
            sim.set_agent_position(k, (x, y))
            sim.set_agent_velocity(k, (vx, vy))
            if k < n:
                target = self._target(k, x, y)
                px, py = target.x - x, target.y - y
                length = math.hypot(px, py)
                if length > vmax:
                    px, py = px * vmax / length, py * vmax / length
                angle = self.rng.uniform(0.0, math.tau)
                dist = self.rng.uniform(0.0, PERTURBATION_M_S)
                pref = (px + dist * math.cos(angle), py + dist * math.sin(angle))
            else:
                pref = (vx, vy)  # a passive drone keeps its course (it does not reciprocate)
            sim.set_agent_pref_velocity(k, pref)
            prefs.append(pref)
        sim.do_step()
        out: list[Command | None] = []
        for i in range(n):
            if view.arrived[i]:
                out.append(None)
                continue
            velocity = sim.get_agent_velocity(i)
            avoiding = math.hypot(velocity.x - prefs[i][0], velocity.y - prefs[i][1]) > 1e-3
            if avoiding != self.avoiding[i]:
                self.counts[i] += 1
                self.avoiding[i] = avoiding
            out.append(("velocity", velocity.x, velocity.y))
        return out

    def _target(self, index: int, x: float, y: float) -> Vec2:
        route = self.waypoints[index]
        k = self.next_waypoint[index]
        while k < len(route) - 1 and math.hypot(route[k].x - x, route[k].y - y) <= \
                WAYPOINT_REACHED_M:
            k += 1
        self.next_waypoint[index] = k
        return route[k]

    def switches(self) -> list[int]:
        """Changes between flying the preferred velocity and an ORCA-corrected one."""
        return self.counts


CBF_ACCEL_M_S2 = 1.75
"""Per-axis acceleration bound α (the box fits inside the copter's 2.5 m/s² disc)."""
CBF_GAMMA = 1.0
CBF_GOAL_GAIN_1_S = 1.0
CBF_VELOCITY_GAIN_1_S = 2.0
CBF_SENSING_M = 15.0
CBF_SLACK_COST = 1e2
"""Linear cost of the one slack that keeps the QP feasible (exact penalty: 0 when feasible)."""


_BOUND_CLIP = 10.0


class CbfMethod:
    """A CBF-QP safety filter on a go-to-goal controller, on every drone (module docstring).

    The QP has variables (a_x, a_y, s): minimise ½‖a − a_nom‖² + ½s² + c·s subject to the axis
    bounds, s ≥ 0 and every barrier row ``−Δpᵀa − s ≤ share·b``; the one slack ``s`` (zero
    whenever the constraints can all be met) keeps it feasible when they cannot (a soft CBF).
    When the nominal acceleration meets every row it is the optimum and osqp is not called.
    """

    def __init__(self, scenario: BenchScenario, dynamics: str) -> None:
        self.scenario = scenario
        self.dynamics = dynamics
        # On the copter the acceleration a becomes the velocity set-point v + a·lead: the
        # shaper accelerates by (set-point − v)·jerk/accel, so lead = accel/jerk gives about a.
        limits = copter_limits(scenario.max_speed_m_s)
        jerk = limits.jerk_limit_m_s3
        self.lead_s = limits.accel_limit_m_s2 / jerk if jerk else DT_S
        self.bodies = scenario.drones - 1 + len(scenario.passive) + len(scenario.obstacles)
        rows = 3 + self.bodies
        # Columns a_x, a_y: their bound row then every barrier row; column s: its row, barriers.
        # The pattern is fixed, so osqp factorises once and only the values change each step.
        barrier_rows = list(range(3, rows))
        indices = [0, *barrier_rows, 1, *barrier_rows, 2, *barrier_rows]
        indptr = [0, 1 + self.bodies, 2 + 2 * self.bodies, 3 + 3 * self.bodies]
        self.slack_values = [1.0] + [-1.0] * self.bodies
        data = [1.0] + [0.0] * self.bodies
        # The bench extra only: ORCA's CI test imports this module without osqp/scipy.
        import osqp
        from scipy import sparse

        pattern = sparse.csc_matrix((data * 2 + self.slack_values, indices, indptr),
                                    shape=(rows, 3))
        alpha = CBF_ACCEL_M_S2
        self.lower = np.array([-alpha, -alpha, 0.0] + [-np.inf] * self.bodies)
        self.problems = []
        for _ in range(scenario.drones):
            problem = osqp.OSQP()
            problem.setup(P=sparse.csc_matrix(np.eye(3)), q=np.array([0.0, 0.0, CBF_SLACK_COST]),
                          A=pattern, l=self.lower, u=np.ones(rows), verbose=False,
                          eps_abs=1e-6, eps_rel=1e-6, polishing=False, warm_starting=True,
                          max_iter=4000)
            self.problems.append(problem)
        self.statics = [(o.x_m, o.y_m) for o in scenario.obstacles]
        self.active: list[tuple[object, ...] | None] = [None] * scenario.drones
        self.counts = [0] * scenario.drones
        self.failures = 0
        self.softened = 0
        self.statuses: dict[str, int] = {}

    def commands(self, view: FleetView) -> list[Command | None]:
        """The filtered acceleration of every drone (copter: as a velocity set-point)."""
        n = self.scenario.drones
        positions = view.positions.tolist()
        velocities = view.velocities.tolist()
        out: list[Command | None] = []
        for i in range(n):
            if view.arrived[i]:
                out.append(None)
                continue
            ax, ay = self._filtered(i, positions, velocities, view.arrived)
            if self.dynamics == "copter":
                vx, vy = velocities[i]
                out.append(("velocity", vx + ax * self.lead_s, vy + ay * self.lead_s))
            else:
                out.append(("accel", ax, ay))
        return out

    def _filtered(self, i: int, positions: list[list[float]], velocities: list[list[float]],
                  arrived: list[bool]) -> tuple[float, float]:
        alpha = CBF_ACCEL_M_S2
        n = self.scenario.drones
        px, py = positions[i]
        vx, vy = velocities[i]
        goal = self.scenario.goals[i]
        dx, dy = CBF_GOAL_GAIN_1_S * (goal.x - px), CBF_GOAL_GAIN_1_S * (goal.y - py)
        speed = math.hypot(dx, dy)
        vmax = self.scenario.max_speed_m_s
        if speed > vmax:
            dx, dy = dx * vmax / speed, dy * vmax / speed
        nx = min(alpha, max(-alpha, CBF_VELOCITY_GAIN_1_S * (dx - vx)))
        ny = min(alpha, max(-alpha, CBF_VELOCITY_GAIN_1_S * (dy - vy)))
        d_s = self.scenario.params.r_m
        rows_x: list[float] = []
        rows_y: list[float] = []
        bounds: list[float] = []
        violated = False
        bodies = [(positions[j], velocities[j], j < n and not arrived[j])
                  for j in range(len(positions)) if j != i]
        bodies += [(list(o), [0.0, 0.0], False) for o in self.statics]
        for (ox, oy), (ovx, ovy), cooperating in bodies:
            dpx, dpy = px - ox, py - oy
            distance = math.hypot(dpx, dpy)
            if distance > CBF_SENSING_M:
                rows_x.append(0.0)
                rows_y.append(0.0)
                bounds.append(1.0)
                continue
            # Reciprocal share: half for a cooperating drone, the whole for anything else.
            alpha_sum, share = (2.0 * alpha, 0.5) if cooperating else (alpha, 1.0)
            dvx, dvy = vx - ovx, vy - ovy
            root = math.sqrt(2.0 * alpha_sum * max(distance - d_s, 1e-6))
            closing = dpx * dvx + dpy * dvy
            h = root + closing / distance
            bound = share * (CBF_GAMMA * h ** 3 * distance - closing ** 2 / distance ** 2
                             + dvx * dvx + dvy * dvy + alpha_sum * closing / root)
            # Rows scaled to unit normals, bounds clipped to where they can bind (|a| ≤ √2·α):
            # osqp converges on the normalised problem, not on the raw one.
            ux, uy = -dpx / distance, -dpy / distance
            bound = max(-_BOUND_CLIP, min(_BOUND_CLIP, bound / distance))
            rows_x.append(ux)
            rows_y.append(uy)
            bounds.append(bound)
            if ux * nx + uy * ny > bound:
                violated = True
        if not violated:
            self._mode(i, ())
            return nx, ny  # the nominal acceleration is safe: it is the QP's optimum
        problem = self.problems[i]
        problem.update(q=np.array([-nx, -ny, CBF_SLACK_COST]),
                       Ax=np.array([1.0, *rows_x, 1.0, *rows_y, *self.slack_values]),
                       u=np.array([alpha, alpha, np.inf, *bounds]))
        result = problem.solve(raise_error=False)
        if result.x is None or not np.isfinite(result.x).all():
            self.failures += 1
            speed = math.hypot(vx, vy)
            self._mode(i, ("brake",))
            if speed < 1e-9:
                return 0.0, 0.0
            return -vx / speed * alpha, -vy / speed * alpha
        if result.info.status_val not in (1, 2):  # not "solved" / "solved inaccurate"
            self.statuses[result.info.status] = self.statuses.get(result.info.status, 0) + 1
        ax, ay, slack = (float(v) for v in result.x)
        if slack > 1e-6:
            self.softened += 1
        binding = tuple(k for k, bound in enumerate(bounds)
                        if bound - (rows_x[k] * ax + rows_y[k] * ay) < 1e-4 + slack)
        self._mode(i, binding)
        return min(alpha, max(-alpha, ax)), min(alpha, max(-alpha, ay))

    def _mode(self, i: int, key: tuple[object, ...]) -> None:
        if self.active[i] is not None and key != self.active[i]:
            self.counts[i] += 1
        self.active[i] = key

    def switches(self) -> list[int]:
        """Changes of the set of binding barrier constraints per drone."""
        return self.counts

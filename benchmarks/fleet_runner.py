"""One fleet run of one method on one scenario under one dynamics model, with its metrics.

A *method* turns the fleet's true state into one command per drone and step; the runner applies
the dynamics, checks arrival and measures separation. Commands are

- ``("force", fx, fy)``: the paper's force F (MAPOF, APF);
- ``("velocity", vx, vy)``: a velocity, m/s (ORCA, mapof_plus's filtered output);
- ``("accel", ax, ay)``: an acceleration, m/s² (the CBF-QP);
- ``("position", x, y)``: a position target (the service's hand-over at the goal).

Dynamics (``--dynamics``):

- ``paper``: eqs. (9)-(10), ``m ξ'' = F − k_d ξ'``, speed-clipped. A velocity command v is flown
  as ``F = k_d·v`` (what the project's simulated vehicle does with a GUIDED velocity target), an
  acceleration a as ``F = m·a + k_d·ξ'`` (exact).
- ``copter``: ``core/copter.py`` (ArduCopter's accel-limited velocity/position controller, plus
  whatever lag/jerk the calibration adds). A force becomes a velocity setpoint as the service
  shapes it in velocity mode (``v = F / k_d`` clipped, a 0.3 m/s floor in region 1, a position
  target at the goal within 1 m); ORCA's velocity is the setpoint; the CBF's acceleration a is
  the setpoint ``v + a·dt``.
- ``kinematic``: first order, ``ξ' = v`` (ORCA's own model; a force flies as ``v = F / k_d``).

Methods are evaluated every ``CONTROL_PERIOD_S[dynamics]`` (copter: the service's 20 Hz) and
their commands held in between. Arrived drones stay where they arrived (hovering), still obstacles
for the others.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from benchmarks.scenarios import ARRIVAL_M, DT_S, K_D, MASS_KG, T_MAX_S, BenchScenario
from mapof_service.core import copter
from mapof_service.core.apf import apf_law
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import REGION_ATTRACT, LawResult, mapof_law

Command = tuple[str, float, float]

HANDOVER_M = 1.0
"""The service's velocity-mode hand-over distance (``ControlConfig.handover_distance_m``)."""
MIN_APPROACH_M_S = 0.3
"""The service's region-1 speed floor (``ControlConfig.min_approach_speed_m_s``)."""
ALTITUDE_M = 10.0


@dataclass(slots=True)
class FleetView:
    """What a method sees each step: the true state of every drone and of the passive ones."""

    time_s: float
    positions: np.ndarray
    """(N + P, 2) positions, metres; the N controlled drones first, then P passive ones."""
    velocities: np.ndarray
    """(N + P, 2) velocities, m/s."""
    arrived: list[bool]
    """Per controlled drone: already arrived (it hovers and needs no command)."""


class Method(Protocol):
    """A fleet controller: one command per controlled drone that has not arrived."""

    def commands(self, view: FleetView) -> list[Command | None]:
        """Commands for the N controlled drones (None for arrived ones)."""
        ...

    def switches(self) -> list[int]:
        """Per drone: how many times its mode (region, active set) changed so far."""
        ...


MethodFactory = Callable[[BenchScenario, str], Method]
"""Builds a method for a scenario and a dynamics name."""


class SwitchCounter:
    """Counts per-drone changes of a mode key (region and obstacle in use, active set...)."""

    def __init__(self, count: int) -> None:
        self.keys: list[object] = [None] * count
        self.started = [False] * count
        self.counts = [0] * count

    def update(self, index: int, key: object) -> None:
        """Record drone ``index``'s mode key for this step."""
        if self.started[index] and key != self.keys[index]:
            self.counts[index] += 1
        self.keys[index] = key
        self.started[index] = True


class PaperLawMethod:
    """The paper's MAPOF (``law="mapof"``) or the additive APF (``law="apf"``) on every drone.

    Each drone sees the static obstacles and every other drone (and passive obstacle) at its
    current position as a point obstacle, as ``core/simulator.py`` does.
    """

    def __init__(self, scenario: BenchScenario, dynamics: str, law: str) -> None:
        self.scenario = scenario
        self.law = law
        self.statics = list(scenario.obstacles)
        self.previous: list[LawResult | None] = [None] * scenario.drones
        self.counter = SwitchCounter(scenario.drones)
        self.shape = dynamics == "copter"

    def commands(self, view: FleetView) -> list[Command | None]:
        """One force per drone (copter: the service's velocity shaping of that force)."""
        params = self.scenario.params
        positions = view.positions.tolist()
        total = len(positions)
        out: list[Command | None] = []
        for i, goal in enumerate(self.scenario.goals):
            if view.arrived[i]:
                out.append(None)
                continue
            px, py = positions[i]
            position = Vec2(px, py)
            obstacles = self.statics + [Obstacle(positions[j][0], positions[j][1], 0.0)
                                        for j in range(total) if j != i]
            if self.law == "mapof":
                result = mapof_law(position, goal, obstacles, params, self.previous[i])
                self.previous[i] = result
                region = result.region
                force = result.force
                key: object = (region, result.obstacle_index if region != REGION_ATTRACT else None)
            else:
                apf = apf_law(position, goal, obstacles, params)
                force = apf.force
                key = len(apf.active)
                region = REGION_ATTRACT if not apf.active else 0
            self.counter.update(i, key)
            if self.shape:
                out.append(shape_force(position, goal, force, region, self.scenario.max_speed_m_s))
            else:
                out.append(("force", force.x, force.y))
        return out

    def switches(self) -> list[int]:
        """Region/obstacle-in-use changes (MAPOF) or active-set size changes (APF) per drone."""
        return self.counter.counts


def shape_force(position: Vec2, goal: Vec2, force: Vec2, region: int,
                max_speed_m_s: float) -> Command:
    """The service's velocity-mode shaping (mission/shaping.py) of a force, in the local frame."""
    to_goal = math.hypot(goal.x - position.x, goal.y - position.y)
    if region == REGION_ATTRACT and to_goal <= HANDOVER_M:
        return ("position", goal.x, goal.y)
    vx, vy = force.x / K_D, force.y / K_D
    speed = math.hypot(vx, vy)
    if speed > max_speed_m_s:
        vx, vy = vx * max_speed_m_s / speed, vy * max_speed_m_s / speed
        speed = max_speed_m_s
    floor = min(MIN_APPROACH_M_S, max_speed_m_s)
    if region == REGION_ATTRACT and 0.0 < speed < floor:
        vx, vy = vx * floor / speed, vy * floor / speed
    return ("velocity", vx, vy)


def copter_limits(max_speed_m_s: float) -> copter.CopterLimits:
    """The copter model's limits on main (ArduCopter defaults or the calibrated ones)."""
    return copter.CopterLimits(speed_limit_m_s=max_speed_m_s)


@dataclass(slots=True)
class RunResult:
    """Metrics of one run (all distances in metres, times in seconds)."""

    scenario: str
    group: str
    family: str
    method: str
    dynamics: str
    drones: int
    success: bool
    arrived: int
    time_all_s: float | None
    min_separation_m: float
    """Smallest centre distance between two drones (controlled or passive, one controlled)."""
    min_obstacle_m: float
    """Smallest distance from a controlled drone to a static obstacle's edge."""
    r_m: float
    path_m: float
    shortest_m: float
    switches: int
    evaluations: int
    eval_time_s: float
    wall_s: float
    tracks: list[list[tuple[float, float]]] | None = None
    error: str | None = None
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def min_clearance_m(self) -> float:
        """The smaller of the drone-drone and drone-obstacle distances."""
        return min(self.min_separation_m, self.min_obstacle_m)

    @property
    def path_ratio(self) -> float:
        """Summed flown path over summed shortest path."""
        return self.path_m / self.shortest_m if self.shortest_m > 0 else math.nan

    @property
    def us_per_eval(self) -> float:
        """Method time per drone evaluation, microseconds."""
        return self.eval_time_s / self.evaluations * 1e6 if self.evaluations else math.nan


def _paper_step(pos: np.ndarray, vel: np.ndarray, force: np.ndarray, vmax: float) -> None:
    vel += (force - K_D * vel) / MASS_KG * DT_S
    speed = np.hypot(vel[:, 0], vel[:, 1])
    over = speed > vmax
    if over.any():
        vel[over] *= (vmax / speed[over])[:, None]
    pos += vel * DT_S


CONTROL_PERIOD_S = {"copter": 0.05, "paper": DT_S, "kinematic": DT_S}
"""How often the methods are evaluated: on ``copter`` at the service's 20 Hz (``control.rate_hz``),
the command held in between; on the paper's model every step, as the paper simulates."""


def run(scenario: BenchScenario, method_name: str, factory: MethodFactory, dynamics: str,
        *, record_tracks: bool = False, t_max_s: float = T_MAX_S,
        control_period_s: float | None = None) -> RunResult:
    """Fly ``scenario`` with every drone on the method; returns the run's metrics."""
    wall_start = time.perf_counter()
    n = scenario.drones
    passive = scenario.passive
    total = n + len(passive)
    vmax = scenario.max_speed_m_s
    starts = list(scenario.starts) + [p.start for p in passive]
    goals = list(scenario.goals) + [p.goal for p in passive]
    goal_array = np.array(goals, dtype=float)
    pos = np.array(starts, dtype=float)
    vel = np.zeros((total, 2))
    arrived = [False] * n
    arrival_time: list[float | None] = [None] * n
    path = np.zeros(total)
    statics = np.array([(o.x_m, o.y_m, o.radius_m) for o in scenario.obstacles],
                       dtype=float).reshape(-1, 3)
    limits = copter_limits(vmax)
    states = [copter.CopterState(east_m=s.x, north_m=s.y, up_m=ALTITUDE_M) for s in starts]
    method = factory(scenario, dynamics)
    min_sep = math.inf
    min_obs = math.inf
    evaluations = 0
    eval_time = 0.0
    steps = math.ceil(t_max_s / DT_S)
    record_every = max(1, round(0.1 / DT_S))
    tracks: list[list[tuple[float, float]]] = [[tuple(s)] for s in starts]
    pair_i, pair_j = np.triu_indices(total, 1)
    pair_keep = pair_i < n  # pairs with at least one controlled drone (passive come last)
    pair_i, pair_j = pair_i[pair_keep], pair_j[pair_keep]
    k_eta = scenario.params.k_eta
    time_s = 0.0
    period = control_period_s if control_period_s is not None else CONTROL_PERIOD_S[dynamics]
    period_steps = max(1, round(period / DT_S))
    commands: list[Command | None] = [None] * n
    for step in range(1, steps + 1):
        time_s = step * DT_S
        if (step - 1) % period_steps == 0:
            view = FleetView(time_s - DT_S, pos.copy(), vel.copy(), list(arrived))
            tick = time.perf_counter()
            commands = method.commands(view)
            eval_time += time.perf_counter() - tick
            evaluations += n - sum(arrived)
        else:
            commands = [None if arrived[i] else c for i, c in enumerate(commands)]
        # Passive drones fly F1 alone.
        full: list[Command | None] = list(commands)
        for k in range(len(passive)):
            index = n + k
            fx = k_eta * (goal_array[index, 0] - pos[index, 0])
            fy = k_eta * (goal_array[index, 1] - pos[index, 1])
            if dynamics == "copter":
                p = Vec2(float(pos[index, 0]), float(pos[index, 1]))
                full.append(shape_force(p, goals[index], Vec2(fx, fy), REGION_ATTRACT, vmax))
            else:
                full.append(("force", fx, fy))
        previous = pos.copy()
        _apply(dynamics, full, pos, vel, states, limits, vmax)
        path += np.hypot(*(pos - previous).T)
        # Separation (centre distances) and clearance to the static obstacles.
        if len(pair_i):
            delta = pos[pair_i] - pos[pair_j]
            min_sep = min(min_sep, float(np.sqrt((delta * delta).sum(axis=1)).min()))
        if len(statics):
            dx = pos[:n, 0, None] - statics[None, :, 0]
            dy = pos[:n, 1, None] - statics[None, :, 1]
            clearance = np.sqrt(dx * dx + dy * dy) - statics[None, :, 2]
            min_obs = min(min_obs, float(clearance.min()))
        for i in range(n):
            if not arrived[i] and math.hypot(*(pos[i] - goal_array[i])) <= ARRIVAL_M:
                arrived[i] = True
                arrival_time[i] = time_s
                if dynamics != "copter":
                    vel[i] = 0.0
        if record_tracks and step % record_every == 0:
            for i in range(total):
                tracks[i].append((float(pos[i, 0]), float(pos[i, 1])))
        if all(arrived):
            break
    if record_tracks:
        for i in range(total):
            tracks[i].append((float(pos[i, 0]), float(pos[i, 1])))
    success = all(arrived)
    return RunResult(
        scenario=scenario.name,
        group=scenario.group,
        family=scenario.family,
        method=method_name,
        dynamics=dynamics,
        drones=n,
        success=success,
        arrived=sum(arrived),
        time_all_s=max(t for t in arrival_time if t is not None) if success else None,
        min_separation_m=min_sep,
        min_obstacle_m=min_obs,
        r_m=scenario.params.r_m,
        path_m=float(path[:n].sum()),
        shortest_m=float(sum(scenario.shortest_m())),
        switches=sum(method.switches()),
        evaluations=evaluations,
        eval_time_s=eval_time,
        wall_s=time.perf_counter() - wall_start,
        tracks=tracks if record_tracks else None,
    )


def _apply(dynamics: str, commands: Sequence[Command | None], pos: np.ndarray, vel: np.ndarray,
           states: list[copter.CopterState], limits: copter.CopterLimits, vmax: float) -> None:
    if dynamics == "copter":
        for i, command in enumerate(commands):
            # An arrived drone brakes and holds where it stops (the service's "hold").
            motion = _BRAKE if command is None else _motion(command)
            states[i] = copter.step(states[i], motion, DT_S, limits)
            pos[i, 0], pos[i, 1] = states[i].east_m, states[i].north_m
            vel[i, 0], vel[i, 1] = states[i].velocity_east_m_s, states[i].velocity_north_m_s
        return
    force = np.zeros_like(pos)
    frozen = np.zeros(len(pos), dtype=bool)
    for i, command in enumerate(commands):
        if command is None:
            frozen[i] = True
            continue
        kind, a, b = command
        if dynamics == "kinematic":
            if kind == "force":
                a, b = a / K_D, b / K_D
            elif kind == "accel":
                a, b = vel[i, 0] + a * DT_S, vel[i, 1] + b * DT_S
            elif kind == "position":
                a, b = a - pos[i, 0], b - pos[i, 1]
            force[i] = (a, b)
        elif kind == "force":
            force[i] = (a, b)
        elif kind == "velocity":
            force[i] = (K_D * a, K_D * b)
        elif kind == "accel":
            force[i] = (MASS_KG * a + K_D * vel[i, 0], MASS_KG * b + K_D * vel[i, 1])
        else:  # position: the simulated vehicle's position hold, F = k_d·clip(k_p·error, vmax)
            ex, ey = a - pos[i, 0], b - pos[i, 1]
            scale = min(1.0, vmax / max(math.hypot(ex, ey), 1e-12))
            force[i] = (K_D * ex * scale, K_D * ey * scale)
    if dynamics == "kinematic":
        speed = np.hypot(force[:, 0], force[:, 1])
        over = speed > vmax
        force[over] *= (vmax / speed[over])[:, None]
        vel[:] = np.where(frozen[:, None], 0.0, force)
        pos += vel * DT_S
        return
    moving = ~frozen
    sub_pos, sub_vel = pos[moving], vel[moving]
    _paper_step(sub_pos, sub_vel, force[moving], vmax)
    pos[moving], vel[moving] = sub_pos, sub_vel
    vel[frozen] = 0.0


_BRAKE = copter.MotionCommand(horizontal="brake", vertical="altitude", up_m=ALTITUDE_M)


def _motion(command: Command) -> copter.MotionCommand:
    kind, a, b = command
    if kind == "position":
        return copter.MotionCommand(horizontal="position", vertical="altitude", east_m=a,
                                    north_m=b, up_m=ALTITUDE_M)
    if kind == "velocity":
        return copter.MotionCommand(horizontal="velocity", vertical="altitude",
                                    velocity_east_m_s=a, velocity_north_m_s=b, up_m=ALTITUDE_M)
    raise ValueError(f"a {kind} command has no copter set-point: the method must shape it")


class MapofPlusMethod:
    """``mapof_plus`` (core/law_plus.py) on every drone, as core/fleet_sim.py wires it.

    Each drone's law gets the static obstacles, plans its route once at the start (and again
    when the law asks for it), and sees the others as peers with their true velocities (message
    age 0; an arrived drone or a passive one is not cooperative). ``features_off`` names the
    ``MapofPlusParams`` switches turned off (ablation).
    """

    def __init__(self, scenario: BenchScenario, dynamics: str,
                 features_off: tuple[str, ...] = ()) -> None:
        from mapof_service.core.law_plus import MapofPlusLaw, MapofPlusParams

        self.scenario = scenario
        plus = MapofPlusParams(max_speed_m_s=scenario.max_speed_m_s,
                               **dict.fromkeys(features_off, False))
        self.ids = [f"uav{i + 1:02d}" for i in range(scenario.drones + len(scenario.passive))]
        self.laws = []
        for i, (start, goal) in enumerate(zip(scenario.starts, scenario.goals, strict=True)):
            law = MapofPlusLaw(scenario.params, plus, self.ids[i])
            law.set_static_obstacles(scenario.obstacles)
            law.plan(start, goal)
            self.laws.append(law)
        self.counter = SwitchCounter(scenario.drones)
        self.replans = 0
        # Older law_plus had no ``cooperative`` flag (arrived and passive peers look alike).
        from mapof_service.core.law_plus import PeerState

        self.cooperative_field = "cooperative" in PeerState._fields

    def commands(self, view: FleetView) -> list[Command | None]:
        """One velocity command per drone."""
        from mapof_service.core.law_plus import PeerState

        n = self.scenario.drones
        positions = [Vec2(x, y) for x, y in view.positions.tolist()]
        velocities = [Vec2(x, y) for x, y in view.velocities.tolist()]
        out: list[Command | None] = []
        for i, law in enumerate(self.laws):
            if view.arrived[i]:
                out.append(None)
                continue
            if self.cooperative_field:
                peers = [PeerState(self.ids[j], positions[j], velocities[j], 0.0, 0.0,
                                   j < n and not view.arrived[j])
                         for j in range(len(positions)) if j != i]
            else:
                peers = [PeerState(self.ids[j], positions[j], velocities[j], 0.0, 0.0)
                         for j in range(len(positions)) if j != i]
            goal = self.scenario.goals[i]
            result = law.command(positions[i], velocities[i], goal, peers)
            if result.replan_needed:
                law.plan(positions[i], goal)
                self.replans += 1
            self.counter.update(i, (result.mode, result.cluster, result.peer_id))
            out.append(("velocity", result.velocity.x, result.velocity.y))
        return out

    def switches(self) -> list[int]:
        """Changes of what shaped the command (mode, cluster, peer) per drone."""
        return self.counter.counts

"""Fixed-step simulation of a fleet where every drone flies the same law (pure, no I/O).

Each drone flies ``mapof`` (the paper's law; every other drone is one of its obstacles, at its
current position) or ``mapof_plus`` (``core/law_plus.py``; the others are peers with their
velocities) on one of two vehicle models:

``paper``
    The paper's m ξ̈ = F − k_d ξ̇ (eqs. 9-10). ``mapof`` applies its force; ``mapof_plus``'s
    velocity command ``v`` is applied as ``F = k_d · v`` (steady state ``v``, time constant
    ``m / k_d``).
``copter``
    core/copter.py's GUIDED velocity controller (speed and acceleration limits). ``mapof_plus``
    sends its velocity; ``mapof`` sends ``F / k_d`` clipped to the speed limit (the service's
    velocity mode).

The law runs every ``control_period_s`` (default: every step) and its command is held between
evaluations; ``command_delay_s`` delays every command by a pure transport lag the law does not
model (for robustness tests). A drone that arrives within the tolerance stops (``paper``: at once;
``copter``: brakes at its limit) and stays an obstacle for the others. Static obstacles are points
with an optional radius.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mapof_service.core import copter
from mapof_service.core.dynamics import SecondOrderParams, second_order_step
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import LawResult, MapofParams, mapof_law
from mapof_service.core.law_plus import MapofPlusLaw, MapofPlusParams, PeerState
from mapof_service.core.progress import Progress, excused

FleetLaw = Literal["mapof", "mapof_plus"]
"""The law every drone of a fleet simulation flies."""
VehicleModel = Literal["paper", "copter"]
"""The vehicle model of a fleet simulation."""


@dataclass(frozen=True, slots=True)
class FleetDrone:
    """One drone of the fleet: start, goal, id (ties of the reciprocal rule), radius."""

    start: Vec2
    goal: Vec2
    uav_id: str = ""
    radius_m: float = 0.0
    """The drone's own size as the others see it, metres."""
    avoids: bool = True
    """False: a moving obstacle flying F1 alone (the paper's Test 2 second UAV), which the
    others see as a peer that does not cooperate; the run does not wait for it to arrive."""


@dataclass(slots=True)
class DroneRun:
    """The record and metrics of one drone."""

    drone: FleetDrone
    reached: bool = False
    time_s: float = 0.0
    """Arrival time (the time limit if it did not arrive), seconds."""
    path_length_m: float = 0.0
    min_clearance_m: float = math.inf
    """Smallest distance to a static obstacle's edge (inf without static obstacles), metres."""
    min_separation_m: float = math.inf
    """Smallest centre distance to another drone (inf when alone), metres."""
    min_separation_at_s: float = 0.0
    """When that smallest distance occurred, seconds."""
    switches: int = 0
    """Number of changes of what shaped the command (region / obstacle, or mode)."""
    law_evaluations: int = 0
    longest_no_progress_s: float = 0.0
    """Longest time the goal did not come ``stuck_min_progress_m`` closer, seconds."""
    longest_stall_s: float = 0.0
    """The same without the excused time (giving way to moving peers, flying the route freely;
    ``core.progress.excused``): what the service's stuck detector compares with
    ``failsafe.stuck_time_s``, seconds."""
    trajectory: list[Vec2] = field(default_factory=list)
    """Positions every ``record_interval_s`` plus the final one."""


@dataclass(frozen=True, slots=True)
class FleetResult:
    """A fleet simulation's runs and the fleet-wide figures."""

    runs: list[DroneRun]
    time_s: float
    """Simulated time when every avoiding drone had arrived (or the limit), seconds."""

    @property
    def all_reached(self) -> bool:
        """Whether every avoiding drone arrived."""
        return all(run.reached for run in self.runs if run.drone.avoids)

    @property
    def min_separation_m(self) -> float:
        """Smallest centre distance between any two drones, metres."""
        return min((run.min_separation_m for run in self.runs), default=math.inf)

    @property
    def min_clearance_m(self) -> float:
        """Smallest distance from any drone to a static obstacle's edge, metres."""
        return min((run.min_clearance_m for run in self.runs), default=math.inf)


def plus_params_for(
    vehicle: VehicleModel,
    dynamics: SecondOrderParams,
    copter_limits: copter.CopterLimits,
    control_period_s: float,
) -> MapofPlusParams:
    """``MapofPlusParams`` whose response model matches the simulated vehicle.

    The lag is the control period plus the vehicle's own: ``m / k_d`` for the paper model,
    ``copter.response_lag_s`` for the copter model; the braking the filter counts on (a share of
    it, ``braking_fraction``) is the vehicle's: ``copter.braking_deceleration_m_s2``.
    """
    speed = dynamics.max_speed_m_s or copter_limits.speed_limit_m_s
    if vehicle == "paper":
        lag = dynamics.mass_kg / dynamics.k_d + control_period_s
        accel = dynamics.k_d * speed / dynamics.mass_kg
    else:
        lag = copter.response_lag_s(copter_limits, speed) + control_period_s
        accel = copter.braking_deceleration_m_s2(copter_limits)
    return MapofPlusParams(max_speed_m_s=speed, response_lag_s=lag, accel_limit_m_s2=accel)


def simulate_fleet(
    drones: Sequence[FleetDrone],
    static_obstacles: Sequence[Obstacle],
    params: MapofParams,
    dynamics: SecondOrderParams,
    *,
    law: FleetLaw = "mapof_plus",
    plus: MapofPlusParams | None = None,
    vehicle: VehicleModel = "paper",
    copter_limits: copter.CopterLimits | None = None,
    control_period_s: float | None = None,
    command_delay_s: float = 0.0,
    record_interval_s: float = 0.1,
    stuck_min_progress_m: float = 0.5,
) -> FleetResult:
    """Simulate every drone on ``law`` together; the time step and limits come from ``dynamics``.

    ``dynamics.max_speed_m_s`` is the speed limit of both models; ``copter_limits`` defaults to
    ArduCopter's with that speed limit; ``plus`` defaults to ``plus_params_for`` the vehicle.
    Progress is watched as the service's stuck detector does (core/progress.py, at every law
    evaluation, ``stuck_min_progress_m``); nothing is held here, the runs report the longest
    stretches (``DroneRun.longest_stall_s``).
    """
    count = len(drones)
    dt = dynamics.dt_s
    speed_limit = dynamics.max_speed_m_s
    if copter_limits is None:
        # The calibrated model (jerk-limited, ArduCopter's defaults) with the run's speed limit.
        copter_limits = copter.CopterLimits(speed_limit_m_s=speed_limit or 2.0)
    if plus is None:
        plus = plus_params_for(
            vehicle, dynamics, copter_limits, control_period_s or dynamics.dt_s
        )
    statics = list(static_obstacles)
    ids = [d.uav_id or f"uav{i + 1:02d}" for i, d in enumerate(drones)]
    laws: list[MapofPlusLaw] = []
    if law == "mapof_plus":
        for i, drone in enumerate(drones):
            planner = MapofPlusLaw(params, plus, ids[i])
            planner.set_static_obstacles(statics)
            planner.plan(drone.start, drone.goal)
            laws.append(planner)
    previous: list[LawResult | None] = [None] * count
    pos = np.array([[d.start.x, d.start.y] for d in drones], dtype=float).reshape(-1, 2)
    vel = np.zeros((count, 2))
    states = [copter.CopterState(east_m=d.start.x, north_m=d.start.y, up_m=5.0) for d in drones]
    runs = [DroneRun(drone=d, trajectory=[d.start]) for d in drones]
    done = [False] * count
    keys: list[object] = [None] * count
    progress = [Progress.reset(0.0) for _ in range(count)]
    commands = [(0.0, 0.0)] * count
    delay_steps = max(0, round(command_delay_s / dt))
    pipelines = [deque([(0.0, 0.0)] * delay_steps) for _ in range(count)]
    period_steps = max(1, round((control_period_s or dt) / dt))
    record_every = max(1, round(record_interval_s / dt))
    steps = math.ceil(dynamics.t_max_s / dt)
    tolerance = dynamics.arrival_tolerance_m
    static_xy = np.array([(o.x_m, o.y_m) for o in statics], dtype=float).reshape(-1, 2)
    static_r = np.array([o.radius_m for o in statics], dtype=float)
    time_s = 0.0
    for step_index in range(1, steps + 1):
        time_s = step_index * dt
        if (step_index - 1) % period_steps == 0:
            for i in range(count):
                if done[i]:
                    commands[i] = (0.0, 0.0)
                    continue
                position = Vec2(float(pos[i, 0]), float(pos[i, 1]))
                key: object
                excuse = False
                if not drones[i].avoids:
                    goal = drones[i].goal
                    commands[i] = (params.k_eta * (goal.x - position.x),
                                   params.k_eta * (goal.y - position.y))
                    continue
                if law == "mapof_plus":
                    peers = [
                        PeerState(
                            ids[j],
                            Vec2(float(pos[j, 0]), float(pos[j, 1])),
                            Vec2(float(vel[j, 0]), float(vel[j, 1])),
                            0.0,
                            drones[j].radius_m,
                            drones[j].avoids and not done[j],
                        )
                        for j in range(count)
                        if j != i
                    ]
                    result = laws[i].command(
                        position, Vec2(float(vel[i, 0]), float(vel[i, 1])), drones[i].goal, peers
                    )
                    if result.replan_needed:
                        laws[i].plan(position, drones[i].goal)
                    commands[i] = (result.velocity.x, result.velocity.y)
                    key = (result.mode, result.cluster, result.peer_id)
                    excuse = excused(result)
                else:
                    obstacles = statics + [
                        Obstacle(float(pos[j, 0]), float(pos[j, 1]), drones[j].radius_m)
                        for j in range(count)
                        if j != i
                    ]
                    law_result = mapof_law(position, drones[i].goal, obstacles, params, previous[i])
                    previous[i] = law_result
                    fx, fy = law_result.force
                    commands[i] = (fx, fy)
                    key = (law_result.region, law_result.obstacle_index)
                run = runs[i]
                goal = drones[i].goal
                watch = progress[i].update(
                    time_s - dt, math.hypot(goal.x - position.x, goal.y - position.y),
                    stuck_min_progress_m, excuse,
                )
                progress[i] = watch
                run.longest_no_progress_s = max(
                    run.longest_no_progress_s, watch.no_progress_s(time_s - dt)
                )
                run.longest_stall_s = max(run.longest_stall_s, watch.stalled_s(time_s - dt))
                run.law_evaluations += 1
                if run.law_evaluations > 1 and key != keys[i]:
                    run.switches += 1
                keys[i] = key
        for i in range(count):
            applied = commands[i]
            if delay_steps:
                pipelines[i].append(applied)
                applied = pipelines[i].popleft()
            old_x, old_y = float(pos[i, 0]), float(pos[i, 1])
            if vehicle == "paper":
                if done[i]:
                    continue
                if law == "mapof_plus" and drones[i].avoids:
                    fx, fy = dynamics.k_d * applied[0], dynamics.k_d * applied[1]
                else:
                    fx, fy = applied
                x, y, vx, vy = second_order_step(
                    old_x, old_y, float(vel[i, 0]), float(vel[i, 1]), fx, fy,
                    mass_kg=dynamics.mass_kg, k_d=dynamics.k_d, dt_s=dt,
                    max_speed_m_s=speed_limit,
                )
            else:
                if done[i]:
                    motion = copter.MotionCommand(horizontal="brake", vertical="climb_rate")
                else:
                    cx, cy = applied
                    if law == "mapof" or not drones[i].avoids:
                        cx, cy = cx / dynamics.k_d, cy / dynamics.k_d
                    motion = copter.MotionCommand(
                        horizontal="velocity", vertical="climb_rate",
                        velocity_east_m_s=cx, velocity_north_m_s=cy,
                    )
                state = copter.step(states[i], motion, dt, copter_limits)
                states[i] = state
                x, y = state.east_m, state.north_m
                vx, vy = state.velocity_east_m_s, state.velocity_north_m_s
            pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1] = x, y, vx, vy
            run = runs[i]
            if not done[i]:
                run.path_length_m += math.hypot(x - old_x, y - old_y)
                run.time_s = time_s
                goal = drones[i].goal
                if math.hypot(goal.x - x, goal.y - y) <= tolerance:
                    run.reached = True
                    done[i] = True
                    if vehicle == "paper":
                        vel[i] = 0.0
                    run.trajectory.append(Vec2(x, y))
            if step_index % record_every == 0:
                run.trajectory.append(Vec2(x, y))
        _measure(pos, static_xy, static_r, runs, time_s)
        if all(done[i] or not drones[i].avoids for i in range(count)):
            break
    for i, run in enumerate(runs):
        final = Vec2(float(pos[i, 0]), float(pos[i, 1]))
        if run.trajectory[-1] != final:
            run.trajectory.append(final)
    return FleetResult(runs, time_s)


def _measure(
    pos: np.ndarray,
    static_xy: np.ndarray,
    static_r: np.ndarray,
    runs: list[DroneRun],
    time_s: float,
) -> None:
    count = len(runs)
    if count > 1:
        diff = pos[:, None, :] - pos[None, :, :]
        distance = np.sqrt((diff * diff).sum(axis=2))
        np.fill_diagonal(distance, np.inf)
        nearest = distance.min(axis=1)
        for i in range(count):
            if nearest[i] < runs[i].min_separation_m:
                runs[i].min_separation_m = float(nearest[i])
                runs[i].min_separation_at_s = time_s
    if len(static_r):
        diff = pos[:, None, :] - static_xy[None, :, :]
        clearance = (np.sqrt((diff * diff).sum(axis=2)) - static_r[None, :]).min(axis=1)
        for i in range(count):
            if clearance[i] < runs[i].min_clearance_m:
                runs[i].min_clearance_m = float(clearance[i])

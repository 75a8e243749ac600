"""Fixed-step simulation of UAVs under MAPOF (or the additive APF) with the paper's model.

Every agent follows m xi'' = F(xi) - k_d xi' (eqs. 9-10). An agent's law is ``mapof``, ``apf`` or
``attract`` (F1 alone, the paper's Test 2 second UAV). Each avoiding agent sees the static
obstacles and every other agent (at its current position, with its radius) as obstacles. A run
ends when every avoiding agent has arrived within the tolerance or at the time limit.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from mapof_service.core.apf import apf_law
from mapof_service.core.dynamics import SecondOrderParams, second_order_step
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import LawResult, MapofParams, mapof_law


class LawChoice(enum.StrEnum):
    """Which control law an agent flies."""

    MAPOF = "mapof"
    """The paper's multiple artificial potential functions."""
    APF = "apf"
    """The classic additive potential field (the paper's foil)."""
    ATTRACT = "attract"
    """F1 alone (no avoidance): a moving obstacle flying to its own goal."""


@dataclass(frozen=True, slots=True)
class AgentSpec:
    """One simulated UAV: where it starts, where it goes, how it decides."""

    start: Vec2
    goal: Vec2
    law: LawChoice = LawChoice.MAPOF
    radius_m: float = 0.0
    """The agent's own size as others see it, metres."""


@dataclass(frozen=True, slots=True)
class SwitchPoint:
    """Where the applied force changed (the paper's black dots)."""

    time_s: float
    position: Vec2
    region: int
    """Region entered (MAPOF); for APF the number of active obstacles."""


@dataclass(slots=True)
class AgentRun:
    """The record and metrics of one agent's flight."""

    spec: AgentSpec
    reached: bool = False
    time_s: float = 0.0
    """Arrival time (or the time limit if it did not arrive), seconds."""
    path_length_m: float = 0.0
    min_clearance_m: float = math.inf
    """Smallest distance to any obstacle's edge (static or moving), metres."""
    switches: int = 0
    """Number of force changes (region or obstacle in use, or APF's active set)."""
    switch_points: list[SwitchPoint] = field(default_factory=list)
    trajectory: list[Vec2] = field(default_factory=list)
    """Positions sampled every ``record_interval_s``, plus the final one."""


def simulate(
    agents: Sequence[AgentSpec],
    static_obstacles: Sequence[Obstacle],
    params: MapofParams,
    dynamics: SecondOrderParams,
    *,
    record_interval_s: float = 0.02,
) -> list[AgentRun]:
    """Simulate all agents together; returns one ``AgentRun`` per agent, in order."""
    count = len(agents)
    statics = list(static_obstacles)
    state = [[a.start.x, a.start.y, 0.0, 0.0] for a in agents]
    runs = [AgentRun(spec=a, trajectory=[a.start]) for a in agents]
    avoiding = [a.law is not LawChoice.ATTRACT for a in agents]
    done = [False] * count
    previous: list[LawResult | None] = [None] * count
    mode_key: list[object] = [None] * count
    dt = dynamics.dt_s
    steps = math.ceil(dynamics.t_max_s / dt)
    record_every = max(1, round(record_interval_s / dt))
    tolerance = dynamics.arrival_tolerance_m
    moving = count > 1

    for step in range(1, steps + 1):
        time_s = step * dt
        positions = [(s[0], s[1]) for s in state]
        for i, agent in enumerate(agents):
            if done[i]:
                continue
            px, py = positions[i]
            position = Vec2(px, py)
            if moving:
                obstacles = statics + [
                    Obstacle(positions[j][0], positions[j][1], agents[j].radius_m)
                    for j in range(count)
                    if j != i
                ]
            else:
                obstacles = statics
            key: object
            if agent.law is LawChoice.MAPOF:
                result = mapof_law(position, agent.goal, obstacles, params, previous[i])
                previous[i] = result
                force = result.force
                key = (result.region, result.obstacle_index if result.region != 1 else None)
                region = result.region
            elif agent.law is LawChoice.APF:
                apf = apf_law(position, agent.goal, obstacles, params)
                force = apf.force
                key = apf.active
                region = len(apf.active)
            else:
                force = Vec2(
                    params.k_eta * (agent.goal.x - px), params.k_eta * (agent.goal.y - py)
                )
                key = None
                region = 1
            run = runs[i]
            if avoiding[i]:
                if step > 1 and key != mode_key[i]:
                    run.switches += 1
                    run.switch_points.append(SwitchPoint(time_s - dt, position, region))
                mode_key[i] = key
                for ox, oy, radius in obstacles:
                    clearance = math.hypot(px - ox, py - oy) - radius
                    run.min_clearance_m = min(run.min_clearance_m, clearance)
            s = state[i]
            x, y, vx, vy = second_order_step(
                s[0],
                s[1],
                s[2],
                s[3],
                force.x,
                force.y,
                mass_kg=dynamics.mass_kg,
                k_d=dynamics.k_d,
                dt_s=dt,
                max_speed_m_s=dynamics.max_speed_m_s,
            )
            run.path_length_m += math.hypot(x - s[0], y - s[1])
            state[i] = [x, y, vx, vy]
            run.time_s = time_s
            if step % record_every == 0:
                run.trajectory.append(Vec2(x, y))
            if avoiding[i] and math.hypot(agent.goal.x - x, agent.goal.y - y) <= tolerance:
                run.reached = True
                done[i] = True
                state[i][2] = state[i][3] = 0.0
                run.trajectory.append(Vec2(x, y))
        if all(done[i] or not avoiding[i] for i in range(count)):
            break
    for i, run in enumerate(runs):
        final = Vec2(state[i][0], state[i][1])
        if run.trajectory[-1] != final:
            run.trajectory.append(final)
    return runs

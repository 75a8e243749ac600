"""Benchmark the MAPOF law and the simulator: microseconds per evaluation, steps per second.

Run: ``python benchmarks/bench_law.py``. The law runs at 20 Hz on a Pi Zero 2W (about 10x slower
than a desktop core); targets on a desktop core: <= 5 us with 3 obstacles while the partition is
active, <= 20 us with 100 obstacles. Finite-input checks are on in every figure.

``mapof_plus`` (issue 10): per evaluation with 12 peers and 30 static obstacles, excluding
re-plans, <= 100 us median and <= 1 ms p99; a route re-plan around 30 discs <= 50 ms. Scenes are
seeded: the drone somewhere on its route through a 30-obstacle field, 12 peers 3.5-20 m away at up
to 2 m/s with message ages up to 0.2 s. ``--plus-only`` prints only these figures.
"""

from __future__ import annotations

import math
import random
import statistics
import sys
import time
import timeit
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mapof_service.core.dynamics import SecondOrderParams
from mapof_service.core.geometry import Obstacle, ObstacleArray, Vec2
from mapof_service.core.law import MapofParams, PaperConditionWarning, mapof_law
from mapof_service.core.law_plus import MapofPlusLaw, MapofPlusParams, PeerState, plan_route
from mapof_service.core.simulator import AgentSpec, simulate


def per_call_us(statement: object, number: int) -> float:
    """Best-of-7 microseconds per call of ``statement``."""
    timer = timeit.Timer(statement)  # type: ignore[arg-type]
    return min(timer.repeat(repeat=7, number=number)) / number * 1e6


def main() -> None:
    """Print the benchmark figures."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PaperConditionWarning)
        params = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=2, r_d=4, temp_target_distance_m=3)
    goal = Vec2(24.0, 2.0)
    three = [Obstacle(6.0, 0.0), Obstacle(12.5, 3.5), Obstacle(18.0, -1.0)]
    far = Vec2(-2.0, 3.0)
    shadow = Vec2(3.0, -0.3)  # behind obstacle 1 seen from the goal: region 2/3 active
    assert mapof_law(shadow, goal, three, params).region in (2, 3)
    rng = random.Random(1)
    hundred = [Obstacle(rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(0, 1))
               for _ in range(99)] + [Obstacle(6.0, 0.0)]
    hundred_array = ObstacleArray(hundred)
    array_24 = ObstacleArray(hundred[-24:])
    rows = [
        ("3 obstacles, none in range", lambda: mapof_law(far, goal, three, params)),
        ("3 obstacles, partition active", lambda: mapof_law(shadow, goal, three, params)),
        ("100 obstacles (list), active", lambda: mapof_law(shadow, goal, hundred, params)),
        ("100 obstacles (ObstacleArray), active",
         lambda: mapof_law(shadow, goal, hundred_array, params)),
        ("24 obstacles (list), active", lambda: mapof_law(shadow, goal, hundred[-24:], params)),
        ("24 obstacles (ObstacleArray), active",
         lambda: mapof_law(shadow, goal, array_24, params)),
    ]
    print(f"python {sys.version.split()[0]}")
    for label, call in rows:
        print(f"{label:40s} {per_call_us(call, 20000):7.2f} us/evaluation")

    dynamics = SecondOrderParams(mass_kg=0.619, k_d=3.0, dt_s=0.001, t_max_s=60.0,
                                 arrival_tolerance_m=0.05)
    samples = []
    for _ in range(3):
        start = timeit.default_timer()
        (run,) = simulate([AgentSpec(Vec2(-2.0, 3.0 - 8.0 / 1.7), goal)], three, params, dynamics)
        elapsed = timeit.default_timer() - start
        samples.append(run.time_s / dynamics.dt_s / elapsed)
    print(f"{'simulator (Fig. 3 start i=1)':40s} {statistics.median(samples):9.0f} steps/s")


def _percentile(sorted_values: list[float], fraction: float) -> float:
    return sorted_values[min(len(sorted_values) - 1, int(fraction * len(sorted_values)))]


def bench_mapof_plus(scenes: int = 4000, fields: int = 20) -> None:
    """Print mapof_plus's microseconds per evaluation and the re-plan milliseconds."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PaperConditionWarning)
        params = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=3, r_d=6, temp_target_distance_m=8)
    plus = MapofPlusParams()
    rng = random.Random(10)
    plan_ms = []
    laws = []
    for _ in range(fields):
        while True:
            obstacles = [Obstacle(rng.uniform(-25, 25), rng.uniform(-25, 25)) for _ in range(30)]
            start, goal = Vec2(-35.0, rng.uniform(-10, 10)), Vec2(35.0, rng.uniform(-10, 10))
            elapsed = math.inf
            for _ in range(3):  # best of 3, as for the evaluations
                began = timeit.default_timer()
                route = plan_route(start, goal, obstacles, params, plus)
                elapsed = min(elapsed, timeit.default_timer() - began)
            if route is not None:
                break
        plan_ms.append(elapsed * 1e3)
        law = MapofPlusLaw(params, plus, "uav00")
        law.set_static_obstacles(obstacles)
        law.set_route(route)
        laws.append((law, route, goal))
    samples = []
    kinds: dict[str, int] = {}
    for index in range(scenes):
        law, route, goal = laws[index % fields]
        law.set_route(route)
        k = rng.randrange(len(route.points) - 1)
        a, b = route.points[k], route.points[k + 1]
        t = rng.random()
        position = Vec2(a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t)
        peers = []
        for j in range(12):
            bearing, distance = rng.uniform(0, math.tau), rng.uniform(3.5, 20.0)
            heading, speed = rng.uniform(0, math.tau), rng.uniform(0.0, 2.0)
            peers.append(PeerState(
                f"uav{j + 1:02d}",
                Vec2(position.x + distance * math.cos(bearing),
                     position.y + distance * math.sin(bearing)),
                Vec2(speed * math.cos(heading), speed * math.sin(heading)),
                rng.uniform(0.0, 0.2),
            ))
        velocity = Vec2(1.5 * (b.x - a.x) / max(1e-9, math.dist(a, b)),
                        1.5 * (b.y - a.y) / max(1e-9, math.dist(a, b)))
        kind = law.command(position, velocity, goal, peers).mode  # warms the route index
        kinds[kind] = kinds.get(kind, 0) + 1
        # Best of 3 per scene: the scene's own cost, not the scheduler's preemptions.
        best = math.inf
        for _ in range(3):
            began = time.perf_counter_ns()
            law.command(position, velocity, goal, peers)
            best = min(best, (time.perf_counter_ns() - began) / 1e3)
        samples.append(best)
    samples.sort()
    print(f"python {sys.version.split()[0]}, scenes by mode: {dict(sorted(kinds.items()))}")
    plan_ms.sort()
    print(f"{'mapof_plus, 12 peers + 30 obstacles':40s} {statistics.median(samples):7.1f} us "
          f"median, {_percentile(samples, 0.99):7.1f} us p99 ({scenes} scenes)")
    print(f"{'mapof_plus route re-plan, 30 discs':40s} {statistics.median(plan_ms):7.1f} ms "
          f"median, {plan_ms[-1]:7.1f} ms max ({fields} fields)")


if __name__ == "__main__":
    if "--plus-only" not in sys.argv:
        main()
    bench_mapof_plus()

"""Benchmark the MAPOF law and the simulator: microseconds per evaluation, steps per second.

Run: ``python benchmarks/bench_law.py``. The law runs at 20 Hz on a Pi Zero 2W (about 10x slower
than a desktop core); targets on a desktop core: <= 5 us with 3 obstacles while the partition is
active, <= 20 us with 100 obstacles. Finite-input checks are on in every figure.
"""

from __future__ import annotations

import random
import statistics
import sys
import timeit
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mapof_service.core.dynamics import SecondOrderParams
from mapof_service.core.geometry import Obstacle, ObstacleArray, Vec2
from mapof_service.core.law import MapofParams, PaperConditionWarning, mapof_law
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


if __name__ == "__main__":
    main()

"""Benchmark the MAPOF law and the simulator: microseconds per evaluation, steps per second.

Run: ``python benchmarks/bench_law.py``. The law runs at 20 Hz on a Pi Zero 2W (about 10x slower
than a desktop core); targets on a desktop core: <= 5 us with 3 obstacles while the partition is
active, <= 20 us with 100 obstacles. Finite-input checks are on in every figure.

``mapof_plus`` (issue 10): per evaluation with 12 peers and 30 static obstacles, excluding
re-plans, <= 100 us median and <= 1 ms p99; a route re-plan around 30 discs <= 50 ms. Scenes are
seeded: the drone somewhere on its route through a 30-obstacle field, 12 peers 3.5-20 m away at up
to 2 m/s with message ages up to 0.2 s. ``--plus-only`` prints only these figures.

``--cpu [--against REV] [--steps N]`` (issue 12 §5): ``MapofPlusLaw.command``'s thread CPU per
call (``time.thread_time_ns``) along a flight, **cold** (each call after 50 ms of sleep and a few
µs of generic Python, as in the 20 Hz service, where the tick's own code runs first) and **warm**
(the call repeated back to back), in three scenes: ``bench_loop.py``'s (no statics, two hovering
peers on the path, 0.7 m/s), configs/uav1.yaml's two statics with a hovering and a head-on
cooperative peer, and 12 moving peers in a 30-obstacle field. With ``--against REV`` the law of
git revision REV runs beside it on the same inputs, the order alternating per call (only the
first call after the sleep counts as cold), and their commands must be equal.

``--service-report FILE``: the figures benchmarks/law_cpu_hook/ wrote from a running service.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import random
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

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


def _law_at(revision: str) -> ModuleType:
    """core/law_plus.py as of git ``revision``, imported under another name."""
    repo = Path(__file__).resolve().parents[1]
    source = subprocess.run(
        ["git", "-C", str(repo), "show", f"{revision}:mapof_service/core/law_plus.py"],
        check=True, capture_output=True, text=True,
    ).stdout
    folder = Path(tempfile.mkdtemp(prefix="bench_law_"))
    path = folder / "law_plus_at_revision.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("law_plus_at_revision", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _generic_python(position: Vec2) -> object:
    """A few µs of the kinds of Python a service tick runs before the law (warms the core)."""
    points = [Vec2(position.x + i, position.y - i) for i in range(4)]
    total = 0.0
    for point in points:
        total += math.hypot(point.x, point.y)
    return json.dumps({"n": len(points), "total": round(total, 3), "id": f"{position.x:.2f}"})


def _cpu_scenes(steps: int) -> list[tuple[str, Any, list[Obstacle], Vec2, Vec2, list[Any]]]:
    """(label, params, statics, start, goal, peers as (id, x, y, vx, vy, cooperative))."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PaperConditionWarning)
        params = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=3, r_d=6, temp_target_distance_m=9.5)
    rng = random.Random(12)
    field = [Obstacle(rng.uniform(-25, 25), rng.uniform(-25, 25)) for _ in range(30)]
    crowd = []
    for j in range(12):
        bearing, distance = rng.uniform(0, math.tau), rng.uniform(6.0, 20.0)
        heading, speed = rng.uniform(0, math.tau), rng.uniform(0.0, 2.0)
        crowd.append((f"uav{j + 2:02d}", -30.0 + distance * math.cos(bearing),
                      distance * math.sin(bearing), speed * math.cos(heading),
                      speed * math.sin(heading), True))
    own = 0.5  # control.vehicle_radius_m's default, added to statics and peers as the service does
    return [
        ("bench_loop.py: no statics, 2 hovering peers", params, [], Vec2(0.0, 0.0),
         Vec2(150.0, 0.0), [("uav2", 12.0, 0.8, 0.0, 0.0, False),
                            ("uav3", 40.0, -0.8, 0.0, 0.0, False)]),
        ("uav1.yaml: 2 statics, 2 peers", params,
         [Obstacle(-8.0, -0.5, 0.5 + own), Obstacle(8.0, -1.5, 0.5 + own)], Vec2(-20.0, 0.0),
         Vec2(20.0, -1.0), [("uav2", 0.0, 6.0, 0.0, 0.0, False),
                            ("uav3", 20.0, 1.0, -0.7, 0.0, True)]),
        ("12 peers + 30 obstacles", params, field, Vec2(-30.0, 0.0), Vec2(30.0, 0.0), crowd),
    ]


def bench_cpu(steps: int, against: str | None) -> None:
    """Print thread CPU per ``command`` call, cold and warm (module docstring, ``--cpu``)."""
    from mapof_service.core import law_plus as current

    modules: dict[str, ModuleType] = {"now": current}
    if against is not None:
        modules[against] = _law_at(against)
    clock = time.thread_time_ns
    print(f"python {sys.version.split()[0]}, {steps} calls per scene and mode, thread CPU µs "
          "per call: median / p90")
    for label, params, statics, start, goal, peers in _cpu_scenes(steps):
        speed = 0.7 if "bench_loop" in label or "uav1" in label else 2.0
        for cold in (True, False):
            laws = {}
            for name, module in modules.items():
                plus = module.MapofPlusParams(max_speed_m_s=speed)
                law = module.MapofPlusLaw(params, plus, "uav1")
                law.set_static_obstacles(statics)
                if statics:
                    law.set_route(module.plan_route(start, goal, statics, params, plus))
                laws[name] = (module, law)
            samples: dict[str, list[float]] = {name: [] for name in laws}
            position, velocity = start, Vec2(0.0, 0.0)
            for step in range(steps):
                moved = [(i, Vec2(x + vx * step * 0.05, y + vy * step * 0.05), Vec2(vx, vy), c)
                         for i, x, y, vx, vy, c in peers]
                order = list(laws.items())
                if step % 2:
                    order.reverse()
                if cold:
                    time.sleep(0.05)
                    _generic_python(position)
                commands = {}
                for rank, (name, (module, law)) in enumerate(order):
                    # Radius: the peer's 0.5 m plus this drone's, as the service passes it.
                    states = [module.PeerState(i, p, v, 0.03, 1.0, c) for i, p, v, c in moved]
                    if not cold:
                        law.command(position, velocity, goal, states)
                    began = clock()
                    commands[name] = law.command(position, velocity, goal, states)
                    elapsed = (clock() - began) / 1e3
                    if rank == 0 or not cold:
                        samples[name].append(elapsed)
                first = commands["now"]
                for name, command in commands.items():
                    if tuple(command) != tuple(first):
                        raise AssertionError(f"{label}, call {step}: {name} {command} != {first}")
                velocity = first.velocity
                position = Vec2(position.x + velocity.x * 0.05, position.y + velocity.y * 0.05)
                if first.replan_needed and statics:
                    for module, law in laws.values():
                        law.set_route(module.plan_route(position, goal, law.planning_obstacles,
                                                        law.params, law.plus))
            figures = []
            for name, values in samples.items():
                values.sort()
                figures.append(f"{name} {statistics.median(values):6.1f} / "
                               f"{_percentile(values, 0.9):6.1f}")
            print(f"{label:44s} {'cold' if cold else 'warm'}: " + "   ".join(figures))


def service_report(path: Path) -> None:
    """Print what benchmarks/law_cpu_hook/ measured in a running service."""
    stats = json.loads(path.read_text())
    against = stats["against"] or "no other law"
    print(f"{stats['ticks']} ticks, commands differing from {against}'s: "
          f"{stats['differing']}; thread CPU µs per call, median / p90:")
    for key in ("now_first", "other_first", "now_second", "other_second"):
        values = sorted(v / 1e3 for v in stats[key])
        if not values:
            continue
        name = key.replace("other", against)
        print(f"  {name:24s} {statistics.median(values):7.1f} / {_percentile(values, 0.9):7.1f}"
              f"  ({len(values)} calls)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--plus-only", action="store_true", help="only the mapof_plus figures")
    parser.add_argument("--cpu", action="store_true",
                        help="only mapof_plus's thread CPU per call, cold and warm")
    parser.add_argument("--against", metavar="REV", help="with --cpu: also the law of git REV")
    parser.add_argument("--steps", type=int, default=200, help="with --cpu: calls per scene")
    parser.add_argument("--service-report", metavar="FILE", type=Path,
                        help="report benchmarks/law_cpu_hook/'s measurement of a running service")
    arguments = parser.parse_args()
    if arguments.service_report is not None:
        service_report(arguments.service_report)
    elif arguments.cpu:
        bench_cpu(arguments.steps, arguments.against)
    else:
        if not arguments.plus_only:
            main()
        bench_mapof_plus()

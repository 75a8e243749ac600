"""The benchmark's scenario families (issue 10), generated from seeds.

Fixed set-up: a circle of radius 20 m, r_m 3 m, r_d 6 m, temporary targets at 8 m, 2 m/s,
120 s, arrival within 0.3 m, dt 0.01 s. Families:

- ``swap-sym``: N = 2..16 drones equally spaced on the circle, each flying to the antipode; the
  whole picture rotated by a seeded angle (rotation 0 in the first seed). Every swap line passes
  through the centre, exactly.
- ``swap-jit``: the same with each drone's angle jittered (at most a quarter of the spacing, and
  at most 6°) and its radius by ±0.5 m; the goal is still the antipode of the start (every line
  still passes through the centre: the symmetry is broken, the geometry is not made easier).
- ``field``: one drone from the west to the east of the circle through 10-30 point obstacles in
  3-6 clusters whose security circles overlap; feasible only (``core/shortest_path.py`` finds a
  path whose clearance is r_m from every obstacle).
- ``mixed``: 4-8 drones from seeded places on the circle to roughly opposite ones through a field
  of 6-12 obstacles; each drone's route must be feasible among the static obstacles.
- ``paper``: the seed paper's Fig. 3 (three starts), Test 1 and Test 2 from configs/scenarios/,
  with their own gains and radii and the benchmark's step, arrival tolerance and time limit.
"""

from __future__ import annotations

import math
import random
import warnings
from dataclasses import dataclass
from pathlib import Path

from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import MapofParams, PaperConditionWarning
from mapof_service.core.shortest_path import Disc, shortest_path_length
from mapof_service.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]

CIRCLE_RADIUS_M = 20.0
SPEED_M_S = 2.0
T_MAX_S = 120.0
ARRIVAL_M = 0.3
DT_S = 0.01
MASS_KG = 0.619
K_D = 3.0

with warnings.catch_warnings():
    # Targets at 8 m with r_m + r_d = 9 m: the fixed set-up (the paper's Test 2 values).
    warnings.simplefilter("ignore", PaperConditionWarning)
    BENCH_PARAMS = MapofParams(k_eta=1.0, k_g=2.0, k_zeta=2.0, r_m=3.0, r_d=6.0,
                               temp_target_distance_m=8.0)


@dataclass(frozen=True, slots=True)
class Passive:
    """A non-cooperating moving obstacle flying F1 alone (the paper's Test 2 second UAV)."""

    start: Vec2
    goal: Vec2


@dataclass(frozen=True, slots=True)
class BenchScenario:
    """One benchmark scenario: who flies from where to where among which obstacles."""

    family: str
    name: str
    seed: int
    starts: tuple[Vec2, ...]
    goals: tuple[Vec2, ...]
    obstacles: tuple[Obstacle, ...]
    params: MapofParams
    max_speed_m_s: float = SPEED_M_S
    passive: tuple[Passive, ...] = ()

    @property
    def drones(self) -> int:
        """Number of drones flying the method under test."""
        return len(self.starts)

    @property
    def group(self) -> str:
        """The reporting group: swaps split by N (2-8, 9-12, 13-16), else the family."""
        if self.family.startswith("swap"):
            n = self.drones
            band = "2-8" if n <= 8 else "9-12" if n <= 12 else "13-16"
            return f"{self.family} N{band}"
        return self.family

    def discs(self) -> list[Disc]:
        """The static obstacles inflated by r_m (what a collision-free route must avoid)."""
        return [Disc(o.x_m, o.y_m, self.params.r_m + o.radius_m) for o in self.obstacles]

    def shortest_m(self) -> list[float]:
        """Each drone's shortest collision-free path among the static obstacles, metres.

        Less the arrival tolerance: a run ends ``ARRIVAL_M`` short of the goal.
        """
        discs = self.discs()
        lengths = []
        for start, goal in zip(self.starts, self.goals, strict=True):
            length = shortest_path_length(tuple(start), tuple(goal), discs)
            if length is None:
                raise ValueError(f"{self.name}: no collision-free path from {start} to {goal}")
            lengths.append(max(length - ARRIVAL_M, 1e-9))
        return lengths


def _on_circle(angle: float, radius: float = CIRCLE_RADIUS_M) -> Vec2:
    return Vec2(radius * math.cos(angle), radius * math.sin(angle))


def swap_symmetric(n: int, seed: int) -> BenchScenario:
    """N drones equally spaced on the circle swapping to the antipodes, rotated by the seed."""
    rotation = 0.0 if seed == 0 else random.Random(f"sym-{n}-{seed}").uniform(0, math.tau)
    angles = [rotation + k * math.tau / n for k in range(n)]
    starts = tuple(_on_circle(a) for a in angles)
    goals = tuple(Vec2(-s.x, -s.y) for s in starts)
    return BenchScenario("swap-sym", f"swap-sym-N{n:02d}-s{seed}", seed, starts, goals, (),
                         BENCH_PARAMS)


def swap_jittered(n: int, seed: int) -> BenchScenario:
    """N drones on the circle with jittered angles and radii, each flying to its antipode."""
    rng = random.Random(f"jit-{n}-{seed}")
    spacing = math.tau / n
    jitter = min(spacing / 4.0, math.radians(6.0))
    rotation = rng.uniform(0, math.tau)
    starts = []
    for k in range(n):
        angle = rotation + k * spacing + rng.uniform(-jitter, jitter)
        starts.append(_on_circle(angle, CIRCLE_RADIUS_M + rng.uniform(-0.5, 0.5)))
    goals = tuple(Vec2(-s.x, -s.y) for s in starts)
    return BenchScenario("swap-jit", f"swap-jit-N{n:02d}-s{seed}", seed, tuple(starts), goals, (),
                         BENCH_PARAMS)


def _clustered_field(rng: random.Random, count: int, clusters: int, half_width_m: float,
                     half_height_m: float) -> list[Obstacle]:
    centres = [Vec2(rng.uniform(-half_width_m, half_width_m),
                    rng.uniform(-half_height_m, half_height_m)) for _ in range(clusters)]
    obstacles = []
    for k in range(count):
        cx, cy = centres[k % clusters]
        # Within 1.2 r_m of the cluster centre: neighbours' security circles overlap.
        distance = rng.uniform(0.0, 1.2 * BENCH_PARAMS.r_m)
        angle = rng.uniform(0, math.tau)
        obstacles.append(Obstacle(cx + distance * math.cos(angle), cy + distance * math.sin(angle)))
    return obstacles


def _feasible(starts: tuple[Vec2, ...], goals: tuple[Vec2, ...], obstacles: list[Obstacle]) -> bool:
    discs = [Disc(o.x_m, o.y_m, BENCH_PARAMS.r_m) for o in obstacles]
    return all(shortest_path_length(tuple(s), tuple(g), discs) is not None
               for s, g in zip(starts, goals, strict=True))


def _overlapping(obstacles: list[Obstacle]) -> bool:
    reach = 2.0 * BENCH_PARAMS.r_m
    return any(math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) < reach
               for i, a in enumerate(obstacles) for b in obstacles[i + 1:])


def static_field(seed: int) -> BenchScenario:
    """One drone across the circle through 10-30 clustered point obstacles (feasible only)."""
    rng = random.Random(f"field-{seed}")
    while True:
        count = rng.randint(10, 30)
        obstacles = _clustered_field(rng, count, rng.randint(3, 6), 12.0, 9.0)
        start = Vec2(-CIRCLE_RADIUS_M, rng.uniform(-4.0, 4.0))
        goal = Vec2(CIRCLE_RADIUS_M, rng.uniform(-4.0, 4.0))
        if _overlapping(obstacles) and _feasible((start,), (goal,), obstacles):
            return BenchScenario("field", f"field-s{seed}", seed, (start,), (goal,),
                                 tuple(obstacles), BENCH_PARAMS)


def mixed(seed: int) -> BenchScenario:
    """4-8 drones crossing a field of 6-12 obstacles to roughly opposite places on the circle."""
    rng = random.Random(f"mixed-{seed}")
    while True:
        n = rng.randint(4, 8)
        obstacles = _clustered_field(rng, rng.randint(6, 12), rng.randint(2, 4), 9.0, 9.0)
        angles = sorted(rng.uniform(0, math.tau) for _ in range(n))
        gaps = [(angles[(k + 1) % n] - angles[k]) % math.tau for k in range(n)]
        if min(gaps) * CIRCLE_RADIUS_M < 2.0 * BENCH_PARAMS.r_m:
            continue
        starts = tuple(_on_circle(a) for a in angles)
        goals = tuple(_on_circle(a + math.pi + rng.uniform(-0.5, 0.5)) for a in angles)
        goal_gap = min(math.hypot(a.x - b.x, a.y - b.y)
                       for i, a in enumerate(goals) for b in goals[i + 1:])
        if goal_gap < 2.0 * BENCH_PARAMS.r_m:
            continue
        if _feasible(starts, goals, obstacles):
            return BenchScenario("mixed", f"mixed-N{n}-s{seed}", seed, starts, goals,
                                 tuple(obstacles), BENCH_PARAMS)


def paper_scenarios() -> list[BenchScenario]:
    """The paper's Fig. 3 (three starts), Test 1 and Test 2, from configs/scenarios/."""
    out = []
    for stem in ("paper_fig3", "paper_test1", "paper_test2"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PaperConditionWarning)
            scenario = load_scenario(REPO / "configs" / "scenarios" / f"{stem}.yaml")
        speed = scenario.dynamics.max_speed_m_s or SPEED_M_S
        passive = tuple(Passive(Vec2(*m.start), Vec2(*m.goal)) for m in scenario.moving_obstacles)
        for k, start in enumerate(scenario.starts):
            suffix = f"-i{k}" if len(scenario.starts) > 1 else ""
            out.append(BenchScenario("paper", f"{stem}{suffix}", k, (Vec2(*start),),
                                     (scenario.goal_point(),),
                                     tuple(scenario.static_obstacles()), scenario.law,
                                     min(speed, SPEED_M_S), passive))
    return out


def _band(n: int) -> int:
    return 0 if n <= 8 else 1 if n <= 12 else 2


@dataclass(frozen=True, slots=True)
class Sizes:
    """How many seeds of each family a run uses (swaps: per N, by band N 2-8 / 9-12 / 13-16)."""

    swap_sym_seeds: tuple[int, int, int]
    swap_jit_seeds: tuple[int, int, int]
    fields: int
    mixed: int
    swap_sizes: tuple[int, ...] = tuple(range(2, 17))


FULL = Sizes(swap_sym_seeds=(4, 2, 1), swap_jit_seeds=(10, 5, 2), fields=110, mixed=50)
"""303 scenarios: 138 swaps (N 2-8: 98, N 9-12: 28, N 13-16: 12), 110 fields, 50 mixed, 5 paper."""
QUICK = Sizes(swap_sym_seeds=(1, 1, 1), swap_jit_seeds=(1, 1, 1), fields=8, mixed=6,
              swap_sizes=(2, 3, 4, 6, 8, 10, 12, 16))
"""35 scenarios, the first seeds of the full run's."""
TINY = Sizes(swap_sym_seeds=(1, 1, 1), swap_jit_seeds=(1, 1, 1), fields=1, mixed=1,
             swap_sizes=(2,))


def build(sizes: Sizes, families: set[str] | None = None) -> list[BenchScenario]:
    """Every scenario of the selected families at the given sizes, in a fixed order."""
    def wanted(family: str) -> bool:
        return families is None or family in families

    out: list[BenchScenario] = []
    for n in sizes.swap_sizes:
        if wanted("swap-sym"):
            out += [swap_symmetric(n, s) for s in range(sizes.swap_sym_seeds[_band(n)])]
        if wanted("swap-jit"):
            out += [swap_jittered(n, s) for s in range(sizes.swap_jit_seeds[_band(n)])]
    if wanted("field"):
        out += [static_field(s) for s in range(sizes.fields)]
    if wanted("mixed"):
        out += [mixed(s) for s in range(sizes.mixed)]
    if wanted("paper"):
        out += paper_scenarios()
    return out

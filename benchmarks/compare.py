"""Head-to-head benchmark of fleet avoidance methods (issue 10): MAPOF, mapof_plus, APF, ORCA, CBF.

Run from the repository root (the ``bench`` extra brings ORCA and the CBF's solver)::

    pip install -e '.[bench,plot]'
    nice -n 10 python benchmarks/compare.py --quick            # seeded subset, a few minutes
    nice -n 10 python benchmarks/compare.py --docs             # the full run, docs/comparison.md

Every method flies every scenario of the families in benchmarks/scenarios.py under one vehicle
model (``--dynamics copter`` by default, core/copter.py; ``paper`` is eqs. 9-10; ``kinematic``
ORCA's own first-order model). Methods:

- ``mapof``: the paper's law on every drone (the others are its obstacles);
- ``mapof_plus`` and ``mapof_plus-no-<feature>`` with each switch of ``MapofPlusParams`` off;
- ``apf``: the classic additive potential field with the same gains;
- ``orca``: ORCA with RVO2's Circle values (horizons 10 s); ``orca-h2``/``orca-h5`` the same at
  2 s / 5 s, and ``orca-tuned`` (derived) the best of the three horizons per family;
- ``orca-route``: ORCA whose preferred velocity points along mapof_plus's planned route;
- ``cbf``: a CBF-QP safety filter on go-to-goal (osqp).

Metrics per method and family: success (every drone arrives within the time limit), runs whose
smallest separation (drone-drone centre distance, or drone to a static obstacle's edge) falls below
r_m, 0.95 r_m and 1 m, median/p95 of summed path ÷ summed shortest path (successful runs), median
time until all arrived, mode switches per metre flown, and method time per drone evaluation.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import asdict
from pathlib import Path

if str(Path(__file__).resolve().parents[1]) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import scenarios as sc
from benchmarks.fleet_runner import (
    CONTROL_PERIOD_S,
    MapofPlusMethod,
    MethodFactory,
    PaperLawMethod,
    RunResult,
    run,
)

REPO = Path(__file__).resolve().parents[1]
BELOW_TOLERANCE_M = 1e-3
"""A separation counts as below a threshold when it is more than this below it (ORCA computes in
single precision and keeps exactly r_m)."""

TRACK_SCENARIOS = (
    "swap-sym-N04-s0", "swap-jit-N08-s0", "swap-sym-N12-s0", "swap-jit-N16-s0", "field-s0",
    "paper_fig3-i1",
)
"""Scenarios whose tracks are drawn (and the first mixed one)."""
ORCA_HORIZONS = {"orca-h2": 2.0, "orca-h5": 5.0, "orca": 10.0}


def bench_extra_available() -> bool:
    """Whether the ``bench`` extra (pyrvo, osqp) is installed."""
    try:
        import osqp  # noqa: F401
        import pyrvo  # noqa: F401
    except ImportError:
        return False
    return True


def mapof_plus_available() -> bool:
    """Whether core/law_plus.py (mapof_plus) is present."""
    try:
        import mapof_service.core.law_plus  # noqa: F401
    except ImportError:
        return False
    return True


def ablation_features() -> list[str]:
    """The feature switches of ``MapofPlusParams`` (its boolean fields)."""
    from mapof_service.core.law_plus import MapofPlusParams

    return [name for name, info in MapofPlusParams.model_fields.items() if info.annotation is bool]


def all_methods() -> list[str]:
    """Every method this installation can run, in report order."""
    names = ["mapof"]
    if mapof_plus_available():
        names += ["mapof_plus"] + [f"mapof_plus-no-{f}" for f in ablation_features()]
    names.append("apf")
    if bench_extra_available():
        names += ["orca", "orca-h2", "orca-h5"]
        if mapof_plus_available():
            names.append("orca-route")
        names.append("cbf")
    return names


def _route_of(scenario: sc.BenchScenario, index: int) -> list[sc.Vec2]:
    from mapof_service.core.law_plus import MapofPlusParams, plan_route

    plus = MapofPlusParams(max_speed_m_s=scenario.max_speed_m_s)
    route = plan_route(scenario.starts[index], scenario.goals[index], scenario.obstacles,
                       scenario.params, plus)
    if route is None:
        return [scenario.goals[index]]
    return list(route.points[1:])


def factory(name: str) -> MethodFactory:
    """The method factory for a method name (see the module docstring)."""
    if name in ("mapof", "apf"):
        return lambda scenario, dynamics: PaperLawMethod(scenario, dynamics, name)
    if name == "mapof_plus":
        return MapofPlusMethod
    if name.startswith("mapof_plus-no-"):
        feature = name.removeprefix("mapof_plus-no-")
        return lambda scenario, dynamics: MapofPlusMethod(scenario, dynamics, (feature,))
    from benchmarks import baselines

    if name in ORCA_HORIZONS:
        horizon = ORCA_HORIZONS[name]
        return lambda scenario, dynamics: baselines.OrcaMethod(scenario, dynamics, horizon)
    if name == "orca-route":
        return lambda scenario, dynamics: baselines.OrcaMethod(scenario, dynamics,
                                                               route=_route_of)
    if name == "cbf":
        return baselines.CbfMethod
    raise ValueError(f"unknown method {name!r}; known: {', '.join(all_methods())}")


Task = tuple[sc.BenchScenario, str, str, bool]


def _run_task(task: Task) -> RunResult:
    scenario, method, dynamics, record = task
    try:
        return run(scenario, method, factory(method), dynamics, record_tracks=record)
    except Exception as error:  # a method that crashes fails the run; the report names it
        return RunResult(scenario.name, scenario.group, scenario.family, method, dynamics,
                         scenario.drones, False, 0, None, math.nan, math.nan,
                         scenario.params.r_m, 0.0, 1.0, 0, 0, 0.0, 0.0,
                         error=f"{type(error).__name__}: {error}")


def _nice_worker() -> None:
    if os.nice(0) < 10:
        os.nice(10 - os.nice(0))


def run_all(tasks: Sequence[Task], workers: int, progress: bool = True) -> list[RunResult]:
    """Run the tasks on ``workers`` processes (niced), biggest fleets first."""
    ordered = sorted(tasks, key=lambda t: -t[0].drones * (3 if t[1] == "cbf" else 1))
    results: list[RunResult] = []
    started = time.perf_counter()
    if workers <= 1:
        iterator: Iterable[RunResult] = map(_run_task, ordered)
        pool = None
    else:
        pool = multiprocessing.get_context("fork").Pool(workers, initializer=_nice_worker)
        iterator = pool.imap_unordered(_run_task, ordered, chunksize=1)
    try:
        for k, result in enumerate(iterator, 1):
            results.append(result)
            if progress and (k % 50 == 0 or k == len(ordered)):
                print(f"  {k}/{len(ordered)} runs, {time.perf_counter() - started:.0f} s",
                      file=sys.stderr, flush=True)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    return results


# --------------------------------------------------------------------------- aggregation


def _below(result: RunResult, threshold: float) -> bool:
    return result.min_clearance_m < threshold - BELOW_TOLERANCE_M


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    position = (len(ordered) - 1) * q
    low = math.floor(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


def summarise(results: Sequence[RunResult]) -> dict[str, float]:
    """The figures of one (method, group) cell."""
    ok = [r for r in results if r.success]
    ratios = [r.path_ratio for r in ok]
    path = sum(r.path_m for r in results)
    evaluations = sum(r.evaluations for r in results)
    return {
        "runs": len(results),
        "success": len(ok),
        "below_r_m": sum(_below(r, r.r_m) for r in results),
        "below_95": sum(_below(r, 0.95 * r.r_m) for r in results),
        "below_1m": sum(_below(r, 1.0) for r in results),
        "min_clearance_m": min((r.min_clearance_m for r in results), default=math.nan),
        "ratio_median": statistics.median(ratios) if ratios else math.nan,
        "ratio_p95": _percentile(ratios, 0.95),
        "time_median_s": statistics.median([r.time_all_s for r in ok if r.time_all_s])
        if ok else math.nan,
        "switches_per_m": sum(r.switches for r in results) / path if path > 0 else math.nan,
        "us_per_eval": sum(r.eval_time_s for r in results) / evaluations * 1e6
        if evaluations else math.nan,
        "errors": sum(r.error is not None for r in results),
    }


def _better(a: dict[str, float], b: dict[str, float]) -> bool:
    return (a["success"], -a["below_95"], -a["below_r_m"]) > \
        (b["success"], -b["below_95"], -b["below_r_m"])


def table(results: Sequence[RunResult]) -> tuple[list[str], list[str], dict]:
    """Cells keyed (method, group), plus orca-tuned (the best ORCA horizon per group)."""
    cells: dict[tuple[str, str], list[RunResult]] = defaultdict(list)
    for r in results:
        cells[(r.method, r.group)].append(r)
    for r in results:
        cells[(r.method, "all")].append(r)
        if r.family.startswith("swap"):
            cells[(r.method, "swap*")].append(r)  # every swap, for the path-ratio target
        if r.family == "field":
            cells[(r.method, "field*")].append(r)
    methods = [m for m in all_methods() if any(k[0] == m for k in cells)]
    methods += sorted({m for m, _ in cells} - set(methods))
    groups = [*sorted({g for _, g in cells if g != "all" and not g.endswith("*")},
                      key=_group_order), "all"]
    summary = {key: summarise(value) for key, value in cells.items()}
    orca = [m for m in ORCA_HORIZONS if any(k[0] == m for k in summary)]
    if orca:
        for group in groups:
            if group == "all":
                continue
            best = max(orca, key=lambda m: (summary[(m, group)]["success"],
                                            -summary[(m, group)]["below_95"],
                                            -summary[(m, group)]["below_r_m"],
                                            m == "orca"))
            summary[("orca-tuned", group)] = dict(summary[(best, group)],
                                                  horizon_s=ORCA_HORIZONS[best])
        tuned_runs = [r for g in groups if g != "all"
                      for r in cells[(_orca_name(summary[("orca-tuned", g)]["horizon_s"]), g)]]
        summary[("orca-tuned", "all")] = summarise(tuned_runs)
        methods.insert(max(methods.index(m) for m in orca) + 1, "orca-tuned")
    return methods, groups, summary


def _orca_name(horizon: float) -> str:
    return next(name for name, h in ORCA_HORIZONS.items() if h == horizon)


def _group_order(group: str) -> tuple[int, str]:
    order = ["swap-sym N2-8", "swap-jit N2-8", "swap-sym N9-12", "swap-jit N9-12",
             "swap-sym N13-16", "swap-jit N13-16", "field", "mixed", "paper"]
    return (order.index(group) if group in order else len(order), group)


def _fmt(value: float, digits: int = 2) -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else \
        f"{value:.{digits}f}"


def markdown_tables(methods: list[str], groups: list[str], summary: dict) -> str:
    """One markdown table per group: a row per method."""
    out = []
    for group in groups:
        out.append(f"\n#### {group}\n")
        out.append("| method | success | < r_m | < 0.95 r_m | < 1 m | min sep m | path ratio "
                   "median / p95 | time s (median) | switches/m | µs/eval |")
        out.append("|---|---|---|---|---|---|---|---|---|---|")
        for method in methods:
            cell = summary.get((method, group))
            if cell is None:
                continue
            name = method
            if "horizon_s" in cell:
                name = f"{method} ({cell['horizon_s']:g} s)"
            runs = int(cell["runs"])
            errors = f" ({int(cell['errors'])} errors)" if cell["errors"] else ""
            out.append(
                f"| {name} | {int(cell['success'])}/{runs}{errors} | {int(cell['below_r_m'])} "
                f"| {int(cell['below_95'])} | {int(cell['below_1m'])} "
                f"| {_fmt(cell['min_clearance_m'])} "
                f"| {_fmt(cell['ratio_median'], 3)} / {_fmt(cell['ratio_p95'], 3)} "
                f"| {_fmt(cell['time_median_s'], 1)} | {_fmt(cell['switches_per_m'], 3)} "
                f"| {_fmt(cell['us_per_eval'], 0)} |")
    return "\n".join(out) + "\n"


def swap_success_table(results: Sequence[RunResult], methods: list[str]) -> str:
    """Success per swap size N (symmetric + jittered together), a column per N."""
    by: dict[tuple[str, int], list[bool]] = defaultdict(list)
    sizes = sorted({r.drones for r in results if r.family.startswith("swap")})
    for r in results:
        if r.family.startswith("swap"):
            by[(r.method, r.drones)].append(r.success)
    if not sizes:
        return ""
    lines = ["| method | " + " | ".join(f"N={n}" for n in sizes) + " |",
             "|---|" + "---|" * len(sizes)]
    for method in methods:
        if not any((method, n) in by for n in sizes):
            continue
        row = [f"{sum(by[(method, n)])}/{len(by[(method, n)])}" for n in sizes]
        lines.append(f"| {method} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- targets


def paper_targets(results: Sequence[RunResult]) -> list[tuple[str, bool, str]]:
    """Fig. 3 and Test 1 under mapof_plus: arrive, clearance ≥ r_m, path within 3 % of shortest."""
    out = []
    for r in sorted(results, key=lambda r: r.scenario):
        if r.method != "mapof_plus" or not r.scenario.startswith(("paper_fig3", "paper_test1")):
            continue
        met = r.success and r.min_clearance_m >= r.r_m - BELOW_TOLERANCE_M and \
            r.path_ratio <= 1.03
        out.append((f"{r.scenario}: arrives, clearance ≥ r_m ({r.r_m:g} m), path ≤ 1.03 × "
                    "shortest", met, f"{'arrived' if r.success else 'did not arrive'}, "
                    f"clearance {r.min_clearance_m:.2f} m, ratio {r.path_ratio:.3f}"))
    return out


def targets(summary: dict, groups: list[str], methods: list[str]) -> list[tuple[str, bool, str]]:
    """Issue 10's benchmark targets for mapof_plus: (target, met, figures)."""
    out: list[tuple[str, bool, str]] = []

    def cell(group: str, method: str = "mapof_plus") -> dict[str, float] | None:
        return summary.get((method, group))

    def rate(group: str) -> tuple[float, str]:
        c = cell(group)
        if c is None or not c["runs"]:
            return math.nan, "not run"
        return c["success"] / c["runs"], f"{int(c['success'])}/{int(c['runs'])}"

    for group, need in (("swap-sym N2-8", 1.0), ("swap-jit N2-8", 1.0), ("field", 1.0),
                        ("swap-sym N9-12", 0.95), ("swap-jit N9-12", 0.95), ("mixed", 0.95)):
        value, text = rate(group)
        out.append((f"success {group} ≥ {need:.0%}", value >= need, text))
    total = cell("all")
    if total:
        runs = total["runs"]
        out.append(("zero runs below 0.95 r_m", total["below_95"] == 0,
                    f"{int(total['below_95'])} of {int(runs)}"))
        out.append(("zero runs below 1 m", total["below_1m"] == 0,
                    f"{int(total['below_1m'])} of {int(runs)}"))
        out.append(("≤ 1 % of runs below r_m", total["below_r_m"] <= 0.01 * runs,
                    f"{int(total['below_r_m'])} of {int(runs)}"))
    for family, limit in (("swap", 1.15), ("field", 1.10)):
        key = ("mapof_plus", f"{family}*")
        if key not in summary:
            continue
        median = summary[key]["ratio_median"]
        bands = ", ".join(f"{g} {_fmt(summary[('mapof_plus', g)]['ratio_median'], 3)}"
                          for g in groups if g.startswith(family) and g != family
                          and ("mapof_plus", g) in summary)
        out.append((f"median path ratio ≤ {limit} on {family}s", median <= limit,
                    f"median {_fmt(median, 3)} over {int(summary[key]['success'])} successful "
                    f"runs" + (f" (by group: {bands})" if bands else "")))
    baselines = [m for m in methods if not m.startswith("mapof_plus") and m != "mapof_plus"]
    for group in groups:
        if group == "all":
            continue
        mine = cell(group)
        if mine is None:
            continue
        beaten = []
        compared = 0
        for base in baselines:
            other = cell(group, base)
            if other is None:
                continue
            compared += 1
            if mine["success"] < other["success"]:
                beaten.append(f"{base} success {int(other['success'])} > {int(mine['success'])}")
            for key in ("below_r_m", "below_95", "below_1m"):
                if mine[key] > other[key]:
                    beaten.append(f"{base} {key} {int(other[key])} < {int(mine[key])}")
        if compared:
            out.append((f"{group}: ≥ every baseline's success, ≤ its violations", not beaten,
                        "; ".join(beaten) if beaten else f"holds against {compared} baselines"))
    return out


# --------------------------------------------------------------------------- figures


def plot_tracks(results: Sequence[RunResult], scenario_by_name: dict[str, sc.BenchScenario],
                methods: list[str], directory: Path, dynamics: str) -> list[Path]:
    """One PNG per track scenario: every method's tracks side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    tracked = defaultdict(dict)
    for r in results:
        if r.tracks is not None:
            tracked[r.scenario][r.method] = r
    for name, by_method in sorted(tracked.items()):
        scenario = scenario_by_name[name]
        shown = [m for m in methods if m in by_method]
        columns = min(5, len(shown))
        rows = math.ceil(len(shown) / columns)
        figure, axes = plt.subplots(rows, columns, figsize=(2.3 * columns, 2.4 * rows),
                                    squeeze=False)
        for ax in axes.flat:
            ax.set_axis_off()
        for ax, method in zip(axes.flat, shown, strict=False):
            r = by_method[method]
            ax.set_axis_on()
            for o in scenario.obstacles:
                ax.add_patch(plt.Circle((o.x_m, o.y_m), scenario.params.r_m + o.radius_m,
                                        color="0.85", zorder=0))
                ax.plot(o.x_m, o.y_m, "k.", ms=2)
            for k, track in enumerate(r.tracks or []):
                xs, ys = zip(*track, strict=True)
                ax.plot(xs, ys, lw=0.8, color="0.5" if k >= scenario.drones else None)
                ax.plot(xs[-1], ys[-1], "k.", ms=2)
            verdict = "ok" if r.success else f"{r.arrived}/{r.drones}"
            ax.set_title(f"{method}\n{verdict}, min {r.min_clearance_m:.2f} m", fontsize=7)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=5)
        figure.suptitle(f"{name} ({dynamics})", fontsize=8)
        figure.tight_layout()
        path = directory / f"comparison_{name.rsplit('-s', 1)[0].replace('_', '-')}.png"
        figure.savefig(path, dpi=72)
        plt.close(figure)
        written.append(path)
    return written


def plot_success(methods: list[str], groups: list[str], summary: dict, path: Path) -> Path:
    """A grouped bar chart: success rate per family, a bar per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown_groups = [g for g in groups if g != "all"]
    shown = [m for m in methods if any((m, g) in summary for g in shown_groups)]
    width = 0.8 / max(1, len(shown))
    figure, ax = plt.subplots(figsize=(10, 3.6))
    cmap = plt.get_cmap("tab20")
    for k, method in enumerate(shown):
        rates = [summary[(method, g)]["success"] / summary[(method, g)]["runs"] * 100
                 if (method, g) in summary else 0.0 for g in shown_groups]
        ax.bar([x + k * width for x in range(len(shown_groups))], rates, width,
               label=method, color=cmap(k % 20))
    ax.set_xticks([x + 0.4 - width / 2 for x in range(len(shown_groups))], shown_groups,
                  fontsize=7)
    ax.set_ylabel("success %", fontsize=8)
    ax.set_ylim(0, 105)
    ax.legend(fontsize=6, ncol=2, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.tick_params(labelsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=72)
    plt.close(figure)
    return path


# --------------------------------------------------------------------------- reports


def _commit() -> str:
    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True, timeout=10).stdout
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               check=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.strip() + ("+local changes" if dirty.strip() else "")


def failures_report(results: Sequence[RunResult], method: str = "mapof_plus") -> str:
    """Which runs of ``method`` fail or come too close, per group, with what to rerun them."""
    lines = []
    by_group: dict[str, list[RunResult]] = defaultdict(list)
    for r in results:
        if r.method == method and (not r.success or _below(r, r.r_m) or r.error):
            by_group[r.group].append(r)
    for group in sorted(by_group, key=_group_order):
        lines.append(f"\n### {group}\n")
        lines.append("| scenario | dynamics | arrived | min separation m | min obstacle m | "
                     "error |")
        lines.append("|---|---|---|---|---|---|")
        for r in sorted(by_group[group], key=lambda r: r.scenario):
            lines.append(f"| {r.scenario} | {r.dynamics} | {r.arrived}/{r.drones} "
                         f"| {_fmt(r.min_separation_m)} | {_fmt(r.min_obstacle_m)} "
                         f"| {r.error or ''} |")
    return "\n".join(lines) + "\n" if lines else "\nNone: every run arrived with ≥ r_m.\n"


def write_results(path: Path, results: Sequence[RunResult], meta: dict) -> None:
    """Every run's figures (without tracks) as JSON."""
    rows = []
    for r in results:
        row = asdict(r)
        row.pop("tracks")
        rows.append(row)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"meta": meta, "runs": rows}, indent=0, allow_nan=True))


def read_results(path: Path) -> tuple[dict, list[RunResult]]:
    """Read back ``write_results``'s file."""
    data = json.loads(path.read_text())
    return data["meta"], [RunResult(**row) for row in data["runs"]]


def report(results: Sequence[RunResult], meta: dict) -> str:
    """The generated part of docs/comparison.md (or the terminal report)."""
    methods, groups, summary = table(results)
    lines = [
        f"Generated by `benchmarks/compare.py {meta['args']}` at commit `{meta['commit']}`, "
        f"`--dynamics {meta['dynamics']}`: {meta['scenarios']} scenarios × "
        f"{len(meta['methods'])} methods = {meta['runs']} runs (the mapof_plus-no-* ablations "
        f"on the quick subset only) in {meta['wall_s']:.0f} s wall on {meta['workers']} "
        f"worker(s), methods evaluated every {meta.get('control_period_s', 0.01):g} s.",
        "",
        "### Targets (mapof_plus)",
        "",
        "| target | met | figures |",
        "|---|---|---|",
    ]
    if ("mapof_plus", "all") in summary:
        for name, met, figures in targets(summary, groups, methods) + paper_targets(results):
            lines.append(f"| {name} | {'yes' if met else '**no**'} | {figures} |")
    else:
        lines.append("| (mapof_plus not run) | – | – |")
    lines += ["", "### Per family", markdown_tables(methods, groups, summary),
              "### Swaps: success per N (symmetric and jittered together)", "",
              swap_success_table(results, methods)]
    return "\n".join(lines)


BEGIN = "<!-- BEGIN GENERATED: benchmarks/compare.py -->"
END = "<!-- END GENERATED -->"


def update_doc(doc: Path, generated: str) -> None:
    """Replace the generated block of docs/comparison.md (the prose around it stays)."""
    text = doc.read_text() if doc.exists() else f"# Comparison\n\n{BEGIN}\n{END}\n"
    if BEGIN not in text or END not in text:
        text += f"\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    doc.write_text(f"{head}{BEGIN}\n{generated}\n{END}{tail}")


# --------------------------------------------------------------------------- CLI


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; print the tables and the wall time."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="seeded subset (≤ 10 min on 2 cores)")
    size.add_argument("--tiny", action="store_true", help="one scenario per family (a smoke test)")
    parser.add_argument("--dynamics", choices=("copter", "paper", "kinematic"), default="copter")
    parser.add_argument("--methods", help="comma-separated (default: every available method)")
    parser.add_argument("--families", help="comma-separated: swap-sym,swap-jit,field,mixed,paper")
    parser.add_argument("--workers", type=int, default=2, help="processes (≤ 2 here)")
    parser.add_argument("--out", type=Path, help="results JSON (default benchmarks/results/...)")
    parser.add_argument("--docs", action="store_true",
                        help="write docs/comparison.md's tables and docs/img/comparison_*.png")
    parser.add_argument("--failures", type=Path,
                        help="write mapof_plus's failing/too-close runs to this markdown file")
    parser.add_argument("--report", type=Path, help="no run: report a saved results JSON")
    args = parser.parse_args(argv)
    families = set(args.families.split(",")) if args.families else None
    sizes = sc.TINY if args.tiny else sc.QUICK if args.quick else sc.FULL
    scenarios = sc.build(sizes, families)
    by_name = {s.name: s for s in scenarios}
    if args.report:
        meta, results = read_results(args.report)
    else:
        methods = args.methods.split(",") if args.methods else all_methods()
        for name in methods:
            factory(name)  # unknown names fail here, before any run
        track_names = {s.name for s in scenarios if s.name in TRACK_SCENARIOS
                       or (s.family == "mixed" and s.seed == 0)}
        # The ablations fly the quick subset only (the full run's first seeds): they explain
        # mapof_plus; the full set would double the run.
        ablation_set = {s.name for s in sc.build(sc.QUICK, families)}
        tasks = [(s, m, args.dynamics, s.name in track_names and args.docs)
                 for s in scenarios for m in methods
                 if not m.startswith("mapof_plus-no-") or s.name in ablation_set]
        print(f"{len(scenarios)} scenarios × {len(methods)} methods = {len(tasks)} runs, "
              f"dynamics {args.dynamics}, {args.workers} worker(s)", file=sys.stderr)
        started = time.perf_counter()
        results = run_all(tasks, max(1, min(args.workers, 2)))
        wall = time.perf_counter() - started
        flag = "--quick" if args.quick else "--tiny" if args.tiny else "(full)"
        meta = {"args": " ".join([flag, f"--dynamics {args.dynamics}"]),
                "commit": _commit(), "dynamics": args.dynamics, "scenarios": len(scenarios),
                "methods": methods, "runs": len(tasks), "wall_s": wall,
                "control_period_s": CONTROL_PERIOD_S[args.dynamics],
                "workers": min(args.workers, 2),
                "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime())}
        mode = "quick" if args.quick else "tiny" if args.tiny else "full"
        out = args.out or REPO / "benchmarks" / "results" / f"compare-{mode}-{args.dynamics}.json"
        write_results(out, results, meta)
        print(f"results: {out}", file=sys.stderr)
    generated = report(results, meta)
    print(generated)
    if args.failures:
        args.failures.write_text(
            f"# mapof_plus: failing or too-close runs\n\nFrom `benchmarks/compare.py "
            f"{meta['args']}` at `{meta['commit']}` ({meta.get('date_utc', '')} UTC). Rerun one: "
            "`python benchmarks/compare.py --methods mapof_plus --families <family>` or "
            "`benchmarks.scenarios.swap_jittered(N, seed)` etc. (the name carries N and the "
            "seed).\n" + failures_report(results))
    if args.docs:
        methods, groups, summary = table(results)
        images = REPO / "docs" / "img"
        images.mkdir(parents=True, exist_ok=True)
        tracks = plot_tracks(results, by_name, methods, images, meta["dynamics"])
        chart = plot_success(methods, groups, summary, images / "comparison_success.png")
        pictures = "\n".join(f"![{p.stem}](img/{p.name})" for p in [chart, *tracks])
        update_doc(REPO / "docs" / "comparison.md", generated + "\n### Figures\n\n" + pictures)
    print(f"wall time {meta['wall_s']:.1f} s ({meta['runs']} runs, {meta['workers']} workers)")
    return 0


if __name__ == "__main__":
    _nice_worker()  # others share the machine
    raise SystemExit(main())

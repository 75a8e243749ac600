"""The fleet benchmark harness (benchmarks/compare.py) runs every family end to end."""

from __future__ import annotations

import importlib.util
import json
import math

import pytest

from benchmarks import compare
from benchmarks import scenarios as sc
from benchmarks.fleet_runner import RunResult, run

ONE_PER_FAMILY = [s for s in sc.build(sc.TINY) if s.family != "paper" or s.seed == 1]
"""swap-sym N2, swap-jit N2, field s0, mixed s0 and the paper's Fig. 3 start i = 1."""


def _by_name(results: list[RunResult]) -> dict[str, RunResult]:
    return {r.scenario: r for r in results}


def _check_figures(result: RunResult) -> None:
    assert result.error is None
    assert result.evaluations > 0
    assert result.path_m > 0.0
    assert math.isfinite(result.min_clearance_m)
    assert result.shortest_m > 0.0


def test_the_families_are_seeded_feasible_and_big_enough() -> None:
    """Scenarios are the same every time, every route is feasible, the full run has ≥ 300."""
    quick = sc.build(sc.QUICK)
    assert [s.starts for s in quick] == [s.starts for s in sc.build(sc.QUICK)]
    assert {s.family for s in quick} == {"swap-sym", "swap-jit", "field", "mixed", "paper"}
    for scenario in quick:
        assert all(length > 0.0 for length in scenario.shortest_m())
    full = sc.build(sc.FULL)
    assert len(full) >= 300
    assert {s.drones for s in full if s.family == "swap-sym"} == set(range(2, 17))
    fields = [s for s in full if s.family == "field"]
    assert all(10 <= len(s.obstacles) <= 30 for s in fields)


def test_every_family_runs_end_to_end_with_mapof_on_the_copter_model() -> None:
    """The paper's law flies one scenario per family; the symmetric head-on pair deadlocks."""
    results = [run(s, "mapof", compare.factory("mapof"), "copter") for s in ONE_PER_FAMILY]
    for result in results:
        _check_figures(result)
    by_name = _by_name(results)
    assert not by_name["swap-sym-N02-s0"].success  # the head-on deadlock
    assert by_name["paper_fig3-i1"].success
    assert by_name["paper_fig3-i1"].min_obstacle_m >= 2.0 - 0.05


def test_mapof_plus_and_its_ablations_run_on_every_family() -> None:
    """mapof_plus (and each feature off) flies every family without an error."""
    if importlib.util.find_spec("mapof_service.core.law_plus") is None:
        pytest.skip("core/law_plus.py (mapof_plus) is not on this branch")
    names = ["mapof_plus"] + [f"mapof_plus-no-{f}" for f in compare.ablation_features()]
    assert len(names) > 1
    for scenario in ONE_PER_FAMILY:
        for name in names[:1] if scenario.family != "mixed" else names:
            _check_figures(run(scenario, name, compare.factory(name), "copter"))


def test_orca_keeps_r_m_and_swaps_a_head_on_pair() -> None:
    """ORCA (pyrvo, Circle values) swaps the head-on pair and keeps r_m (its model) or ~r_m."""
    pytest.importorskip("pyrvo")
    # Exact on its own first-order model; on the lagging copter a few millimetres short.
    for dynamics, tolerance in (("kinematic", 1e-3), ("copter", 0.05)):
        result = run(ONE_PER_FAMILY[0], "orca", compare.factory("orca"), dynamics)
        _check_figures(result)
        assert result.success
        assert result.min_separation_m >= 3.0 - tolerance
    field = run(ONE_PER_FAMILY[2], "orca-h2", compare.factory("orca-h2"), "paper")
    _check_figures(field)
    assert field.min_obstacle_m >= 3.0 - 0.1


def test_cbf_filter_runs_when_osqp_is_installed() -> None:
    """The CBF-QP baseline swaps the jittered pair without coming below r_m."""
    pytest.importorskip("osqp")
    result = run(ONE_PER_FAMILY[1], "cbf", compare.factory("cbf"), "copter")
    _check_figures(result)
    assert result.success
    assert result.min_separation_m >= 3.0 - 0.05


def test_cli_writes_results_report_failures_and_keeps_the_docs_prose(tmp_path) -> None:
    """compare.main runs, saves JSON, reports targets, lists failures, and regenerates docs."""
    out = tmp_path / "results.json"
    failures = tmp_path / "failures.md"
    assert compare.main(["--tiny", "--families", "swap-sym", "--methods", "mapof,apf",
                         "--workers", "1", "--out", str(out), "--failures", str(failures)]) == 0
    data = json.loads(out.read_text())
    assert {row["method"] for row in data["runs"]} == {"mapof", "apf"}
    meta, results = compare.read_results(out)
    generated = compare.report(results, meta)
    assert "swap-sym N2-8" in generated
    assert "| mapof | 0/1 |" in generated
    assert failures.read_text().startswith("# mapof_plus")
    doc = tmp_path / "comparison.md"
    doc.write_text(f"# Title\n\nprose\n\n{compare.BEGIN}\nold\n{compare.END}\n\nmore prose\n")
    compare.update_doc(doc, "new table")
    text = doc.read_text()
    assert "old" not in text
    assert "new table" in text
    assert text.startswith("# Title\n\nprose")
    assert text.endswith("more prose\n")

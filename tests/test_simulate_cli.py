"""The ``simulate`` command: JSON/table output, the plot, clear errors for bad files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapof_service.cli import main

SCENARIOS = Path(__file__).resolve().parents[1] / "configs" / "scenarios"
JSON_KEYS = {
    "start",
    "goal",
    "min_separation_m",
    "reached",
    "path_length_m",
    "shortest_path_m",
    "min_clearance_m",
    "switches",
    "time_s",
}


def test_json_output_is_only_the_documented_list(capsys: pytest.CaptureFixture[str]) -> None:
    """--json prints nothing but a JSON list with exactly the documented keys per start."""
    assert main(["simulate", str(SCENARIOS / "paper_test1.yaml"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert isinstance(rows, list) and len(rows) == 1
    assert set(rows[0]) == JSON_KEYS
    assert rows[0]["reached"] is True
    assert rows[0]["start"] == [18.75, -2.25]


def test_table_output_and_paper_condition_warning(capsys: pytest.CaptureFixture[str]) -> None:
    """The default table has one row per start; the paper-condition warning goes to stderr."""
    assert main(["simulate", str(SCENARIOS / "paper_fig3.yaml")]) == 0
    captured = capsys.readouterr()
    rows = [line for line in captured.out.splitlines() if line.strip().startswith("(")]
    assert len(rows) == 3
    assert "warning: temp_target_distance_m = 3.0 m" in captured.err


def test_apf_law_runs_and_reports(capsys: pytest.CaptureFixture[str]) -> None:
    """--law apf simulates the additive field and reports its measured clearance."""
    assert main(["simulate", str(SCENARIOS / "paper_fig3.yaml"), "--law", "apf", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 3 and all(set(r) == JSON_KEYS for r in rows)


def test_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--plot writes a PNG figure of the runs."""
    out = tmp_path / "fig" / "fig3.png"
    assert main(["simulate", str(SCENARIOS / "paper_fig3.yaml"), "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000


LAW = "law: {k_eta: 1, k_g: 2, k_zeta: 2, r_m: 2, r_d: 4, temp_target_distance_m: 7}\n"
BASE = "name: x\n" + LAW + "dynamics: {mass_kg: 0.6, k_d: 3}\ngoal: [1, 2]\n"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (BASE + "starts: [[0, 0]]\nobstacels: []\n", "obstacels: Extra inputs are not permitted"),
        (BASE.replace("k_eta: 1", "k_eta: -1") + "starts: [[0, 0]]\n",
         "law.k_eta: Input should be greater than 0 (value: -1)"),
        (BASE + "starts: [[0, 0]]\nobstacles: [[1, 2, 3, 4]]\n", "obstacles.0"),
        (BASE, "give goal and starts (one run per start), or drones (a fleet)"),
        ("name: [unclosed\n", "not valid YAML"),
        ("- just\n- a list\n", "expected a mapping at the top level, got list"),
    ],
)
def test_bad_scenario_gives_one_clear_error_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, expected: str
) -> None:
    """A broken scenario exits 2 with a message naming the key and value, and no traceback."""
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert expected in err
    assert "Traceback" not in err


def test_missing_file_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A missing scenario file exits 2 naming the path."""
    assert main(["simulate", str(tmp_path / "nope.yaml")]) == 2
    assert "nope.yaml: cannot read" in capsys.readouterr().err


FLEET = Path(__file__).resolve().parents[1] / "configs" / "fleet"


def test_fleet_scenario_every_drone_on_mapof_plus(capsys: pytest.CaptureFixture[str]) -> None:
    """A drones: scenario flies every drone on its control_law; JSON rows per drone, ≥ r_m apart."""
    assert main(["simulate", str(SCENARIOS / "swap_4.yaml"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 4 and all(set(r) == JSON_KEYS for r in rows)
    assert all(r["reached"] for r in rows)
    assert min(r["min_separation_m"] for r in rows) >= 3.0
    assert rows[0]["goal"] == [-10.0, 0.0]


def test_law_flag_overrides_the_file_and_copter_dynamics_run(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """--law mapof_plus on a paper scenario and --dynamics copter both run and report."""
    assert main(["simulate", str(SCENARIOS / "paper_test1.yaml"), "--law", "mapof_plus",
                 "--dynamics", "copter", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert set(row) == JSON_KEYS and row["reached"] and row["min_separation_m"] is None
    assert row["min_clearance_m"] >= 2.0
    assert row["path_length_m"] <= 1.03 * row["shortest_path_m"]


def test_demo_fleet_file_is_simulated(capsys: pytest.CaptureFixture[str]) -> None:
    """simulate reads the demo's fleet files (configs/fleet/) and flies their drones."""
    assert main(["simulate", str(FLEET / "demo.yaml"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 4 and all(r["reached"] for r in rows)
    assert min(r["min_separation_m"] for r in rows) >= 3.0


def test_goal_inside_a_security_circle_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A scenario whose goal lies inside an obstacle's circle exits 2 naming goal and obstacle."""
    path = tmp_path / "bad.yaml"
    path.write_text(BASE + "starts: [[0, 0]]\nobstacles: [[1.5, 2.5]]\n")
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "goal" in err and "inside the security circle of obstacle 0" in err


def test_apf_cannot_fly_a_fleet(capsys: pytest.CaptureFixture[str]) -> None:
    """--law apf on a drones: scenario is refused with a clear message (exit 2)."""
    assert main(["simulate", str(SCENARIOS / "swap_4.yaml"), "--law", "apf"]) == 2
    assert "apf" in capsys.readouterr().err

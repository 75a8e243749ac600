"""The service config: example files, field errors, speed bound, env overrides, CLI commands."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from pydantic import ValidationError

from mapof_service.cli import main
from mapof_service.config import (
    ConfigFileError,
    ServiceConfig,
    acting_distance_m,
    largest_safe_speed_m_s,
    latency_budget_s,
    load_config,
    original_params_path,
    response_lag_s,
    speed_bound_problem,
    speed_bound_terms,
)
from mapof_service.core import copter

pytestmark = pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning")

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _minimal(**overrides: Any) -> dict[str, Any]:
    data: dict[str, Any] = {
        "uav_id": "uav1",
        "fleet": "f",
        "origin": {"lat_deg": 47.0, "lon_deg": 8.0},
        "mapof": {"k_eta": 1, "k_g": 2, "k_zeta": 2, "r_m": 3, "r_d": 6,
                  "temp_target_distance_m": 9.5},
        "signing": {"insecure": True},
    }
    data.update(overrides)
    return data


@pytest.mark.parametrize("name", ["uav1.yaml", "uav2.yaml", "sim.yaml"])
def test_example_configs_validate(name: str) -> None:
    """Every example config in configs/ loads."""
    config = load_config(CONFIGS / name)
    assert config.control.max_speed_m_s <= largest_safe_speed_m_s(config)


def test_two_drones_differ_in_id_system_id_and_rtl_altitude() -> None:
    """The two field configs stagger RTL altitudes and use distinct ids."""
    one, two = load_config(CONFIGS / "uav1.yaml"), load_config(CONFIGS / "uav2.yaml")
    assert one.uav_id != two.uav_id and one.fcu.system_id != two.fcu.system_id
    assert one.failsafe.rtl_altitude_effective_m != two.failsafe.rtl_altitude_effective_m


def test_defaults_are_velocity_mode_at_20_hz() -> None:
    """Output mode defaults to velocity, the rate to 20 Hz, GCS loss to continue."""
    config = ServiceConfig(**_minimal())
    assert config.control.output_mode == "velocity" and config.control.rate_hz == 20
    assert config.failsafe.gcs_lost_action == "continue"


def test_speed_bound_refuses_and_names_largest_safe_value() -> None:
    """A max speed the law cannot stop from is refused naming the field, the value and the limit."""
    with pytest.raises(ValidationError) as info:
        ServiceConfig(**_minimal(control={"max_speed_m_s": 1.0}, control_law="mapof"))
    message = str(info.value)
    assert "control.max_speed_m_s = 1.0 m/s" in message and "limit of 0.75 m/s" in message
    assert "τ = 1.00 s" in message and "D_act = 6.00 m" in message


def test_speed_bound_terms_of_the_default_config() -> None:
    """Paper law: L = tick + telemetry + staleness, τ = 1 s (ArduCopter limits), D_act = r_d."""
    config = ServiceConfig(**_minimal(control={"max_speed_m_s": 0.7}, control_law="mapof"))
    terms = speed_bound_terms(config)
    assert terms.latency_s == pytest.approx(0.05 + 0.3 + 0.5) == latency_budget_s(config)
    assert terms.response_lag_s == pytest.approx(1.0) == response_lag_s(config)
    assert terms.accel_m_s2 == 2.5 and terms.security_radius_m == 3.0
    assert terms.acting_distance_m == acting_distance_m(config) == 6.0
    peer = terms.peer_limit_m_s
    assert 2 * peer * (0.85 + 1.0) + peer**2 / 2.5 == pytest.approx(3.0)
    assert largest_safe_speed_m_s(config) == pytest.approx(peer) == pytest.approx(0.75, abs=0.01)


def test_fcu_limits_can_lower_the_bound() -> None:
    """A lower FCU acceleration or jerk than the config assumed is a problem naming its source."""
    config = ServiceConfig(**_minimal(control={"max_speed_m_s": 0.7}, control_law="mapof"))
    assert speed_bound_problem(config, accel_m_s2=2.5, jerk_m_s3=5.0) is None
    problem = speed_bound_problem(config, accel_m_s2=1.0, jerk_m_s3=1.0, source="the FCU")
    assert problem is not None and "for the FCU" in problem and "a = 1.00 m/s²" in problem
    # a softer jerk lengthens τ: the calibrated model's stopping lag (2.49 s at j = 1) is now
    # above the SITL-measured floor 0.75 + 2.5 / (2·1) = 2.0 s, and τ is the larger
    soft = speed_bound_terms(config, jerk_m_s3=1.0).response_lag_s
    model = copter.response_lag_s(
        copter.CopterLimits(accel_limit_m_s2=2.5, jerk_limit_m_s3=1.0), speed_m_s=0.7
    )
    assert soft == pytest.approx(max(model, 2.0)) and model > 2.0


def test_in_process_vehicle_lag_is_its_time_constant() -> None:
    """fcu.kind simulated: τ is the second-order model's mass / k_d."""
    config = ServiceConfig(**_minimal(fcu={"kind": "simulated"}, control={"max_speed_m_s": 1.0},
                                      simulated={"mass_kg": 0.6, "k_d": 3.0}))
    assert response_lag_s(config) == pytest.approx(0.2)


def test_original_params_live_beside_the_counter_store(tmp_path: Path) -> None:
    """The FCU originals file defaults to the signing counter's state directory."""
    config = ServiceConfig(**_minimal(control={"max_speed_m_s": 0.7}, fcu={"system_id": 3},
                                      signing={"insecure": True,
                                               "counter_store_path": str(tmp_path / "c.json")}))
    assert original_params_path(config) == tmp_path / "fcu-params-3.json"
    assert original_params_path(ServiceConfig(**_minimal(control={"max_speed_m_s": 0.7}))) is None


def test_point_must_be_local_or_geodetic() -> None:
    """A goal mixing local and geodetic coordinates is refused naming the goal."""
    with pytest.raises(ValidationError) as info:
        ServiceConfig(**_minimal(goal={"x_m": 1.0, "lat_deg": 47.0}))
    assert info.value.errors()[0]["loc"] == ("goal",)


def test_env_overrides_file_values(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """MAPOF_FCU__URL and MAPOF_CONTROL__MAX_SPEED_M_S override the YAML file."""
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(_minimal(fcu={"url": "serial:///dev/ttyAMA0:921600"})))
    monkeypatch.setenv("MAPOF_FCU__URL", "udpin://127.0.0.1:14550")
    monkeypatch.setenv("MAPOF_CONTROL__MAX_SPEED_M_S", "0.6")
    monkeypatch.setenv("MAPOF_HEALTH_FILE", "/tmp/x")  # the health file's own variable: ignored
    config = load_config(path)
    assert config.fcu.url == "udpin://127.0.0.1:14550"
    assert config.control.max_speed_m_s == 0.6
    assert config.fcu.kind == "mavsdk"  # untouched fields of the section keep the file's value


def test_unreadable_and_non_mapping_files(tmp_path: Path) -> None:
    """A missing file or a YAML list is a ConfigFileError naming the file."""
    with pytest.raises(ConfigFileError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigFileError, match="mapping"):
        load_config(path)


def test_check_config_prints_every_error_with_path_and_value(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """check-config on a broken file exits 2 and prints each field path with its value."""
    path = tmp_path / "broken.yaml"
    data = _minimal(fcu={"url": "", "telemetry_max_age_s": -1},
                    control={"output_mode": "warp"}, uav_id="bad id")
    data["origin"] = {"lat_deg": 123.0, "lon_deg": 8.0}
    path.write_text(yaml.safe_dump(data))
    assert main(["check-config", str(path)]) == 2
    err = capsys.readouterr().err
    assert "5 error(s)" in err
    for line in ("fcu.url:", "fcu.telemetry_max_age_s:", "(value: -1)", "origin.lat_deg:",
                 "(value: 123.0)", "control.output_mode:", "(value: 'warp')", "uav_id:"):
        assert line in err, (line, err)


def test_check_config_speed_error_names_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The speed-bound error is reported at control.max_speed_m_s with its value."""
    path = tmp_path / "fast.yaml"
    path.write_text(yaml.safe_dump(_minimal(control={"max_speed_m_s": 4.0}, control_law="mapof")))
    assert main(["check-config", str(path)]) == 2
    assert "  control.max_speed_m_s: " in capsys.readouterr().err


def test_check_config_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """check-config on a valid file exits 0 and prints the speed bound with its terms."""
    path = tmp_path / "ok.yaml"
    path.write_text(yaml.safe_dump(_minimal(control={"max_speed_m_s": 0.7}, control_law="mapof")))
    assert main(["check-config", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("ok: f/uav1") and "largest safe speed 0.75 m/s" in out
    assert "speed bound: 2·v·(L + τ) + v²/a ≤ D_act − r_m with L = 0.85 s, τ = 1.00 s" in out
    assert "a = 2.50 m/s², D_act = 6.00 m, r_m = 3.00 m" in out


def test_schema_is_json_schema(capsys: pytest.CaptureFixture[str]) -> None:
    """schema prints a JSON Schema naming every section."""
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert {"fcu", "control", "failsafe", "mapof", "zenoh", "signing"} <= set(schema["properties"])


def test_rtl_stagger() -> None:
    """The effective RTL altitude is base + step × slot."""
    config = ServiceConfig(**_minimal(failsafe={"rtl_altitude_m": 10, "rtl_altitude_step_m": 4,
                                                "rtl_altitude_slot": 3}))
    assert math.isclose(config.failsafe.rtl_altitude_effective_m, 22.0)


def test_control_law_defaults_to_mapof_plus_and_check_config_prints_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The service flies mapof_plus unless control_law says mapof; check-config names the law."""
    assert ServiceConfig(**_minimal()).control_law == "mapof_plus"
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(_minimal()))
    assert main(["check-config", str(path)]) == 0
    assert "law mapof_plus (route, clusters" in capsys.readouterr().out
    path.write_text(yaml.safe_dump(_minimal(control_law="mapof")))
    assert main(["check-config", str(path)]) == 0
    assert "law mapof (the paper's law)" in capsys.readouterr().out
    with pytest.raises(ValidationError, match="control_law"):
        ServiceConfig(**_minimal(control_law="orca"))


def test_mapof_plus_acts_on_peers_from_its_prediction_horizon() -> None:
    """mapof_plus: D_act is where it acts on a head-on peer (2·v·horizon beyond the separation)."""
    config = ServiceConfig(**_minimal(control={"max_speed_m_s": 2.0}))
    plus = config.mapof_plus
    expected = 3.0 + plus.safety_margin_m + plus.peer_conflict_margin_m + 2 * 2.0 * plus.horizon_s
    assert acting_distance_m(config) == pytest.approx(expected)
    assert speed_bound_terms(config).acting_distance_m == pytest.approx(expected)
    assert largest_safe_speed_m_s(config) >= 2.0

"""The service config: example files, field errors, speed bound, env overrides, CLI commands."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from mapof_service.cli import main
from mapof_service.config import (
    ConfigFileError,
    ServiceConfig,
    largest_safe_speed_m_s,
    latency_budget_s,
    load_config,
    safe_speed_limits_m_s,
)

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
    """A max speed the ring cannot absorb is refused with the largest safe value in the message."""
    with pytest.raises(ValidationError) as info:
        ServiceConfig(**_minimal(control={"max_speed_m_s": 4.0}))
    message = str(info.value)
    assert "control.max_speed_m_s = 4.0" in message and "largest safe value is 1.50 m/s" in message


def test_speed_bound_formula() -> None:
    """At the limit, closing distance over the latency plus stopping distance equals the ring."""
    config = ServiceConfig(**_minimal())
    latency = latency_budget_s(config)
    assert latency == pytest.approx(0.05 + 0.3 + 0.5)
    peer, static = safe_speed_limits_m_s(ring_m=3.0, latency_s=latency, max_accel_m_s2=2.5)
    assert 2 * peer * latency + peer**2 / 5.0 == pytest.approx(3.0)
    assert static * latency + static**2 / 5.0 == pytest.approx(3.0)
    assert peer < static
    assert largest_safe_speed_m_s(config) == pytest.approx(peer)


@settings(max_examples=200, deadline=None)
@given(
    ring=st.floats(0.1, 50), latency=st.floats(0.0, 5), accel=st.floats(0.1, 20),
)
def test_speed_bound_always_fits_the_ring(ring: float, latency: float, accel: float) -> None:
    """For any ring, latency and acceleration, the bound's own speed fits inside the ring."""
    peer, static = safe_speed_limits_m_s(ring_m=ring, latency_s=latency, max_accel_m_s2=accel)
    assert peer > 0 and static >= peer
    assert 2 * peer * latency + peer**2 / (2 * accel) <= ring * (1 + 1e-9)
    assert static * latency + static**2 / (2 * accel) <= ring * (1 + 1e-9)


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
    monkeypatch.setenv("MAPOF_CONTROL__MAX_SPEED_M_S", "0.8")
    monkeypatch.setenv("MAPOF_HEALTH_FILE", "/tmp/x")  # the health file's own variable: ignored
    config = load_config(path)
    assert config.fcu.url == "udpin://127.0.0.1:14550"
    assert config.control.max_speed_m_s == 0.8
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
    path.write_text(yaml.safe_dump(_minimal(control={"max_speed_m_s": 4.0})))
    assert main(["check-config", str(path)]) == 2
    assert "  control.max_speed_m_s: " in capsys.readouterr().err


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

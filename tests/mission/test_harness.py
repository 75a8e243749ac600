"""The service-test harness's configs: a position age that holds under load, within the bound."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from mapof_service.config import FcuConfig, ServiceConfig, largest_safe_speed_m_s
from tests.mission.conftest import PAPER_LAW_V_MAX, TELEMETRY_MAX_AGE_S, V_MAX, base_config


def _config(tmp_path: Path, **overrides: object) -> ServiceConfig:
    return base_config("uav1", tmp_path, listen_port=1, connect_ports=[],
                       public_key=tmp_path / "gcs.pub", **overrides)  # type: ignore[arg-type]


@pytest.mark.parametrize(("law", "speed_m_s"), [("mapof_plus", V_MAX),
                                                ("mapof", PAPER_LAW_V_MAX)])
def test_harness_flies_both_laws_on_the_default_position_age_within_the_speed_bound(
    tmp_path: Path, law: str, speed_m_s: float
) -> None:
    """Both laws' harness configs fly on the product's default telemetry age, under the bound."""
    config = _config(tmp_path, control_law=law)
    assert FcuConfig.model_fields["telemetry_max_age_s"].default == TELEMETRY_MAX_AGE_S
    assert config.fcu.telemetry_max_age_s == TELEMETRY_MAX_AGE_S
    assert config.control.max_speed_m_s == speed_m_s <= largest_safe_speed_m_s(config)


def test_paper_law_at_the_default_law_speed_needs_a_younger_position_age(tmp_path: Path) -> None:
    """The paper's 2 m ring refuses V_MAX at that age; V_MAX fits only at <= 0.18 s (why 1.1)."""
    with pytest.raises(ValidationError, match=r"control\.max_speed_m_s"):
        _config(tmp_path, control_law="mapof", control={"max_speed_m_s": V_MAX})
    young = _config(tmp_path, control_law="mapof", control={"max_speed_m_s": V_MAX},
                    fcu={"telemetry_max_age_s": 0.18})
    assert largest_safe_speed_m_s(young) >= V_MAX

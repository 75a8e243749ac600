"""UavStateEncoder (the tick's state path) against the UavState model it stands in for."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from peers.wire import MissionState, UavState, UavStateEncoder

CONSTANTS = {"fleet": "bench", "uav_id": "uav1", "boot_id": "b00t_1d", "radius_m": 0.5,
             "max_speed_m_s": 2.0}

#: Floats of every kind the model refuses or accepts: NaN, ±inf, huge, tiny, -0.0.
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
#: What a telemetry field may hold: mostly floats, sometimes an int, a bool or None.
ODD = st.one_of(ANY_FLOAT, ANY_FLOAT, st.integers(-1000, 1000), st.booleans(), st.none())


def _fields(**overrides: Any) -> dict[str, Any]:
    fields: dict[str, Any] = {
        "seq": 7, "stamp_s": 1234.5678, "lat_deg": 47.397742, "lon_deg": 8.545594,
        "alt_amsl_m": 491.2, "alt_rel_m": 3.01, "velocity_north_m_s": 1e-7,
        "velocity_east_m_s": 0.7, "velocity_down_m_s": -0.0, "heading_deg": 359.99,
        "state": MissionState.AVOIDING, "armed": True, "battery_percent": 87.5,
        "tick_rate_hz": 19.98, "period_error_p99_ms": 0.71,
    }
    fields.update(overrides)
    return fields


def _agree(encoder: UavStateEncoder, fields: dict[str, Any]) -> None:
    try:
        expected = UavState(**CONSTANTS, **fields)
    except ValidationError:
        with pytest.raises(ValidationError):
            encoder.encode(**fields)
        return
    assert UavState.model_validate_json(encoder.encode(**fields)) == expected


ENCODER = UavStateEncoder(**CONSTANTS)


def test_typical_state_decodes_to_the_same_model() -> None:
    """A flying drone's state: the encoder's bytes decode to the model the old path built."""
    fields = _fields()
    payload = ENCODER.encode(**fields)
    assert UavState.model_validate_json(payload) == UavState(**CONSTANTS, **fields)
    assert payload.startswith(b'{"schema_version":1,"fleet":"bench","uav_id":"uav1","seq":7,')


@settings(max_examples=300, deadline=None)
@given(
    floats=st.lists(ODD, min_size=11, max_size=11),
    seq=st.one_of(st.integers(-5, 2**40), st.booleans()),
    armed=st.one_of(st.booleans(), st.integers(0, 1)),
    battery=ODD,
    state=st.sampled_from(list(MissionState)),
)
def test_encoder_agrees_with_the_model_on_any_input(
    floats: list[Any], seq: Any, armed: Any, battery: Any, state: MissionState
) -> None:
    """Any field values: the encoder refuses exactly what UavState refuses, else same model."""
    names = ["stamp_s", "lat_deg", "lon_deg", "alt_amsl_m", "alt_rel_m", "velocity_north_m_s",
             "velocity_east_m_s", "velocity_down_m_s", "heading_deg", "tick_rate_hz",
             "period_error_p99_ms"]
    _agree(ENCODER, _fields(seq=seq, armed=armed, battery_percent=battery, state=state,
                            **dict(zip(names, floats, strict=True))))


@settings(max_examples=200, deadline=None)
@given(
    lat=st.floats(-91.0, 91.0), lon=st.floats(-181.0, 181.0), heading=st.floats(-361.0, 361.0),
    battery=st.one_of(st.none(), st.floats(-1.0, 101.0)),
)
def test_encoder_range_edges_match_the_model(
    lat: float, lon: float, heading: float, battery: float | None
) -> None:
    """Latitude, longitude, heading and battery around their bounds: the same verdicts."""
    _agree(ENCODER, _fields(lat_deg=lat, lon_deg=lon, heading_deg=heading,
                            battery_percent=battery))


def test_constants_are_validated_once_at_construction() -> None:
    """A bad fleet, id, boot id or radius fails when the encoder is built, naming the field."""
    with pytest.raises(ValidationError, match="boot_id"):
        UavStateEncoder(**{**CONSTANTS, "boot_id": "has space"})
    with pytest.raises(ValidationError, match="radius_m"):
        UavStateEncoder(**{**CONSTANTS, "radius_m": 0.0})
    with pytest.raises(ValidationError, match="uav_id"):
        UavStateEncoder(**{**CONSTANTS, "uav_id": "a/b"})

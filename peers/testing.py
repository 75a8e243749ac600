"""Helpers for tests and demos that open real Zenoh sessions on loopback.

Importable by every test suite (``from peers.testing import free_tcp_port, loopback_zenoh_config``).
Sessions built here never use multicast or gossip scouting, use explicit ``tcp/127.0.0.1:<port>``
endpoints, and fail loudly when a connect fails (``exit_on_failure``), so a test can never run
silently isolated.
"""

from __future__ import annotations

import socket
import time
import uuid
from collections.abc import Sequence
from typing import Any

from peers.config import ZenohConfig
from peers.wire import MissionState, UavState


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0, then release)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def loopback_zenoh_config(
    listen_port: int | None = None,
    connect_ports: Sequence[int] = (),
    *,
    mode: str = "peer",
    connect_timeout_ms: int = 2000,
    lease_ms: int = 1000,
    scheme: str = "tcp",
    **extra: Any,
) -> ZenohConfig:
    """A :class:`ZenohConfig` listening on ``127.0.0.1:listen_port`` and connecting to ports.

    ``extra`` are further :class:`ZenohConfig` fields (e.g. ``tls=...``, ``overrides=...``).
    """
    return ZenohConfig.model_validate(
        {
            "mode": mode,
            "listen_endpoints": (
                [f"{scheme}/127.0.0.1:{listen_port}"] if listen_port is not None else []
            ),
            "connect_endpoints": [f"{scheme}/127.0.0.1:{port}" for port in connect_ports],
            "multicast_scouting": False,
            "gossip_scouting": False,
            "lease_ms": lease_ms,
            "connect_timeout_ms": connect_timeout_ms,
            "exit_on_failure": True,
            **extra,
        }
    )


def make_state(
    fleet: str = "test",
    uav_id: str = "uav1",
    *,
    seq: int = 0,
    boot_id: str | None = None,
    lat_deg: float = 47.3977,
    lon_deg: float = 8.5456,
    state: MissionState = MissionState.READY,
    stamp_s: float | None = None,
    radius_m: float = 1.0,
    max_speed_m_s: float = 5.0,
) -> UavState:
    """A plausible :class:`UavState` for tests (about 400 bytes of JSON)."""
    return UavState(
        fleet=fleet,
        uav_id=uav_id,
        seq=seq,
        stamp_s=time.monotonic() if stamp_s is None else stamp_s,
        boot_id=boot_id or uuid.uuid4().hex[:12],
        lat_deg=lat_deg,
        lon_deg=lon_deg,
        alt_amsl_m=500.0,
        alt_rel_m=10.0,
        velocity_north_m_s=0.0,
        velocity_east_m_s=0.0,
        velocity_down_m_s=0.0,
        heading_deg=90.0,
        state=state,
        armed=False,
        battery_percent=87.5,
        radius_m=radius_m,
        max_speed_m_s=max_speed_m_s,
        tick_rate_hz=20.0,
        period_error_p99_ms=1.5,
    )

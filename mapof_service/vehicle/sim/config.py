"""Configuration of one simulated ArduCopter (pydantic, every field with its unit)."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class SimulatorConfig(BaseModel):
    """How one simulated copter boots, where it stands, how it flies and talks.

    The local frame of :meth:`CopterSimulator.snapshot` is east/north/up metres around the
    geodetic reference ``home_lat_deg``/``home_lon_deg``/``home_alt_amsl_m`` (flat ground at
    ``home_alt_amsl_m``). The vehicle boots at (``start_east_m``, ``start_north_m``) in that frame.
    Like ArduPilot, the autopilot's own home (HOME_POSITION, RTL destination) and EKF origin
    (LOCAL_POSITION_NED) are set where the vehicle stands when it becomes ready, unless
    ``home_at_start`` is False (then both are the reference point).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    system_id: int = Field(1, ge=1, le=255, description="MAVLink system id (SYSID_THISMAV).")
    component_id: int = Field(1, ge=1, le=255, description="MAVLink component id (1 = autopilot).")
    udp_port: int = Field(
        14540,
        ge=1,
        le=65535,
        description=(
            "Port on 127.0.0.1: UDP port the simulator sends to (MAVSDK listens with udpin://), "
            "or with transport='tcp' the TCP port it listens on (MAVSDK tcpout://)."
        ),
    )
    transport: Literal["udp", "tcp"] = Field(
        "udp",
        description=(
            "udp: send to udp_port (MAVSDK udpin://); tcp: listen on udp_port as a TCP server "
            "like ArduPilot SITL's port 5760 (MAVSDK tcpout://)."
        ),
    )
    udp_host: Literal["127.0.0.1"] = Field(
        "127.0.0.1", description="Peer address; loopback only by design."
    )
    home_lat_deg: float = Field(
        47.397742, ge=-90.0, le=90.0, description="Reference latitude, deg."
    )
    home_lon_deg: float = Field(
        8.545594, ge=-180.0, le=180.0, description="Reference longitude, deg."
    )
    home_alt_amsl_m: float = Field(488.0, description="Ground altitude AMSL at the reference, m.")
    start_east_m: float = Field(0.0, description="Boot position east of the reference, m.")
    start_north_m: float = Field(0.0, description="Boot position north of the reference, m.")
    start_heading_deg: float = Field(0.0, ge=0.0, lt=360.0, description="Boot heading, deg.")
    home_at_start: bool = Field(
        True,
        description="Home and EKF origin at the boot position (as ArduPilot), else the reference.",
    )
    ready_after_s: float = Field(
        2.0,
        ge=0.0,
        description=(
            "Seconds after start with no position estimate (lat = lon = 0, no home, not armable, "
            "'PreArm: Need Position Estimate'); ArduCopter needs ~40 s."
        ),
    )
    position_after_s: float | None = Field(
        None,
        ge=0.0,
        description=(
            "Seconds after start until the EKF origin and home are set and positions are "
            "reported (ArduCopter ~20 s), while arming still waits for ready_after_s; "
            "None = at ready_after_s. Must not exceed ready_after_s."
        ),
    )
    armable_after_s: float | None = Field(
        None,
        ge=0.0,
        description=(
            "Seconds after start from which SYS_STATUS already reports the pre-arm checks passed "
            "(MAVSDK: health OK and is_armable) while GUIDED arming is still refused with "
            "'PreArm: Need Position Estimate' until the EKF uses GPS at ready_after_s (real SITL: "
            "~10 s earlier); the EKF_STATUS_REPORT flags show the gap. None = at ready_after_s. "
            "Must lie between the position time and ready_after_s."
        ),
    )
    speed_limit_m_s: float = Field(
        10.0, gt=0.0, description="Initial WPNAV_SPEED / WP_SPD, m/s (ArduCopter default 10)."
    )
    accel_limit_m_s2: float = Field(
        2.5, gt=0.0, description="Initial WPNAV_ACCEL / WP_ACC, m/s² (ArduCopter default 2.5)."
    )
    jerk_limit_m_s3: float | None = Field(
        5.0,
        gt=0.0,
        description=(
            "Initial horizontal jerk limit of ArduCopter's input shaping (PSC_JERK_XY / "
            "PSC_JERK_NE), m/s³: 5 (ArduCopter's default) flies the SITL-calibrated model of "
            "core/copter.py (docs/simulator.md, calibration), the default. None = the "
            "pre-calibration model (acceleration limit only, responds faster than ArduCopter)."
        ),
    )
    gps_cep_m: float = Field(
        0.0, ge=0.0, description="GPS position error, circular error probable, m (0 = perfect)."
    )
    wind_gust_m_s: float = Field(
        0.0, ge=0.0, description="Standard deviation of the wind gust velocity per axis, m/s."
    )
    seed: int = Field(0, description="Seed of the GPS-error and gust random generator.")
    battery_drain_percent_per_min: float = Field(
        2.0, ge=0.0, description="Battery drain while armed, % of capacity per minute."
    )
    battery_failsafe_percent: float = Field(
        0.0,
        ge=0.0,
        le=100.0,
        description="Battery failsafe: LAND when the charge falls to this %, in flight (0 = off).",
    )
    battery_start_percent: float = Field(
        100.0, ge=0.0, le=100.0, description="Battery charge at boot, %."
    )
    rate_hz: float = Field(
        100.0, ge=10.0, le=400.0, description="Physics/control loop rate, Hz (real time)."
    )
    position_rate_hz: float = Field(
        10.0,
        ge=0.0,
        le=100.0,
        description=(
            "Initial stream rate of GLOBAL_POSITION_INT and LOCAL_POSITION_NED, Hz (as if SRn_ "
            "params were set; 0 = silent until SET_MESSAGE_INTERVAL, like a stock ArduPilot)."
        ),
    )
    status_rate_hz: float = Field(
        2.0,
        ge=0.0,
        le=50.0,
        description=(
            "Initial rate of SYS_STATUS, EXTENDED_SYS_STATE, BATTERY_STATUS, GPS_RAW_INT and "
            "ATTITUDE, Hz (0 = only on request)."
        ),
    )
    fcu_clock_offset_s: float = Field(
        0.0,
        ge=-1e9,
        le=1e9,
        description=(
            "The simulated FCU's GPS clock minus the host's time.time(), s: SYSTEM_TIME "
            "time_unix_usec is host time + this once ready (0 before, like no GPS lock)."
        ),
    )
    ack_delay_s: float = Field(
        0.0,
        ge=0.0,
        le=60.0,
        description=(
            "Every COMMAND_ACK leaves this many seconds late; the command acts at once "
            "(a slow link; ``set_ack_delay`` changes it while running), s."
        ),
    )
    param_generation: Literal["both", "4.6", "4.7"] = Field(
        "both",
        description=(
            "Which parameter names exist: 4.6 (WPNAV_SPEED cm/s, WPNAV_ACCEL cm/s², PSC_JERK_XY, "
            "RTL_ALT cm, SYSID_THISMAV; also what the 4.7.0-dev SITL build has), 4.7 (WP_SPD m/s, "
            "WP_ACC, PSC_JERK_NE, RTL_ALT_M, MAV_SYSID instead), or both."
        ),
    )

    @model_validator(mode="after")
    def _finite(self) -> SimulatorConfig:
        for name, value in self.model_dump().items():
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"SimulatorConfig.{name} must be finite, got {value!r}")
        if self.position_after_s is not None and self.position_after_s > self.ready_after_s:
            raise ValueError(
                f"SimulatorConfig.position_after_s ({self.position_after_s}) must not exceed "
                f"ready_after_s ({self.ready_after_s})"
            )
        armable = self.armable_after_s
        if armable is not None and not self.position_time_s <= armable <= self.ready_after_s:
            raise ValueError(
                f"SimulatorConfig.armable_after_s ({armable}) must lie between the position time "
                f"({self.position_time_s}, position_after_s) and ready_after_s "
                f"({self.ready_after_s})"
            )
        return self

    @property
    def armable_time_s(self) -> float:
        """When SYS_STATUS starts reporting the pre-arm checks passed, s after start."""
        return self.ready_after_s if self.armable_after_s is None else self.armable_after_s

    @property
    def position_time_s(self) -> float:
        """When the position estimate (EKF origin, home) appears, s after start."""
        return self.ready_after_s if self.position_after_s is None else self.position_after_s

    @property
    def mavsdk_url(self) -> str:
        """The MAVSDK connection URL for this simulator."""
        if self.transport == "tcp":
            return f"tcpout://{self.udp_host}:{self.udp_port}"
        return f"udpin://{self.udp_host}:{self.udp_port}"

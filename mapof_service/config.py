"""The service configuration: one validated pydantic model, loaded from YAML, overridable by env.

``load_config(path)`` reads a YAML file into ``ServiceConfig``. Environment variables override the
file field by field: ``MAPOF_<SECTION>__<FIELD>`` (for example ``MAPOF_FCU__URL=tcpout://...`` or
``MAPOF_CONTROL__MAX_SPEED_M_S=1.2``); values are parsed as JSON when they look like it.

The config refuses a maximum speed the law cannot stop from in time: see ``speed_bound_terms`` and
``mapof_service.core.speed_bound``.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

from mapof_service.core import copter
from mapof_service.core.law import MapofParams
from mapof_service.core.law_plus import MapofPlusParams
from mapof_service.core.law_plus import acting_distance_m as plus_acting_distance_m
from mapof_service.core.speed_bound import (
    ARDUCOPTER_ACCEL_M_S2,
    ARDUCOPTER_JERK_M_S3,
    SpeedBoundTerms,
    velocity_response_lag_s,
)
from mapof_service.validation import InputFileError, read_yaml_mapping
from peers.config import SigningConfig, ZenohConfig

if TYPE_CHECKING:
    from peers.peer_table import PeerTable

OutputMode = Literal["velocity", "position", "goto"]
"""How the force becomes an autopilot command (see docs/service.md)."""
FailsafeAction = Literal["continue", "hold", "land", "rtl"]
"""What the service commands when a failsafe fires (``continue`` = keep flying the mission)."""
FinalAction = Literal["hold", "land", "rtl"]
"""A terminal action (shutdown, geofence, arrival)."""
ControlLaw = Literal["mapof", "mapof_plus"]
"""The avoidance law the service flies (docs/mapof-law.md)."""


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class FcuConfig(_Section):
    """The link to the flight controller."""

    kind: Literal["mavsdk", "simulated"] = Field(
        default="mavsdk",
        description="Vehicle adapter: 'mavsdk' (real ArduPilot) or 'simulated' (in-process model).",
    )
    url: str = Field(
        default="serial:///dev/ttyAMA0:921600",
        min_length=1,
        description="MAVSDK connection URL: serial on the Pi, udpin/tcpout for simulators.",
    )
    system_id: int = Field(
        default=1, ge=1, le=255, description="The vehicle's MAVLink system id (also ours)."
    )
    component_id: int = Field(
        default=191, ge=1, le=255, description="Our MAVLink component id (191 = onboard computer)."
    )
    connect_timeout_s: float = Field(
        default=30.0, gt=0, description="Time to discover the autopilot, seconds."
    )
    ready_timeout_s: float = Field(
        default=120.0,
        gt=0,
        description="Time to get global position, home and armable, seconds (EKF takes ~40 s).",
    )
    telemetry_max_age_s: float = Field(
        default=0.3,
        gt=0,
        le=5,
        description="Position older than this counts as FCU link lost, seconds.",
    )
    original_params_path: Path | None = Field(
        default=None,
        description=(
            "JSON file keeping the FCU parameters' values from before the service changed them "
            "(restored at a clean shutdown). Default: fcu-params-<system_id>.json beside "
            "signing.counter_store_path; none there = kept in memory only."
        ),
    )


class GeoOrigin(_Section):
    """The mission origin: the local ENU frame (x east, y north) is centred here."""

    lat_deg: float = Field(ge=-90, le=90, description="Latitude, WGS-84 degrees.")
    lon_deg: float = Field(ge=-180, le=180, description="Longitude, WGS-84 degrees.")
    alt_amsl_m: float = Field(default=0.0, description="Altitude above mean sea level, metres.")


class PointConfig(_Section):
    """A horizontal point given either in local metres (x_m, y_m) or geodetic (lat_deg, lon_deg)."""

    x_m: float | None = Field(default=None, description="East of the origin, metres.")
    y_m: float | None = Field(default=None, description="North of the origin, metres.")
    lat_deg: float | None = Field(default=None, ge=-90, le=90, description="Latitude, degrees.")
    lon_deg: float | None = Field(default=None, ge=-180, le=180, description="Longitude, degrees.")

    @model_validator(mode="after")
    def _one_frame(self) -> Self:
        local = (self.x_m is not None, self.y_m is not None)
        geo = (self.lat_deg is not None, self.lon_deg is not None)
        if local == (True, True) and geo == (False, False):
            return self
        if geo == (True, True) and local == (False, False):
            return self
        raise ValueError(
            "give either x_m and y_m (local metres) or lat_deg and lon_deg (geodetic), not a mix; "
            f"got x_m={self.x_m}, y_m={self.y_m}, lat_deg={self.lat_deg}, lon_deg={self.lon_deg}"
        )

    @property
    def is_local(self) -> bool:
        """Whether the point is given in local metres."""
        return self.x_m is not None


class ObstacleConfig(PointConfig):
    """A static obstacle: a point plus its own radius."""

    radius_m: float = Field(default=0.0, ge=0, le=100, description="Physical radius, metres.")


class FlightConfig(_Section):
    """Mission geometry: altitude, goal tolerance, what to do on arrival."""

    altitude_m: float = Field(
        default=5.0, gt=0.5, le=120, description="Flight altitude above home, metres."
    )
    takeoff_timeout_s: float = Field(
        default=30.0, gt=0, description="Time allowed to reach the flight altitude, seconds."
    )
    takeoff_altitude_tolerance_m: float = Field(
        default=0.3, gt=0, description="Takeoff is done within this of the altitude, metres."
    )
    arrival_tolerance_m: float = Field(
        default=0.5, gt=0, description="Arrived when this close to the goal, metres."
    )
    arrived_action: Literal["hold", "land"] = Field(
        default="hold", description="What to do once arrived."
    )


class ControlConfig(_Section):
    """The control loop and the setpoint shaping."""

    rate_hz: float = Field(default=20.0, ge=1, le=50, description="Control rate, Hz.")
    output_mode: OutputMode = Field(
        default="velocity",
        description="velocity (set_velocity_ned), position (set_position_global) or goto.",
    )
    max_speed_m_s: float = Field(
        default=0.7,
        gt=0,
        le=15,
        description=(
            "Horizontal speed bound of our setpoints, m/s; must fit the speed bound "
            "(0.75 m/s at the defaults, docs/service.md)."
        ),
    )
    max_accel_m_s2: float = Field(
        default=ARDUCOPTER_ACCEL_M_S2,
        gt=0,
        le=20,
        description=(
            "Vehicle horizontal acceleration limit a of the speed bound, m/s² (ArduCopter's "
            "WPNAV_ACCEL default 2.5; at run time the FCU's own value is read and checked)."
        ),
    )
    max_jerk_m_s3: float = Field(
        default=ARDUCOPTER_JERK_M_S3,
        gt=0,
        le=50,
        description=(
            "Vehicle horizontal jerk limit, m/s³ (ArduCopter's PSC_JERK_XY default 5): with the "
            "acceleration it gives the response lag τ of the speed bound."
        ),
    )
    set_autopilot_limits: bool = Field(
        default=False,
        description=(
            "Write max_accel_m_s2 and max_jerk_m_s3 to the FCU at start-up (restored at a clean "
            "shutdown); false = only read the FCU's values and refuse to fly if they are slower."
        ),
    )
    k_d: float = Field(
        default=3.0, gt=0, description="The paper's damping gain: velocity output v = F / k_d."
    )
    min_approach_speed_m_s: float = Field(
        default=0.3,
        ge=0,
        description="Velocity mode: least speed commanded toward the goal (until hand-over), m/s.",
    )
    handover_distance_m: float = Field(
        default=1.0,
        ge=0,
        description="Velocity mode: within this of the goal, switch to a position target at it.",
    )
    position_lookahead_s: float = Field(
        default=1.0,
        gt=0,
        le=10,
        description="Position/goto modes: the target is at most max_speed × this ahead, seconds.",
    )
    stats_interval_s: float = Field(
        default=10.0, gt=0, description="A loop-statistics log line every this many seconds."
    )
    vehicle_radius_m: float = Field(
        default=0.5, gt=0, le=10, description="Our own radius, published to the peers, metres."
    )
    start_timeout_s: float = Field(
        default=30.0,
        gt=0,
        description="A start command older than this (by its issued_at) is refused, seconds.",
    )


class FailsafeConfig(_Section):
    """Failsafe thresholds and actions."""

    stall_timeout_s: float = Field(
        default=0.5, gt=0, le=5, description="No tick for this long → watchdog holds, seconds."
    )
    guided_timeout_s: float = Field(
        default=1.0,
        gt=0,
        le=10,
        description="GUID_TIMEOUT set at start-up: a velocity target expires after this, seconds.",
    )
    gcs_lost_action: FailsafeAction = Field(
        default="continue", description="When the GCS's presence is lost (after the grace time)."
    )
    gcs_lost_grace_s: float = Field(
        default=5.0, ge=0, description="Grace time after the GCS vanished, seconds."
    )
    stuck_time_s: float = Field(
        default=15.0, gt=0, description="No progress toward the goal for this long → hold, s."
    )
    stuck_min_progress_m: float = Field(
        default=0.5, gt=0, description="Progress counts when the goal gets this much closer, m."
    )
    stuck_crowd_time_s: float = Field(
        default=180.0,
        gt=0,
        description="mapof_plus: time spent giving way to moving peers or flying the planned "
        "route unobstructed does not count toward stuck_time_s; no progress at all for this "
        "long still holds (a crowd that never clears), s.",
    )
    geofence_max_distance_m: float = Field(
        default=200.0, gt=0, description="Horizontal distance from the origin allowed, metres."
    )
    geofence_max_altitude_m: float = Field(
        default=50.0, gt=0, description="Altitude above home allowed, metres."
    )
    geofence_action: FinalAction = Field(default="rtl", description="Action on a fence breach.")
    low_battery_percent: float = Field(
        default=20.0, ge=0, le=100, description="Battery at or below this → rtl, percent."
    )
    shutdown_action: Literal["hold", "land"] = Field(
        default="hold", description="Action on SIGTERM/SIGINT while airborne."
    )
    rtl_altitude_m: float = Field(
        default=15.0, ge=2, le=120, description="RTL altitude of slot 0, metres above home."
    )
    rtl_altitude_step_m: float = Field(
        default=3.0, ge=0, le=30, description="RTL altitude added per slot, metres."
    )
    rtl_altitude_slot: int = Field(
        default=0, ge=0, le=30, description="This drone's RTL slot (unique within the fleet)."
    )

    @model_validator(mode="after")
    def _check_stuck_times(self) -> Self:
        if self.stuck_crowd_time_s < self.stuck_time_s:
            raise ValueError(
                f"failsafe.stuck_crowd_time_s={self.stuck_crowd_time_s:g} must be >= "
                f"failsafe.stuck_time_s={self.stuck_time_s:g}"
            )
        return self

    @property
    def rtl_altitude_effective_m(self) -> float:
        """The staggered RTL altitude of this drone, metres above home."""
        return self.rtl_altitude_m + self.rtl_altitude_step_m * self.rtl_altitude_slot


class RecorderConfig(_Section):
    """The JSONL flight recorder."""

    enabled: bool = Field(default=True, description="Write a JSONL flight log per mission.")
    folder: Path = Field(default=Path("logs"), description="Folder for flight logs.")


class SimulatedVehicleConfig(_Section):
    """The in-process simulated vehicle (fcu.kind = simulated): the paper's second-order model."""

    start_x_m: float = Field(default=0.0, description="Start east of the origin, metres.")
    start_y_m: float = Field(default=0.0, description="Start north of the origin, metres.")
    mass_kg: float = Field(default=0.619, gt=0, description="Mass m of eq. (9), kg.")
    k_d: float = Field(default=3.0, gt=0, description="Damping k_d of eq. (10).")
    position_gain: float = Field(
        default=1.0, gt=0, description="Force per metre toward a position target, N/m."
    )
    climb_rate_m_s: float = Field(default=2.0, gt=0, description="Vertical speed, m/s.")
    step_hz: float = Field(default=100.0, ge=10, le=1000, description="Physics rate, Hz.")
    battery_drain_percent_s: float = Field(
        default=0.0, ge=0, description="Battery drain while armed, percent per second."
    )


class ServiceConfig(BaseSettings):
    """The whole mapof-service configuration."""

    model_config = SettingsConfigDict(
        env_prefix="MAPOF_",
        env_nested_delimiter="__",
        extra="forbid",
        frozen=True,
        allow_inf_nan=False,
    )

    uav_id: str = Field(
        min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$", description="This drone's id."
    )
    fleet: str = Field(
        min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$", description="Fleet name."
    )
    fcu: FcuConfig = Field(default_factory=FcuConfig, description="Flight controller link.")
    origin: GeoOrigin = Field(description="Origin of the local frame.")
    goal: PointConfig | None = Field(
        default=None, description="Goal (a start command may set or replace it)."
    )
    obstacles: list[ObstacleConfig] = Field(default_factory=list, description="Static obstacles.")
    mapof: MapofParams = Field(description="Parameters of the MAPOF law.")
    control_law: ControlLaw = Field(
        default="mapof_plus",
        description="The avoidance law: mapof_plus (the fleet-grade law, default) or mapof "
        "(the paper's law as printed, see docs/mapof-law.md).",
    )
    mapof_plus: MapofPlusParams = Field(
        default_factory=MapofPlusParams,
        description="mapof_plus's own parameters (its speed and acceleration limits are taken "
        "from control.max_speed_m_s and control.max_accel_m_s2).",
    )
    flight: FlightConfig = Field(default_factory=FlightConfig, description="Mission geometry.")
    control: ControlConfig = Field(default_factory=ControlConfig, description="Control loop.")
    failsafe: FailsafeConfig = Field(default_factory=FailsafeConfig, description="Failsafes.")
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig, description="Zenoh session.")
    signing: SigningConfig = Field(description="Command signature checking (GCS public key).")
    recorder: RecorderConfig = Field(default_factory=RecorderConfig, description="Flight log.")
    simulated: SimulatedVehicleConfig = Field(
        default_factory=SimulatedVehicleConfig, description="In-process simulated vehicle."
    )
    peer_stale_after_s: float = Field(
        default=0.5,
        gt=0,
        le=10,
        description="A peer's state older than this is stale (PeerTable), seconds.",
    )
    peer_forget_after_s: float = Field(
        default=10.0,
        gt=0,
        description="A stale peer is dropped after this, seconds (never an airborne orphan).",
    )
    fleet_max_speed_m_s: float | None = Field(
        default=None,
        gt=0,
        le=100,
        description="Largest max speed of any drone in the fleet, m/s: a stale peer's radius "
        "grows at least this fast whatever it claims (default: control.max_speed_m_s).",
    )
    peer_post_loss_travel_m: float | None = Field(
        default=None,
        gt=0,
        le=1000,
        description="Farthest a peer hovering in GUIDED moves after its service dies, m (default: "
        "fleet speed x (guided_timeout_s + position_lookahead_s) + v^2/(2 max_accel_m_s2)).",
    )
    orphan_hold_after_s: float = Field(
        default=10.0,
        gt=0,
        description="An airborne orphan silent this long makes drones within "
        "orphan_hold_distance_m hold, seconds.",
    )
    orphan_hold_distance_m: float = Field(
        default=20.0,
        ge=0,
        description="Drones this close (horizontally) to an airborne orphan's last position hold "
        "after orphan_hold_after_s, metres (0: never).",
    )
    health_file_path: Path | None = Field(
        default=None,
        description="Health file the loop refreshes (default: $MAPOF_HEALTH_FILE or /run/...).",
    )
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field(
        default="INFO", description="Log level."
    )

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        """Environment variables override the YAML file (passed as init values)."""
        return (env_settings, init_settings)

    @field_validator("uav_id")
    @classmethod
    def _not_reserved(cls, uav_id: str) -> str:
        from peers.keys import RESERVED_UAV_IDS

        if uav_id in RESERVED_UAV_IDS:
            raise ValueError(f"{uav_id!r} is reserved (the GCS's key space); pick another id")
        return uav_id

    @property
    def fleet_speed_m_s(self) -> float:
        """The fleet's maximum speed used to grow stale peers, m/s."""
        return self.fleet_max_speed_m_s or self.control.max_speed_m_s

    @property
    def post_loss_travel_m(self) -> float:
        """How far a hovering peer can move after its service dies, m (the orphan radius bound).

        Velocity mode: the last velocity until GUID_TIMEOUT, then the stop; position/goto mode:
        at most one look-ahead to its last target, then the stop. The sum bounds either. The stop
        is the calibrated copter model's (``v·τ_stop + v²/(2a)``: the jerk-limited ramps add
        ``v·τ_stop``; on SITL the velocity-mode kill flew 3.5-3.75 m at 2 m/s, the model 3.59 m).
        """
        if self.peer_post_loss_travel_m is not None:
            return self.peer_post_loss_travel_m
        speed = self.fleet_speed_m_s
        accel = self.control.max_accel_m_s2
        run_s = self.failsafe.guided_timeout_s + self.control.position_lookahead_s
        stop_lag_s = _model_response_lag_s(accel, self.control.max_jerk_m_s3, speed)
        return speed * (run_s + stop_lag_s) + speed * speed / (2.0 * accel)

    @model_validator(mode="after")
    def _check_speed_bound(self) -> Self:
        problem = speed_bound_problem(self)
        if problem is not None:
            raise ValueError(problem)
        return self


def latency_budget_s(config: ServiceConfig) -> float:
    """L: worst-case age of what the law acts on: one tick + telemetry age + peer staleness, s."""
    return 1.0 / config.control.rate_hz + config.fcu.telemetry_max_age_s + config.peer_stale_after_s


def acting_distance_m(config: ServiceConfig) -> float:
    """D_act: the distance at which the configured law starts to act, m.

    ``mapof``: r_d. ``mapof_plus``: where it acts on a head-on peer at ``control.max_speed_m_s``
    (``core.law_plus.acting_distance_m``: separation + margins + 2·v·horizon_s); static
    obstacles are known in advance and routed around, so the peer's distance is the binding one.
    """
    if config.control_law == "mapof_plus":
        return plus_acting_distance_m(
            config.mapof, config.mapof_plus, config.control.max_speed_m_s
        )
    return config.mapof.r_d


@functools.lru_cache(maxsize=512)
def _model_response_lag_s(accel_m_s2: float, jerk_m_s3: float, speed_m_s: float) -> float:
    # The calibrated copter model flies a stop (~80 ms of arithmetic): cached per value set.
    limits = copter.CopterLimits(accel_limit_m_s2=accel_m_s2, jerk_limit_m_s3=jerk_m_s3)
    return copter.response_lag_s(limits, speed_m_s=speed_m_s)


def response_lag_s(
    config: ServiceConfig, *, accel_m_s2: float | None = None, jerk_m_s3: float | None = None
) -> float:
    """τ: how late the configured vehicle follows a new setpoint, s.

    ``fcu.kind = mavsdk``: the larger of the calibrated copter model's lag at
    ``control.max_speed_m_s`` (``core.copter.response_lag_s``: the jerk-limited shaping's
    stopping distance beyond ``v²/(2a)``) and the lag measured on SITL behind the service's
    setpoints (``core.speed_bound.velocity_response_lag_s``, 1.0 s at the defaults) — for the
    config's acceleration/jerk limits or the FCU's when given. ``simulated``: the paper's
    second-order model, whose velocity follows a setpoint with the time constant
    ``mass_kg / k_d``.
    """
    if config.fcu.kind == "simulated":
        return config.simulated.mass_kg / config.simulated.k_d
    accel = config.control.max_accel_m_s2 if accel_m_s2 is None else accel_m_s2
    jerk = config.control.max_jerk_m_s3 if jerk_m_s3 is None else jerk_m_s3
    model = _model_response_lag_s(accel, jerk, config.control.max_speed_m_s)
    return max(model, velocity_response_lag_s(accel, jerk))


def speed_bound_terms(
    config: ServiceConfig, *, accel_m_s2: float | None = None, jerk_m_s3: float | None = None
) -> SpeedBoundTerms:
    """The speed bound's terms for ``config``; ``accel_m_s2``/``jerk_m_s3`` = the FCU's values."""
    accel = config.control.max_accel_m_s2 if accel_m_s2 is None else accel_m_s2
    return SpeedBoundTerms(
        latency_s=latency_budget_s(config),
        response_lag_s=response_lag_s(config, accel_m_s2=accel, jerk_m_s3=jerk_m_s3),
        accel_m_s2=accel,
        acting_distance_m=acting_distance_m(config),
        security_radius_m=config.mapof.r_m,
    )


def largest_safe_speed_m_s(config: ServiceConfig) -> float:
    """The largest ``control.max_speed_m_s`` this config accepts, m/s."""
    return speed_bound_terms(config).largest_safe_speed_m_s


def describe_speed_bound(terms: SpeedBoundTerms) -> str:
    """The bound with its terms, one line: ``2·v·(L+τ) + v²/a ≤ D_act − r_m with L … ``."""
    return (
        f"2·v·(L + τ) + v²/a ≤ D_act − r_m with L = {terms.latency_s:.2f} s, "
        f"τ = {terms.response_lag_s:.2f} s, a = {terms.accel_m_s2:.2f} m/s², "
        f"D_act = {terms.acting_distance_m:.2f} m, r_m = {terms.security_radius_m:.2f} m"
    )


def speed_bound_problem(
    config: ServiceConfig,
    *,
    accel_m_s2: float | None = None,
    jerk_m_s3: float | None = None,
    source: str = "the config",
) -> str | None:
    """Why ``control.max_speed_m_s`` is too fast for the bound (``None`` when it fits).

    ``accel_m_s2``/``jerk_m_s3``: the limits read from the FCU (``source`` names where they
    came from in the message); default the config's own.
    """
    terms = speed_bound_terms(config, accel_m_s2=accel_m_s2, jerk_m_s3=jerk_m_s3)
    limit = terms.largest_safe_speed_m_s
    speed = config.control.max_speed_m_s
    if speed <= limit + 1e-9:
        return None
    return (
        f"control.max_speed_m_s = {speed} m/s is above the speed bound's limit of "
        f"{limit:.2f} m/s for {source}: {describe_speed_bound(terms)} "
        "(see docs/service.md, speed bound)"
    )


def original_params_path(config: ServiceConfig) -> Path | None:
    """Where the FCU's original parameter values are persisted (``None`` = memory only).

    ``fcu.original_params_path`` when set, else ``fcu-params-<system_id>.json`` in the state
    directory that holds ``signing.counter_store_path``.
    """
    if config.fcu.original_params_path is not None:
        return config.fcu.original_params_path
    counters = config.signing.counter_store_path
    if counters is None:
        return None
    return counters.parent / f"fcu-params-{config.fcu.system_id}.json"


def make_peer_table(config: ServiceConfig) -> PeerTable:
    """The drone's peer table, with the config's timings, fleet speed and orphan bound."""
    from peers.peer_table import PeerTable

    return PeerTable(
        config.fleet,
        config.uav_id,
        stale_after_s=config.peer_stale_after_s,
        forget_after_s=config.peer_forget_after_s,
        fleet_max_speed_m_s=config.fleet_speed_m_s,
        post_loss_travel_m=config.post_loss_travel_m,
    )


def plus_params(config: ServiceConfig) -> MapofPlusParams:
    """``config.mapof_plus`` matched to the vehicle (speed, acceleration, response lag).

    The control section's speed and acceleration limits; a filter lag of at least the vehicle's
    response lag τ (``response_lag_s``) plus one tick.
    """
    lag = max(
        config.mapof_plus.response_lag_s, response_lag_s(config) + 1.0 / config.control.rate_hz
    )
    return config.mapof_plus.model_copy(
        update={
            "max_speed_m_s": config.control.max_speed_m_s,
            "accel_limit_m_s2": config.control.max_accel_m_s2,
            "response_lag_s": lag,
        }
    )


class ConfigFileError(ValueError):
    """The config file cannot be read or is not a YAML mapping."""


def read_config_mapping(path: Path) -> dict[str, Any]:
    """Read ``path`` as YAML and return its top-level mapping (an empty file is ``{}``)."""
    try:
        return read_yaml_mapping(path, empty_ok=True)
    except InputFileError as exc:
        raise ConfigFileError(f"config file {exc}") from exc


def load_config(path: Path) -> ServiceConfig:
    """Load and validate ``path``; environment variables ``MAPOF_*`` override its values.

    Raises ``ConfigFileError`` for an unreadable file and ``pydantic.ValidationError`` for bad
    values (each error carries its field path and input).
    """
    return ServiceConfig(**read_config_mapping(path))

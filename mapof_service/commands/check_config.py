"""``mapof-service check-config FILE``: validate a config; every error with its path and value."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pydantic import ValidationError

    from mapof_service.config import ServiceConfig

HELP = "Validate a service config: print every error (field path, value) or a summary."


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument("file", type=Path, help="service YAML config")


def format_errors(path: Path, error: ValidationError) -> str:
    """One line per error: ``FILE: field.path: message (value: ...)``."""
    from mapof_service.validation import describe_validation_error

    return describe_validation_error(error, str(path))


def summary(config: ServiceConfig) -> str:
    """A short human summary of a valid config."""
    from mapof_service.config import describe_speed_bound, speed_bound_terms

    goal = config.goal
    goal_text = "none (from the start command)"
    if goal is not None:
        goal_text = (f"({goal.x_m}, {goal.y_m}) m" if goal.is_local
                     else f"({goal.lat_deg}, {goal.lon_deg}) deg")
    c, f = config.control, config.failsafe
    bound = speed_bound_terms(config)
    return "\n".join([
        f"ok: {config.fleet}/{config.uav_id}, fcu {config.fcu.kind} {config.fcu.url}",
        f"  origin ({config.origin.lat_deg}, {config.origin.lon_deg}), "
        f"altitude {config.flight.altitude_m} m, goal {goal_text}, "
        f"{len(config.obstacles)} static obstacle(s)",
        f"  law {_law_text(config)}",
        f"  mapof r_m {config.mapof.r_m} m, r_d {config.mapof.r_d} m; control {c.rate_hz:g} Hz, "
        f"output {c.output_mode}, max speed {c.max_speed_m_s} m/s",
        f"  speed bound: {describe_speed_bound(bound)}",
        f"    largest safe speed {bound.largest_safe_speed_m_s:.2f} m/s (peer "
        f"{bound.peer_limit_m_s:.2f}, static obstacle {bound.static_limit_m_s:.2f}); at "
        f"{c.max_speed_m_s} m/s two drones close {bound.peer_closing_m(c.max_speed_m_s):.2f} m "
        f"of the {bound.margin_m:.2f} m; {_bound_source(config)}",
        f"  failsafes: gcs lost {f.gcs_lost_action} after {f.gcs_lost_grace_s} s, stuck "
        f"{f.stuck_time_s} s, geofence {f.geofence_max_distance_m} m/{f.geofence_max_altitude_m} "
        f"m → {f.geofence_action}, battery ≤{f.low_battery_percent} % → rtl, shutdown "
        f"{f.shutdown_action}, RTL altitude {f.rtl_altitude_effective_m} m",
        f"  zenoh {config.zenoh.mode}, listen {config.zenoh.listen_endpoints}, connect "
        f"{config.zenoh.connect_endpoints} ({_transport(config)}); signing "
        f"{'OFF (insecure)' if config.signing.insecure else 'on'}",
    ])


def _transport(config: ServiceConfig) -> str:
    """How the fleet bus is protected, in a few words."""
    zenoh = config.zenoh
    parts = []
    if zenoh.tls is not None:
        parts.append("mTLS" if zenoh.tls.enable_mtls else "TLS")
    if zenoh.usrpwd is not None:
        parts.append("usrpwd")
    if zenoh.acl_file_path is not None or "access_control" in zenoh.overrides:
        parts.append("ACL")
    if zenoh.insecure:
        parts.append("INSECURE plain links allowed")
    return " + ".join(parts) or "loopback/plain"


def _bound_source(config: ServiceConfig) -> str:
    if config.fcu.kind == "simulated":
        return "τ = mass_kg / k_d of the in-process model"
    c = config.control
    verb = "set, then read back" if c.set_autopilot_limits else "read"
    return (
        f"τ from ArduCopter's accel {c.max_accel_m_s2:g} m/s² and jerk {c.max_jerk_m_s3:g} m/s³; "
        f"at run the FCU's limits are {verb} and a slower FCU is refused"
    )


def _law_text(config: ServiceConfig) -> str:
    """The chosen law; for mapof_plus its switched-on features and the distance it acts at."""
    if config.control_law != "mapof_plus":
        return f"{config.control_law} (the paper's law)"
    from mapof_service.config import plus_params
    from mapof_service.core.law_plus import FEATURES, acting_distance_m

    plus = plus_params(config)
    features = [name for name in FEATURES if getattr(plus, name)]
    acting = acting_distance_m(config.mapof, plus, plus.max_speed_m_s)
    return (
        f"mapof_plus ({', '.join(features) or 'every feature off'}; acts on a head-on peer "
        f"from {acting:.1f} m at {plus.max_speed_m_s:g} m/s)"
    )


def run(args: argparse.Namespace) -> int:
    """Exit 0 with a summary (and notes), 2 with every error (the checks ``run`` makes)."""
    import sys

    from mapof_service.preflight import load_checked_config

    checked = load_checked_config(args.file)
    if checked.config is None:
        print(checked.errors, file=sys.stderr)
        return 2
    print(summary(checked.config))
    for note in checked.notes:
        print(f"  note: {note}")
    return 0

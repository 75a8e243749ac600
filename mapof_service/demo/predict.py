"""What the demo's services would do, predicted by core/fleet_sim with the services' own law use.

``core.fleet_sim`` on its own flies the law with the simulator's parameters (a lag matched to the
model, point drones). The services fly it differently: ``config.plus_params`` (the filter lag
``max(0.45 s, τ + one tick)``, 1.05 s on the demo's MAVSDK copters), their own radius added to
every static obstacle and both radii to every peer (``control.vehicle_radius_m``), 20 Hz, and a
stuck detector (``failsafe.stuck_time_s``). ``predict_demo`` runs the fleet simulation with
exactly those, so a scenario can be judged before it flies — issue 10's 4-drone demo arrived in
the plain simulation but had a drone held as stuck on the real stack; with the services'
parameters the simulation shows the same ~20 s wait (``DroneRun.longest_no_progress_s``).
"""

from __future__ import annotations

from dataclasses import dataclass

from mapof_service.config import ServiceConfig, plus_params
from mapof_service.core import copter
from mapof_service.core.dynamics import SecondOrderParams
from mapof_service.core.fleet_sim import FleetDrone, FleetResult, simulate_fleet
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.demo.scenario import FleetScenario

#: Time step of the prediction, s.
PREDICTION_STEP_S = 0.01


@dataclass(frozen=True, slots=True)
class Prediction:
    """The fleet simulation and the service config it was parameterised from."""

    result: FleetResult
    config: ServiceConfig
    """The first drone's service config as the demo would write it (law-relevant parts)."""

    def held_as_stuck(self) -> list[str]:
        """The drones the services' stuck detector would have held."""
        limit = self.config.failsafe.stuck_time_s
        crowd = self.config.failsafe.stuck_crowd_time_s
        return [
            run.drone.uav_id
            for run in self.result.runs
            if run.longest_stall_s > limit or run.longest_no_progress_s > crowd
        ]


def service_config(scenario: FleetScenario, output_mode: str = "velocity") -> ServiceConfig:
    """The law-relevant part of the config the demo writes for its services (fleet.py)."""
    spec = scenario.drones[0]
    data = {
        "uav_id": spec.uav_id,
        "fleet": scenario.fleet,
        "fcu": {"kind": "mavsdk", "url": "udpin://127.0.0.1:14540", "telemetry_max_age_s": 0.25},
        "origin": scenario.origin.model_dump(),
        "mapof": scenario.mapof.model_dump(),
        "control_law": scenario.control_law,
        "control": {"output_mode": output_mode, "max_speed_m_s": scenario.max_speed_m_s},
        "signing": {"gcs_public_key_path": "gcs.pub.pem", "counter_store_path": "counter.json"},
        "recorder": {"enabled": False},
        "peer_stale_after_s": 0.2,
    }
    if scenario.mapof_plus is not None:
        data["mapof_plus"] = scenario.mapof_plus.model_dump()
    return ServiceConfig.model_validate(data)


def predict_demo(scenario: FleetScenario, config: ServiceConfig | None = None) -> Prediction:
    """Fly ``scenario`` in core/fleet_sim the way the demo's services fly the law.

    The calibrated copter model (the demo's simulators) at the scenario's speed, the law every
    ``1 / rate_hz``, the services' ``plus_params``, radii and the stuck detector's threshold.
    """
    config = config or service_config(scenario)
    own = config.control.vehicle_radius_m
    speed = scenario.max_speed_m_s
    dynamics = SecondOrderParams(
        mass_kg=0.619, k_d=config.control.k_d, dt_s=PREDICTION_STEP_S,
        t_max_s=scenario.time_limit_s, arrival_tolerance_m=config.flight.arrival_tolerance_m,
        max_speed_m_s=speed,
    )
    statics = [Obstacle(o.x_m, o.y_m, o.radius_m + own) for o in scenario.obstacles]
    drones = [
        FleetDrone(Vec2(*d.start), Vec2(*d.goal), d.uav_id, 2.0 * own) for d in scenario.drones
    ]
    result = simulate_fleet(
        drones, statics, scenario.mapof, dynamics,
        law="mapof_plus" if scenario.control_law == "mapof_plus" else "mapof",
        plus=plus_params(config),
        vehicle="copter",
        # The built-in simulator's model (ArduCopter's defaults); the speed is the services'.
        copter_limits=copter.CopterLimits(speed_limit_m_s=speed),
        control_period_s=1.0 / config.control.rate_hz,
        record_interval_s=0.1,
        stuck_min_progress_m=config.failsafe.stuck_min_progress_m,
    )
    return Prediction(result, config)

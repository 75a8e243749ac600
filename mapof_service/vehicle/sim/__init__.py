"""An ArduCopter-like MAVLink vehicle simulator that the real ``mavsdk`` library can fly.

``CopterSimulator(SimulatorConfig(...))`` speaks MAVLink 2 on a loopback UDP port the way
ArduCopter 4.6/4.7 does (heartbeat, health, telemetry, parameters, commands, GUIDED targets,
RTL, LAND, auto-disarm) and flies a speed- and acceleration-limited position controller from
:mod:`mapof_service.core.copter`. See docs/simulator.md.
"""

from mapof_service.vehicle.sim.autopilot import CopterMode, GuidedTarget, SimulatedAutopilot
from mapof_service.vehicle.sim.config import SimulatorConfig
from mapof_service.vehicle.sim.simulator import CopterSimulator, SimulatorSnapshot

__all__ = [
    "CopterMode",
    "CopterSimulator",
    "GuidedTarget",
    "SimulatedAutopilot",
    "SimulatorConfig",
    "SimulatorSnapshot",
]

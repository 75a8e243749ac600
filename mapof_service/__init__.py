"""mapof-service: MAPOF collision avoidance for ArduPilot drones.

Layers, innermost first (dependencies point inward):

- ``mapof_service.core``: the MAPOF law, geometry, dynamics and shortest paths. Pure functions on
  plain floats; imports nothing from MAVSDK, Zenoh or the rest of the package.
- ``mapof_service.vehicle``: the ``Vehicle`` protocol, its MAVSDK implementation, simulated
  vehicles and the ArduCopter-like MAVLink simulator.
- ``peers`` (top-level package): everything that crosses the network over Zenoh.
- ``mapof_service.mission``: the asyncio service that wires the core, a vehicle and the bus.
"""

__version__ = "0.1.0"

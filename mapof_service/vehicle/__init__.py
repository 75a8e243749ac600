"""Vehicle adapters: the ``Vehicle`` protocol, MAVSDK, simulated vehicles, the MAVLink simulator."""

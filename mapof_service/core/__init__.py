"""The pure, I/O-free core: MAPOF law, geometry, dynamics, shortest path.

Nothing in this package performs I/O or imports MAVSDK, Zenoh, or any other part of
``mapof_service``; everything is plain floats in a local east/north frame in metres.
"""

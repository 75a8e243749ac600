"""Everything that crosses the network: Zenoh wire models, key expressions, bus, peer table.

Modules (dependencies point from the bottom of this list to the top):

- :mod:`peers.wire` -- pydantic wire models (``UavState``, ``MissionCommand``, ``CommandAck``,
  ``ObstacleMap``) and the service's ``MissionState`` enum. Contract: docs/wire-protocol.md.
- :mod:`peers.keys` -- the one module that builds and parses key expressions.
- :mod:`peers.peer_table` -- ``PeerTable``: latest state per peer, staleness, loss (pure, no I/O).
- :mod:`peers.signing` -- Ed25519 signing/verification and the persisted replay high-water mark.
- :mod:`peers.config` -- ``ZenohConfig`` (JSON5 file + overrides -> ``zenoh.Config``) and
  ``SigningConfig``.
- :mod:`peers.session` -- bounded session open/close and the drop-oldest callback->loop inbox.
- :mod:`peers.bus` -- ``FleetBus``: the drone side (publish state, peers, presence, commands).
- :mod:`peers.gcs` -- ``GcsClient`` and the ``mapof-gcs`` command line.
- :mod:`peers.certs` -- fleet CA, node certificates, signing key, usrpwd and ACL generation.
- :mod:`peers.testing` -- loopback helpers for tests (``free_tcp_port``,
  ``loopback_zenoh_config``, ``make_state``) and a fake drone (``TestDrone``,
  ``python -m peers.testing drone``).

Typical drone use (inside the asyncio main; the bus owns its tasks and closes in bounded time)::

    table = PeerTable(fleet, uav_id, stale_after_s=0.5, forget_after_s=10.0)
    async with FleetBus(zenoh_cfg, fleet=fleet, uav_id=uav_id, signing=signing_cfg,
                        command_handler=on_command, peer_table=table,
                        wall_clock=gps_time_or_system_time) as bus:
        while running:
            bus.publish_state(state)                     # non-blocking
            peers = table.entries(time.monotonic())      # stale peers have grown radii
            if bus.gcs_present is False: ...             # GCS lost (None: never seen)
"""

"""Everything that crosses the network: Zenoh wire models, key expressions, bus, peer table."""

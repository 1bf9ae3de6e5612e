"""Device protocols, drivers and simulators (no Qt)."""

"""Client side: rendering visual action plans (and, later, the Zenoh client)."""

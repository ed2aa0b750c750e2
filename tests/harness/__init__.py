"""Test harness that is not shipped in the wheel: the MAVSDK vehicle (needs the test extra's
``mavsdk``), the sitl_fixtures recorder, the event-driven CLI runner and the hostile-link
relay (``hostile_relay``: loss, junk, floods, spoofers)."""

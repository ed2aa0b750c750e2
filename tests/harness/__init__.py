"""Test harness that is not shipped in the wheel: the MAVSDK vehicle (needs the test extra's
``mavsdk``), the sitl_fixtures recorder and the event-driven CLI runner."""

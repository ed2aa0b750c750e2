"""A lossy relay in front of a vehicle's port, as the loopback tests put one."""

from __future__ import annotations

from conftest import free_port
from stealthplan.vehicle import LossyRelay, parse_script


def lossy_relay(port: int, loss: float, seed: int) -> tuple[LossyRelay, int]:
    """A started relay to ``port`` that drops ``loss`` each way, duplicates and reorders 5 %
    (seeded), and the port a ground station then connects to."""
    lport = free_port()
    relay = LossyRelay(lport, ("127.0.0.1", port), parse_script(
        {"seed": seed, "link": {"drop": loss, "duplicate": 0.05, "reorder": 0.05}})).start()
    return relay, lport

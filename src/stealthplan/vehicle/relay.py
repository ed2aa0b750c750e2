"""A lossy UDP relay: put it between a ground station and any MAVLink vehicle (the fake one,
a SITL, a vehicle none of us wrote) to apply a fault script's link faults to real traffic.

The ground station talks to ``127.0.0.1:listen_port`` (``udpout:``); the relay forwards each
datagram to the vehicle's UDP address (a ``udpin:`` vehicle) and the vehicle's answers back,
dropping / duplicating / delaying / reordering per direction, seeded.
"""

from __future__ import annotations

import random
import select
import socket
import threading
import time
from typing import Self

from .faults import FaultScript, FaultyPipe


class UdpForwarder:
    """Two-socket UDP forwarder on a background thread: the ground station talks to
    ``host:listen_port``, datagrams go on to ``vehicle_addr`` and the answers come back.
    Subclasses decide what happens to each datagram (``_from_gcs`` / ``_from_vehicle``)."""

    poll_s = 0.005

    def __init__(self, listen_port: int, vehicle_addr: tuple[str, int], *,
                 host: str = "127.0.0.1") -> None:
        self.vehicle_addr = vehicle_addr
        self.gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_sock.bind((host, listen_port))
        self.veh_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.veh_sock.bind((host, 0))
        self.gcs_addr: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Self:
        self._thread = threading.Thread(target=self._run, name=type(self).__name__,
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.gcs_sock.close()
        self.veh_sock.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def to_vehicle(self, data: bytes) -> None:
        self.veh_sock.sendto(data, self.vehicle_addr)

    def to_gcs(self, data: bytes) -> None:
        if self.gcs_addr is not None:
            self.gcs_sock.sendto(data, self.gcs_addr)

    def _from_gcs(self, data: bytes, now: float) -> None:
        self.to_vehicle(data)

    def _from_vehicle(self, data: bytes, now: float) -> None:
        self.to_gcs(data)

    def _tick(self, now: float, idle: bool) -> None:
        """Called after every poll (``idle``: nothing arrived)."""

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.gcs_sock, self.veh_sock], [], [], self.poll_s)
            now = time.monotonic()
            for s in ready:
                data, addr = s.recvfrom(65536)
                if s is self.gcs_sock:
                    self.gcs_addr = addr
                    self._from_gcs(data, now)
                else:
                    self._from_vehicle(data, now)
            self._tick(now, not ready)


class LossyRelay(UdpForwarder):
    """Datagram relay with the ``to_vehicle`` / ``from_vehicle`` faults of ``script``."""

    def __init__(self, listen_port: int, vehicle_addr: tuple[str, int], script: FaultScript,
                 *, host: str = "127.0.0.1") -> None:
        super().__init__(listen_port, vehicle_addr, host=host)
        rng = random.Random(script.seed)
        self.up = FaultyPipe(script.to_vehicle, rng)
        self.down = FaultyPipe(script.from_vehicle, rng)

    def _from_gcs(self, data: bytes, now: float) -> None:
        self.up.push(data, now)

    def _from_vehicle(self, data: bytes, now: float) -> None:
        self.down.push(data, now)

    def _tick(self, now: float, idle: bool) -> None:
        if idle:
            self.up.flush_held(now)
            self.down.flush_held(now)
        for data in self.up.pop_ready(now):
            self.to_vehicle(data)
        for data in self.down.pop_ready(now):
            self.to_gcs(data)

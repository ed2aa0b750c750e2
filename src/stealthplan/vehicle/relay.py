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

from .faults import FaultScript, FaultyPipe


class LossyRelay:
    """Datagram relay with the ``to_vehicle`` / ``from_vehicle`` faults of ``script``."""

    def __init__(self, listen_port: int, vehicle_addr: tuple[str, int], script: FaultScript,
                 *, host: str = "127.0.0.1") -> None:
        self.vehicle_addr = vehicle_addr
        rng = random.Random(script.seed)
        self.up = FaultyPipe(script.to_vehicle, rng)
        self.down = FaultyPipe(script.from_vehicle, rng)
        self.gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_sock.bind((host, listen_port))
        self.veh_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.veh_sock.bind((host, 0))
        self.gcs_addr: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> LossyRelay:
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.gcs_sock.close()
        self.veh_sock.close()

    def __enter__(self) -> LossyRelay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.gcs_sock, self.veh_sock], [], [], 0.005)
            now = time.monotonic()
            for s in ready:
                data, addr = s.recvfrom(65536)
                if s is self.gcs_sock:
                    self.gcs_addr = addr
                    self.up.push(data, now)
                else:
                    self.down.push(data, now)
            if not ready:
                self.up.flush_held(now)
                self.down.flush_held(now)
            for data in self.up.pop_ready(now):
                self.veh_sock.sendto(data, self.vehicle_addr)
            for data in self.down.pop_ready(now):
                if self.gcs_addr is not None:
                    self.gcs_sock.sendto(data, self.gcs_addr)

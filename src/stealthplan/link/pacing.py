"""What the vehicle does, per autopilot and as measured on the link: how long it waits
before it re-requests an item it asked for (its own timer), and how it serves downloads.

An upload is paced by the vehicle: when an item or the vehicle's next request is lost,
whoever's timer runs out first resends. The ground station resends after its RTO (a few
round trips), but after the last item it cannot tell a lost MISSION_ACK (the vehicle is
done and, like MAVSDK, may ignore a repeated item) from a lost item (the vehicle will ask
again when its timer runs out). Silence for 1.5 x the vehicle's timer, with our resends in
it, tells them apart, so that is how long we wait before reading back.

Known timers (s): ArduPilot's MissionItemProtocol re-requests after 1 s (our fake vehicle
does the same); PX4 after 0.25 s (``mavlink_mission.h``,
``MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT = 250000`` us, which ``send()`` in
``mavlink_mission.cpp`` applies since its last message; older PX4s had 500000: their first
silence is then too short, and costs a read-back); MAVSDK's MissionRawServer (a generic
autopilot) after 0.5 s, measured (5 requests, then it gives up). Others: the devguide's
1.5 s until a re-request is seen.
Every re-request seen on the link (the same item asked for again) refines the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..mavlink import mavlink
from .rtt import FLOOR_S

#: The vehicle's re-request timer by MAV_AUTOPILOT (s).
REREQUEST_S = {
    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: 1.0,
    mavlink.MAV_AUTOPILOT_PX4: 0.25,
    mavlink.MAV_AUTOPILOT_GENERIC: 0.5,
}
#: Autopilots that answer any download request on its own (ArduPilot). Others may keep a
#: pointer (MAVSDK answers only up to one past the last item asked for, and an item at most
#: 5 times): their requests are resent no sooner than ``CAREFUL_REQUEST_FLOOR_S`` (a resend
#: before a late answer could arrive costs MAVSDK one of its 5), and a stuck download walks
#: back (``download.walk_back``) or forward from where an unasked earlier item shows the
#: pointer to be. 50 ms is 2.5-8 round trips at 6-20 ms: with it 73 items at 20 % loss each
#: way took a median of 8.2-10.6 s over 3 x 10 seeded uploads (all exact), 11-13 s with 100 ms.
STATELESS_DOWNLOADS = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}
CAREFUL_REQUEST_FLOOR_S = 0.05
#: Autopilots with a pointer that answer a repeated request for the item they last sent
#: as often as it comes (PX4: ``mavlink_mission.cpp`` ``handle_mission_request_both``,
#: ``wpr.seq == _transfer_seq - 1``, "again"): an early resend costs them one item's bytes,
#: so their requests are resent after ``EAGER_REQUEST_FLOOR_S``, not the careful floor.
REPEATS_ANSWERED = {mavlink.MAV_AUTOPILOT_PX4}
#: Autopilots that ignore an upload item they did not ask for without an answer (PX4:
#: ``handle_mission_item_both``, "Item sequence not expected, ignore item"): items may be
#: sent ahead of their requests (``upload.PX4_AHEAD``); ArduPilot NACKs them instead.
IGNORES_UNASKED_ITEMS = {mavlink.MAV_AUTOPILOT_PX4}
#: The shortest resend timeout (s) where a needless resend costs the vehicle only bytes: a
#: repeated download request (``REPEATS_ANSWERED``) or an item sent again ahead
#: (``IGNORES_UNASKED_ITEMS``); ``rtt.FLOOR_S`` otherwise.
EAGER_REQUEST_FLOOR_S = 0.01
#: Re-requests closer together than this are a duplicated packet, not the vehicle's timer.
MIN_TIMER_S = 0.2
#: How many vehicle timers of silence after the last item mean its ACK was lost.
SILENCE_FACTOR = 1.5


@dataclass
class VehicleTimer:
    """The vehicle's re-request timer: a prior from its autopilot, then the shortest
    interval between two requests for the same item seen on the link (a lost request can
    only make an interval longer)."""

    prior_s: float
    stateless_downloads: bool = False
    repeats_answered: bool = False
    ignores_unasked_items: bool = False
    measured_s: float | None = None
    seen: dict[tuple[int, int], float] = field(default_factory=dict)

    @classmethod
    def for_heartbeat(cls, heartbeat: Any, default_s: float) -> VehicleTimer:
        autopilot = getattr(heartbeat, "autopilot", None)
        return cls(prior_s=REREQUEST_S.get(autopilot, default_s),
                   stateless_downloads=autopilot in STATELESS_DOWNLOADS,
                   repeats_answered=autopilot in REPEATS_ANSWERED,
                   ignores_unasked_items=autopilot in IGNORES_UNASKED_ITEMS)

    @property
    def walks_pointer(self) -> bool:
        """A stuck download walks back to find the vehicle's pointer (MAVSDK): not for a
        stateless vehicle, nor for a PX4, which answers only the item at its pointer or
        the one before and aborts on any other (``handle_mission_request_both``)."""
        return not (self.stateless_downloads or self.repeats_answered)

    @property
    def request_floor_s(self) -> float:
        """Shortest resend timeout of a download request (s)."""
        if self.repeats_answered:
            return EAGER_REQUEST_FLOOR_S
        return FLOOR_S if self.stateless_downloads else CAREFUL_REQUEST_FLOOR_S

    @property
    def timer_s(self) -> float:
        return self.measured_s if self.measured_s is not None else self.prior_s

    def silence_s(self) -> float:
        """Silence after the last item that means its ACK was lost (s)."""
        return SILENCE_FACTOR * self.timer_s

    def request(self, mission_type: int, seq: int, now: float) -> None:
        """Note a request for ``seq`` at ``now``; a repeat measures the timer."""
        key = (mission_type, seq)
        before = self.seen.get(key)
        self.seen[key] = now
        if before is not None and now - before >= MIN_TIMER_S:
            dt = now - before
            self.measured_s = dt if self.measured_s is None else min(self.measured_s, dt)

    def new_transfer(self) -> None:
        self.seen.clear()

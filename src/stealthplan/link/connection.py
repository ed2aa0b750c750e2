"""One connection to one vehicle: the place links are opened (``connect``) and the one
place messages are received (``Link.recv_any``), with 1 Hz GCS heartbeats from a thread.

With a signing key (:mod:`stealthplan.signing`), the connection is signed before anything
is sent, and pymavlink's parser, with our signature check, turns every packet that is not
correctly signed and fresh into BAD_DATA, which ``Link._accept`` drops: the transfers never
see one. ``Link.signing`` holds the counters; ``explain`` names signing when it is why a
transfer failed.
"""

from __future__ import annotations

import contextlib
import io
import math
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..errors import LinkError
from ..mavlink import mavlink, mavutil
from .datagrams import ForeignFilter
from .pacing import VehicleTimer
from .rtt import RttEstimator
from .target import (
    Autopilot,
    autopilot_of,
    choose,
    describe_all,
    not_found,
    survey_s_default,
    wanted,
)

if TYPE_CHECKING:
    from ..mavlink.signing import SigningKey

#: MAVLink system id a ground station uses by convention.
GCS_SYSTEM_ID = 255

#: Messages that count only from the target's own component: the mission protocol, command
#: answers, FTP and the version that says whether FTP is served (a companion computer or a
#: camera on the vehicle's system id may run its own).
TARGET_COMPONENT_ONLY = frozenset({
    "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM",
    "MISSION_ITEM_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "COMMAND_ACK",
    "FILE_TRANSFER_PROTOCOL", "AUTOPILOT_VERSION",
})
#: Bound on the autopilots remembered (a spoofer may cycle through every id).
MAX_AUTOPILOTS_KEPT = 64
MAX_SURVEYED = 1024


#: The longest MAVLink 2 frame: 10 header, 255 payload, 2 CRC and 13 signature bytes.
RESYNC_BYTES = 280


@dataclass
class LinkStats:
    """Counters of one connection (mutable: updated as messages flow)."""

    sent: int = 0
    received: int = 0
    heartbeats_sent: int = 0
    reboots_seen: int = 0
    resyncs: int = 0


class Link:
    """A pymavlink connection to one vehicle, with 1 Hz GCS heartbeats from a thread.

    All sends go through one lock so the heartbeat thread and transfers never interleave a
    packet; only the caller's thread receives. ``rtt`` holds the round trips measured on
    this link (request to answer) and ``vehicle_timer`` the vehicle's re-request timer, both
    shared by every transfer over it.
    """

    def __init__(
        self,
        conn: Any,
        *,
        target_system: int,
        target_component: int,
        heartbeat_interval_s: float = 1.0,
    ) -> None:
        self.conn = conn
        self.target_system = target_system
        self.target_component = target_component
        self.stats = LinkStats()
        self.rtt = RttEstimator()
        self._vehicle_timer: VehicleTimer | None = None
        self.vehicle_heartbeat: Any = None
        #: The connection's :class:`stealthplan.signing.Signing`, None on an unsigned link.
        self.signing: Any = None
        #: Whether the vehicle's heartbeat came signed (a vehicle that ignores unsigned input).
        self.vehicle_signs = False
        #: Every autopilot heard on this link by (system, component), the target among them.
        self.autopilots: dict[tuple[int, int], Autopilot] = {}
        self._foreign_parsed = 0
        # another system's single-frame UDP datagrams are dropped before parsing
        self._datagrams = (ForeignFilter(conn, lambda: self.target_system)
                           if ForeignFilter.applies(conn) else None)
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._boot_ms: int | None = None
        self._hb_interval_s = heartbeat_interval_s
        self._hb_thread: threading.Thread | None = None
        if heartbeat_interval_s > 0:
            self._hb_thread = threading.Thread(
                target=self._heartbeat_loop, name="gcs-heartbeat", daemon=True
            )
            self._hb_thread.start()

    @property
    def foreign(self) -> int:
        """Messages from other systems (or other components, for the mission protocol) set
        aside: by ``recv`` after parsing, or as datagrams before it."""
        dropped = self._datagrams.dropped if self._datagrams is not None else 0
        return self._foreign_parsed + dropped

    @property
    def source_system(self) -> int:
        return int(self.conn.mav.srcSystem)

    @property
    def source_component(self) -> int:
        return int(self.conn.mav.srcComponent)

    def vehicle_timer(self, default_s: float) -> VehicleTimer:
        """The vehicle's re-request timer (prior from its heartbeat's autopilot, else
        ``default_s``; refined by what transfers see)."""
        if self._vehicle_timer is None:
            self._vehicle_timer = VehicleTimer.for_heartbeat(self.vehicle_heartbeat, default_s)
        return self._vehicle_timer

    # ------------------------------------------------------------------ sending

    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.send_heartbeat()
            except OSError:
                pass  # the peer is not there yet (udpin before the first packet, tcp reconnect)
            self._stop.wait(self._hb_interval_s)

    def send_heartbeat(self) -> None:
        with self._send_lock:
            self.conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE,
            )
            self.stats.heartbeats_sent += 1

    def send(self, name: str, *args: Any) -> None:
        """Send message ``name`` (e.g. 'mission_count') with ``args`` after the target ids."""
        encode = getattr(self.conn.mav, f"{name}_encode")
        self.send_raw(encode(self.target_system, self.target_component, *args))

    def send_raw(self, msg: Any) -> None:
        with self._send_lock:
            self.conn.mav.send(msg)
            self.stats.sent += 1

    def resync(self) -> None:
        """Send :data:`RESYNC_BYTES` zero bytes: they complete whatever frame the vehicle's
        parser believes it is in, and are skipped by one that is not.

        A MAVLink parser knows a frame's end only from the length byte after its start
        marker, across datagram boundaries (pymavlink's ``parse_char``, the C library's
        ``mavlink_frame_char_buffer`` alike). A stray 0xFD (a frame cut short on the way
        up, line noise) makes it read the next bytes as a frame of up to 280 bytes, and a
        ground station's 16-byte requests then vanish one after another until that many
        have arrived: 16 requests, longer than any retry budget. Called by ``transfer.run``
        when a request went unanswered twice in a row."""
        with self._send_lock:
            self.conn.write(bytes(RESYNC_BYTES))
            self.stats.resyncs += 1

    # ------------------------------------------------------------------ receiving

    def _accept(self, msg: Any) -> bool:
        """Whether a parsed message may be used at all (the hook for a signing check)."""
        return bool(msg.get_type() != "BAD_DATA")

    def recv_any(self, timeout_s: float) -> Any:
        """Next accepted message from any system within ``timeout_s``, or None."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(blocking=True, timeout=left)
            if msg is not None and self._accept(msg):
                return msg

    def recv(self, timeout_s: float) -> Any:
        """Next message from the target within ``timeout_s``, or None (:meth:`from_target`)."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            msg = self.recv_any(deadline - time.monotonic())
            if msg is None:
                return None
            if not self.from_target(msg):
                self._foreign_parsed += 1
                self._note_other(msg)
                continue
            self.stats.received += 1
            self._note_boot_time(msg)
            return msg

    def from_target(self, msg: Any) -> bool:
        """Whether ``msg`` comes from the target: its system, and for the mission protocol and
        command answers its component too. Whatever ids a message names as its own target,
        another system's MISSION_REQUEST, MISSION_ACK or MISSION_CURRENT never reaches a
        transfer. (Without signing anyone can still send as the target's ids.)"""
        if msg.get_srcSystem() != self.target_system:
            return False
        return (msg.get_type() not in TARGET_COMPONENT_ONLY
                or msg.get_srcComponent() == self.target_component)

    def _note_other(self, msg: Any) -> None:
        if msg.get_type() != "HEARTBEAT" or len(self.autopilots) >= MAX_AUTOPILOTS_KEPT:
            return
        ap = autopilot_of(msg, own_system=self.source_system)
        if ap is not None:
            self.autopilots.setdefault(ap.ids, ap)

    def others(self) -> list[Autopilot]:
        """The autopilots heard on this link that are not the target."""
        return [a for ids, a in sorted(self.autopilots.items())
                if ids != (self.target_system, self.target_component)]

    def is_for_us(self, msg: Any) -> bool:
        """Whether ``msg`` is addressed to this ground station (or broadcast)."""
        return getattr(msg, "target_system", 0) in (0, self.source_system)

    def _note_boot_time(self, msg: Any) -> None:
        """Count vehicle reboots: time since boot going backwards (by > 0.2 s, more than a
        delayed packet can explain)."""
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is None or msg.get_type() not in ("SYSTEM_TIME", "GLOBAL_POSITION_INT"):
            return
        if self._boot_ms is not None and boot_ms + 200 < self._boot_ms:
            self.stats.reboots_seen += 1
        self._boot_ms = int(boot_ms)

    # ------------------------------------------------------------------ lifecycle

    def explain(self, exc: LinkError) -> LinkError:
        """``exc`` with the signing diagnosis where signing explains the failure
        (:func:`stealthplan.signing.explain`), else ``exc`` itself."""
        from ..mavlink.signing import explain

        return explain(self, exc)

    def name_others(self, err: LinkError) -> LinkError:
        """``err`` (a timeout of the whole operation) with the other autopilots heard on this
        link named: a silent target on a link where others talk may be the wrong one.
        Called once, where an operation ends (``upload_mission``, ``download_mission``)."""
        others = self.others()
        if not others or err.result != "timeout":
            return err
        note = (f" (also on this link: {describe_all(others)}; the target was system "
                f"{self.target_system} component {self.target_component}: choose with "
                "--system N)")
        holds = getattr(err, "holds", None)
        if holds is not None:  # a TransferError: keep "failure; what it holds" apart
            rebuild: Any = type(err)
            named: LinkError = rebuild(f"{getattr(err, 'failure', err)}{note}", holds,
                                       result=err.result, stage=err.stage, seq=err.seq)
            return named
        return LinkError(f"{err}{note}", result=err.result, stage=err.stage, seq=err.seq)

    def close(self) -> None:
        self._stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        if self.signing is not None:
            self.signing.close()  # stores the last timestamp used
        try:
            self.conn.close()
        except OSError:
            pass

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_link(
    target: str | Link,
    *,
    connect_timeout_s: float,
    target_system: int | None,
    target_component: int | None,
    signing_key: SigningKey | None = None,
) -> tuple[Link, bool]:
    """``target`` as a Link: opened by ``connect`` from a connection string (then the
    second value is True: the caller closes it) or given already open."""
    if isinstance(target, Link):
        return target, False
    return connect(target, timeout_s=connect_timeout_s, target_system=target_system,
                   target_component=target_component, signing_key=signing_key), True


def connect(
    url: str,
    *,
    source_system: int = GCS_SYSTEM_ID,
    source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
    target_system: int | None = None,
    target_component: int | None = None,
    timeout_s: float = 10.0,
    baud: int = 57600,
    heartbeat_interval_s: float = 1.0,
    signing_key: SigningKey | None = None,
    survey_s: float | None = None,
) -> Link:
    """Open ``url`` (any pymavlink connection string) and choose the target autopilot.

    GCS heartbeats start at once (so a udpin vehicle learns our address). Every autopilot
    heard until ``survey_s`` after the first one (that matches the ids given) is a
    candidate (:mod:`.target`): exactly one is the target; several, with none named by
    ``target_system`` / ``target_component``, raise AmbiguousTargetError (exit 4) before
    anything but heartbeats was sent. With ``signing_key`` (a
    :class:`stealthplan.signing.SigningKey`) the link is signed before anything is sent,
    and a link on which every vehicle message fails the check fails naming signing.
    """
    # pymavlink prints "[Errno 111] Connection refused sleeping" on stdout before each retry
    # of a tcp: connection; the retries stay (a SITL may be starting), the noise goes
    # into the one error line
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter):
            conn = mavutil.mavlink_connection(
                url,
                source_system=source_system,
                source_component=source_component,
                baud=baud,
                autoreconnect=True,
            )
    except (OSError, ValueError) as exc:
        tries = chatter.getvalue().count("sleeping")
        again = f" (tried {tries + 1} times, 1 s apart)" if tries else ""
        raise LinkError(f"cannot open {url}: {exc}{again}", result="connect",
                        stage="connect") from exc
    signing = None
    if signing_key is not None:
        from ..mavlink.signing import apply_to

        try:
            signing = apply_to(conn, signing_key)
        except BaseException:
            conn.close()
            raise
    link = Link(conn, target_system=target_system or 0, target_component=target_component or 0,
                heartbeat_interval_s=heartbeat_interval_s)
    link.signing = signing
    try:
        _survey(link, url, timeout_s=timeout_s,
                survey_s=survey_s_default() if survey_s is None else survey_s,
                system=target_system, component=target_component)
    except BaseException:
        link.close()
        raise
    return link


def _survey(link: Link, url: str, *, timeout_s: float, survey_s: float,
            system: int | None, component: int | None) -> None:
    """Listen for the autopilots on the link and make the chosen one ``link``'s target
    (:mod:`.target`): ``survey_s`` after the first matching heartbeat, at most ``timeout_s``."""
    start = time.monotonic()
    deadline = start + timeout_s
    heard: dict[tuple[int, int], Autopilot] = {}
    beats: dict[tuple[int, int], Any] = {}
    survey_end = math.inf
    if system is not None and component is not None:
        survey_s = 0.0  # nothing left to choose
    while True:
        now = time.monotonic()
        if now >= min(deadline, survey_end):
            break
        msg = link.recv_any(min(deadline, survey_end) - now)
        if msg is None:
            continue
        ap = autopilot_of(msg, own_system=link.source_system)
        if ap is None:
            continue
        if ap.ids not in heard and len(heard) >= MAX_SURVEYED \
                and not wanted(ap, system, component):
            continue  # a spoofer cycling through ids: enough are named already
        heard[ap.ids] = ap
        beats[ap.ids] = msg
        if wanted(ap, system, component) and survey_end == math.inf:
            survey_end = time.monotonic() + survey_s
    chosen = choose(list(heard.values()), system=system, component=component, url=url)
    if chosen is None:  # (the message names what was heard: ``explain`` need not)
        raise link.explain(LinkError(
            not_found(list(heard.values()), system=system, component=component, url=url,
                      timeout_s=timeout_s),
            result="timeout", stage="connect",
        ))
    link.autopilots = dict(heard)
    msg = beats[chosen.ids]
    link.target_system, link.target_component = chosen.ids
    link.vehicle_heartbeat = msg
    link.vehicle_signs = bool(msg.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)

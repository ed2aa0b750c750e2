"""Ground-station side of the MAVLink mission protocol over any pymavlink connection.

The only module of the core that touches the network. Upload, download, verify, clear,
set-current and mission start for mission, fence and rally lists (SPEC sections 4 and 6),
following the MAVLink developer guide's mission protocol: the vehicle pulls items with
MISSION_REQUEST_INT (or legacy MISSION_REQUEST), every message that needs an answer is
resent after a timeout, at most ``retries`` times in a row, and an upload counts as done only
after MISSION_ACK ACCEPTED and, with ``verify``, a read-back that matches.
"""

from __future__ import annotations

import math
import os
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

# MISSION_* messages carry mission_type only in MAVLink 2; choose it before pymavlink loads.
os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from .errors import LinkError
from .mission import (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    Mission,
    MissionItem,
)

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pymavlink was imported before us
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("ardupilotmega")

mavlink: Any = mavutil.mavlink

# Devguide "Timeouts and Retries": 1500 ms default, 250 ms for mission items, 5 retries.
# We keep its timeouts but allow 10 retries in a row: with 20 % loss each way a request and
# its answer both arrive with p = 0.64, so 5 retries fail an item with p = 0.36**6 = 0.2 %
# (most 700-item transfers fail, tests/benchmarks/bench_upload.py), 10 with 1.3e-5. On a
# dead link that costs 2.75 s instead of 1.5 s per item.
DEFAULT_TIMEOUT_S = 1.5
DEFAULT_ITEM_TIMEOUT_S = 0.25
DEFAULT_RETRIES = 10

MAV_COMP_ID_MISSIONPLANNER = 190
MAV_TYPE_GCS = 6
MAV_CMD_MISSION_START = 300
MAV_CMD_DO_SET_MISSION_CURRENT = 224

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_OPERATION_CANCELLED = 15

MISSION_TYPE_NAMES = {
    MAV_MISSION_TYPE_MISSION: "mission",
    MAV_MISSION_TYPE_FENCE: "fence",
    MAV_MISSION_TYPE_RALLY: "rally",
}

# Frames that mean the same altitude reference, float and _INT variants (SPEC section 6).
_FRAME_CLASS = {
    MAV_FRAME_GLOBAL: MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT: MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: MAV_FRAME_GLOBAL_TERRAIN_ALT,
}

ALT_TOLERANCE_M = 0.01
LATLON_TOLERANCE_E7 = 1

Progress = Callable[[int, int], None]


class TransferError(LinkError):
    """A LinkError whose message is ``failure; holds``: what went wrong, then what the
    vehicle holds as far as known (kept apart so a read-back can replace the second)."""

    def __init__(self, failure: str, holds: str, *, result: str, stage: str,
                 seq: int | None = None) -> None:
        self.failure = failure
        self.holds = holds
        super().__init__(f"{failure}; {holds}" if holds else failure,
                         result=result, stage=stage, seq=seq)


def result_name(code: int) -> str:
    """MAV_MISSION_RESULT name of ``code`` (e.g. 'MAV_MISSION_NO_SPACE')."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {code}"


def mission_type_name(mission_type: int) -> str:
    return MISSION_TYPE_NAMES.get(mission_type, f"mission_type {mission_type}")


@dataclass
class LinkStats:
    """Counters of one connection (mutable: updated as messages flow)."""

    sent: int = 0
    received: int = 0
    heartbeats_sent: int = 0
    reboots_seen: int = 0


class Link:
    """A pymavlink connection to one vehicle, with 1 Hz GCS heartbeats from a thread.

    All sends go through one lock so the heartbeat thread and transfers never interleave a
    packet; only the caller's thread receives.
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
        self.vehicle_heartbeat: Any = None
        self.signing: Any = None  # a stealthplan.signing.Signing when the link is signed
        self.vehicle_signs = False  # its heartbeat came signed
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
    def source_system(self) -> int:
        return int(self.conn.mav.srcSystem)

    @property
    def source_component(self) -> int:
        return int(self.conn.mav.srcComponent)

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
                MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
            self.stats.heartbeats_sent += 1

    def send(self, name: str, *args: Any) -> None:
        """Send message ``name`` (e.g. 'mission_count') with ``args`` after the target ids."""
        encode = getattr(self.conn.mav, f"{name}_encode")
        msg = encode(self.target_system, self.target_component, *args)
        with self._send_lock:
            self.conn.mav.send(msg)
            self.stats.sent += 1

    def send_raw(self, msg: Any) -> None:
        with self._send_lock:
            self.conn.mav.send(msg)
            self.stats.sent += 1

    def recv(self, timeout_s: float) -> Any:
        """Next message from the target system within ``timeout_s``, or None."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(blocking=True, timeout=left)
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() != self.target_system:
                continue
            self.stats.received += 1
            self._note_boot_time(msg)
            return msg

    def _note_boot_time(self, msg: Any) -> None:
        """Count vehicle reboots: time since boot going backwards (by > 0.2 s, more than a
        delayed packet can explain)."""
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is None or msg.get_type() not in ("SYSTEM_TIME", "GLOBAL_POSITION_INT"):
            return
        if self._boot_ms is not None and boot_ms + 200 < self._boot_ms:
            self.stats.reboots_seen += 1
        self._boot_ms = int(boot_ms)

    def close(self) -> None:
        self._stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        if self.signing is not None:
            self.signing.close()
        try:
            self.conn.close()
        except OSError:
            pass

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def connect(
    url: str,
    *,
    source_system: int = 255,
    source_component: int = MAV_COMP_ID_MISSIONPLANNER,
    target_system: int | None = None,
    target_component: int | None = None,
    timeout_s: float = 10.0,
    baud: int = 57600,
    heartbeat_interval_s: float = 1.0,
    signing_key: Any = None,
) -> Link:
    """Open ``url`` (any pymavlink connection string) and wait for an autopilot heartbeat.

    GCS heartbeats start at once (so a udpin vehicle learns our address); the target ids
    come from the first non-GCS heartbeat unless given. With ``signing_key`` (a
    :class:`stealthplan.signing.SigningKey`) the link is signed before anything is sent.
    """
    try:
        conn = mavutil.mavlink_connection(
            url,
            source_system=source_system,
            source_component=source_component,
            baud=baud,
            autoreconnect=True,
        )
    except (OSError, ValueError) as exc:
        raise LinkError(f"cannot open {url}: {exc}", result="connect", stage="connect") from exc
    signing = None
    if signing_key is not None:
        from .signing import apply_to

        try:
            signing = apply_to(conn, signing_key)
        except BaseException:
            conn.close()
            raise
    link = Link(conn, target_system=target_system or 0, target_component=target_component or 0,
                heartbeat_interval_s=heartbeat_interval_s)
    link.signing = signing
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            link.close()
            err = LinkError(f"no autopilot heartbeat on {url} within {timeout_s:g} s",
                            result="timeout", stage="connect")
            raise err if signing is None else signing.explain(err, target_system)
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=left)
        if msg is None:
            continue
        if msg.type == MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            continue  # another ground station or a peripheral
        if target_system is not None and msg.get_srcSystem() != target_system:
            continue
        if target_component is not None and msg.get_srcComponent() != target_component:
            continue
        link.target_system = msg.get_srcSystem()
        link.target_component = msg.get_srcComponent()
        link.vehicle_heartbeat = msg
        link.vehicle_signs = bool(msg._header.incompat_flags & 0x01)  # MAVLINK_IFLAG_SIGNED
        return link


# --------------------------------------------------------------------------- item encoding


def _item_args(item: MissionItem, seq: int, mission_type: int) -> tuple[Any, ...]:
    return (
        seq, item.frame, item.command, item.current, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4,
        item.lat_e7, item.lon_e7, item.alt_m, mission_type,
    )


def item_from_msg(msg: Any) -> MissionItem:
    """MissionItem from a received MISSION_ITEM_INT (or legacy float MISSION_ITEM)."""
    if msg.get_type() == "MISSION_ITEM":
        lat_e7, lon_e7 = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
    else:
        lat_e7, lon_e7 = int(msg.x), int(msg.y)
    return MissionItem(
        seq=int(msg.seq), command=int(msg.command), frame=int(msg.frame),
        param1=float(msg.param1), param2=float(msg.param2),
        param3=float(msg.param3), param4=float(msg.param4),
        lat_e7=lat_e7, lon_e7=lon_e7, alt_m=float(msg.z),
        current=int(msg.current), autocontinue=int(msg.autocontinue),
        mission_type=int(getattr(msg, "mission_type", 0)),
    )


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _same_f32(a: float, b: float) -> bool:
    fa, fb = _f32(a), _f32(b)
    return fa == fb or (math.isnan(fa) and math.isnan(fb))


def item_difference(sent: MissionItem, got: MissionItem) -> str | None:
    """Why ``got`` (read back) differs from ``sent``, or None if they are the same item.

    Frames 0/5, 3/6, 10/11 are equal; lat/lon within 1 degE7 (1e-7 deg); altitude within
    1 cm; params compared as the float32 the wire carries; ``current`` is ignored (the
    vehicle owns it).
    """
    if sent.command != got.command:
        return f"command {got.command} on the vehicle, {sent.command} in the file"
    fs, fg = _FRAME_CLASS.get(sent.frame, sent.frame), _FRAME_CLASS.get(got.frame, got.frame)
    if fs != fg:
        return f"frame {got.frame} on the vehicle, {sent.frame} in the file"
    for name in ("param1", "param2", "param3", "param4"):
        a, b = getattr(sent, name), getattr(got, name)
        if not _same_f32(a, b):
            return f"{name} {b!r} on the vehicle, {a!r} in the file"
    for name in ("lat_e7", "lon_e7"):
        a, b = getattr(sent, name), getattr(got, name)
        if abs(a - b) > LATLON_TOLERANCE_E7:
            return f"{name} {b} on the vehicle, {a} in the file"
    if not abs(_f32(sent.alt_m) - got.alt_m) <= ALT_TOLERANCE_M:
        if not (math.isnan(sent.alt_m) and math.isnan(got.alt_m)):
            return f"altitude {got.alt_m!r} m on the vehicle, {sent.alt_m!r} m in the file"
    if sent.autocontinue != got.autocontinue:
        return f"autocontinue {got.autocontinue} on the vehicle, {sent.autocontinue} in the file"
    return None


def compare_items(
    sent: Sequence[MissionItem], got: Sequence[MissionItem], *, check_home: bool = True
) -> tuple[int, str] | None:
    """First difference between two item lists as (seq, reason), or None if they match.

    ``check_home=False`` skips the position of seq 0 of a mission list, which ArduPilot
    overwrites with its actual home once it has a position fix.
    """
    if len(sent) != len(got):
        return (min(len(sent), len(got)),
                f"the vehicle holds {len(got)} items, the file has {len(sent)}")
    for i, (a, b) in enumerate(zip(sent, got, strict=True)):
        if i == 0 and not check_home and a.mission_type == MAV_MISSION_TYPE_MISSION:
            b = replace(b, lat_e7=a.lat_e7, lon_e7=a.lon_e7, alt_m=a.alt_m, frame=a.frame)
        why = item_difference(a, b)
        if why is not None:
            return i, why
    return None


# --------------------------------------------------------------------------- transfers


@dataclass(frozen=True)
class UploadResult:
    """What one upload did: items, requests answered, resends, time (s), read-back check."""

    mission_type: int
    count: int
    requests: int
    resends: int
    invalid_sequence_acks: int
    duration_s: float
    verified: bool
    final_ack_lost: bool = False


class _Budget:
    """The overall deadline of one operation."""

    def __init__(self, timeout_s: float | None, what: str) -> None:
        self.timeout_s = timeout_s
        self.deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s
        self.what = what

    def left(self) -> float:
        return self.deadline - time.monotonic()

    def expired(self) -> bool:
        return self.left() <= 0


def _default_timeout(count: int) -> float:
    # Generous enough for a 20 %-loss link (a stall costs a few item timeouts per item).
    return 20.0 + 0.5 * count


def _is_for_us(link: Link, msg: Any) -> bool:
    ts = getattr(msg, "target_system", 0)
    return ts in (0, link.source_system)


def _type_of(msg: Any) -> int:
    return int(getattr(msg, "mission_type", 0))


def upload(
    link: Link,
    items: Sequence[MissionItem],
    *,
    mission_type: int = MAV_MISSION_TYPE_MISSION,
    timeout_s: float | None = None,
    count_timeout_s: float = DEFAULT_TIMEOUT_S,
    item_timeout_s: float = DEFAULT_ITEM_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    verify: bool = True,
    check_home: bool = True,
    progress: Progress | None = None,
) -> UploadResult:
    """Upload ``items`` (resequenced 0..n-1) as ``mission_type`` and, with ``verify``, read
    them back and compare. Raises LinkError unless the vehicle holds exactly these items.

    ``retries`` bounds consecutive timeouts with nothing heard from the vehicle about this
    transfer; ``timeout_s`` bounds the whole upload (default 20 s + 0.5 s per item).
    """
    kind = mission_type_name(mission_type)
    n = len(items)
    t0 = time.monotonic()
    budget = _Budget(_default_timeout(n) if timeout_s is None else timeout_s, f"{kind} upload")
    requested: set[int] = set()
    sent: set[int] = set()
    last_sent: int | None = None
    timed_out_resend: int | None = None  # the item last resent because nothing came
    probed: set[int] = set()
    requests = resends = invalid_seq = silent = 0
    ack_lost = False
    ack_lost_how = ""
    ack_lost_result = ""
    reboots_before = link.stats.reboots_seen

    def where() -> str:
        if link.stats.reboots_seen > reboots_before:
            at = "" if last_sent is None else f" at item {last_sent}"
            return f"the vehicle rebooted during the transfer{at}"
        return f"after {len(requested)} of {n} items"

    link.send("mission_count", n, mission_type)
    wait_s = count_timeout_s
    next_resend = time.monotonic() + wait_s
    while True:
        if budget.expired():
            raise TransferError(
                f"{kind} upload timed out after {budget.timeout_s:g} s ({where()})",
                "what the vehicle holds is unknown",
                result="timeout", stage="item" if requested else "count", seq=last_sent,
            )
        msg = link.recv(min(next_resend - time.monotonic(), budget.left()))
        if msg is None:
            if time.monotonic() < next_resend:
                continue
            silent += 1
            if silent > retries and n > 0 and last_sent == n - 1:
                # Silence after the last item: its ACCEPTED may have been lost, and a vehicle
                # that ignores a repeated final item (MAVSDK) never says more. Only a
                # read-back can tell, and it is made below whatever ``verify`` says.
                ack_lost = True
                ack_lost_how = "did not acknowledge"
                ack_lost_result = "timeout"
                break
            if silent > retries:
                stage = "item" if requested else "count"
                what = ("no answer to MISSION_COUNT" if last_sent is None
                        else f"no answer after item {last_sent}")
                raise TransferError(
                    f"{kind} upload failed: {what} after {retries} retries ({where()})",
                    "what the vehicle holds is unknown",
                    result="timeout", stage=stage, seq=last_sent,
                )
            resends += 1
            if last_sent is None:
                link.send("mission_count", n, mission_type)
            else:
                link.send("mission_item_int", *_item_args(items[last_sent], last_sent,
                                                          mission_type))
                timed_out_resend = last_sent
                # back off: a vehicle that restarts its re-request timer on every repeated
                # item (MAVSDK, 0.5 s) would otherwise never ask again
                wait_s = min(2.0 * wait_s, count_timeout_s)
            next_resend = time.monotonic() + wait_s
            continue
        mtype = msg.get_type()
        if mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if _type_of(msg) != mission_type or not _is_for_us(link, msg):
                continue
            seq = int(msg.seq)
            if not 0 <= seq < n:
                raise TransferError(
                    f"vehicle requested {kind} item {seq} of a {n}-item upload",
                    "what the vehicle holds is unknown",
                    result="protocol", stage="item", seq=seq,
                )
            silent = 0
            requests += 1
            if seq in requested:
                resends += 1
            requested.add(seq)
            sent.add(seq)
            link.send("mission_item_int", *_item_args(items[seq], seq, mission_type))
            last_sent = seq
            timed_out_resend = None
            wait_s = item_timeout_s
            next_resend = time.monotonic() + wait_s
            if progress is not None:
                progress(len(requested), n)
        elif mtype == "MISSION_ACK":
            if _type_of(msg) != mission_type or not _is_for_us(link, msg):
                continue
            code = int(msg.type)
            if code == MAV_MISSION_ACCEPTED:
                # Only an ACK after the last item (or to an empty upload) ends it; an
                # earlier one is a stale or duplicated answer to something else.
                if n == 0 or (n - 1) in sent:
                    break
                continue
            if code == MAV_MISSION_INVALID_SEQUENCE:
                # ArduPilot's answer to a repeated item: the transfer goes on.
                invalid_seq += 1
                silent = 0
                k = timed_out_resend
                if k is not None and k + 1 < n and k + 1 not in probed:
                    # The vehicle has item k, so its request for k+1 was lost and it
                    # re-requests only after ~1 s (ArduPilot): offer k+1 now. A vehicle
                    # that wants another item answers INVALID_SEQUENCE again, harmlessly.
                    probed.add(k + 1)
                    sent.add(k + 1)
                    link.send("mission_item_int", *_item_args(items[k + 1], k + 1,
                                                              mission_type))
                    last_sent = k + 1
                    timed_out_resend = None
                    next_resend = time.monotonic() + wait_s
                continue
            if code == MAV_MISSION_ERROR and n > 0 and (n - 1) in sent and last_sent == n - 1:
                # ArduPilot answers a repeated final item with MAV_MISSION_ERROR once the
                # upload is complete, so a lost ACCEPTED looks like this: only a read-back
                # can tell, and it is made below whatever ``verify`` says.
                ack_lost = True
                ack_lost_how = "answered with MAV_MISSION_ERROR"
                ack_lost_result = "MAV_MISSION_ERROR"
                break
            name = result_name(code)
            if last_sent is None:
                if code == MAV_MISSION_NO_SPACE:
                    text = f"vehicle has no space for {n} {kind} items ({name})"
                else:
                    text = f"vehicle rejected the {kind} upload of {n} items ({name})"
                stage = "count"
            elif code == MAV_MISSION_OPERATION_CANCELLED:
                text = f"vehicle cancelled the {kind} upload at item {last_sent} ({name})"
                stage = "item"
            else:
                text = f"vehicle rejected {kind} item {last_sent} ({name})"
                stage = "item"
            if link.stats.reboots_seen > reboots_before:
                text += f" ({where()})"
            raise TransferError(
                text, f"the vehicle keeps its previous {kind}",
                result=name, stage=stage, seq=last_sent,
            )
    verified = False
    if verify or ack_lost:
        got: list[MissionItem] = []
        for attempt in range(3):  # a vehicle may abandon its side of a download (MAVSDK)
            try:
                got = download(
                    link, mission_type=mission_type, timeout_s=max(budget.left(), 5.0),
                    count_timeout_s=count_timeout_s, item_timeout_s=item_timeout_s,
                    retries=retries,
                )
                break
            except LinkError:
                if attempt == 2:
                    raise
        want = [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]
        diff = compare_items(want, got, check_home=check_home)
        if diff is not None and ack_lost:
            raise TransferError(
                f"vehicle {ack_lost_how} the last {kind} item and the "
                f"read-back differs at item {diff[0]}: {diff[1]}",
                f"the vehicle holds {len(got)} {kind} items that are not this file",
                result=ack_lost_result,
                stage="ack", seq=n - 1,
            )
        if diff is not None:
            seq, why = diff
            raise TransferError(
                f"{kind} read-back differs at item {seq}: {why}",
                f"the vehicle holds {len(got)} {kind} items that are not this file",
                result="mismatch", stage="verify", seq=seq,
            )
        verified = True
    return UploadResult(
        mission_type=mission_type, count=n, requests=requests, resends=resends,
        invalid_sequence_acks=invalid_seq, duration_s=time.monotonic() - t0, verified=verified,
        final_ack_lost=ack_lost,
    )


def download(
    link: Link,
    *,
    mission_type: int = MAV_MISSION_TYPE_MISSION,
    timeout_s: float | None = None,
    count_timeout_s: float = DEFAULT_TIMEOUT_S,
    item_timeout_s: float = DEFAULT_ITEM_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    progress: Progress | None = None,
) -> list[MissionItem]:
    """Read the vehicle's ``mission_type`` list: MISSION_REQUEST_LIST, one
    MISSION_REQUEST_INT per item (resent on timeout), then MISSION_ACK ACCEPTED."""
    kind = mission_type_name(mission_type)
    budget = _Budget(timeout_s, f"{kind} download")

    def wait_for(pred: Callable[[Any], bool], resend: Callable[[], None], wait_s: float,
                 what: str, seq: int | None) -> Any:
        # A NACK here may be a late answer to something earlier (a repeated upload item),
        # so it is remembered, not fatal: the request is resent until retries run out.
        tries = 0
        nack = ""
        resend()
        next_resend = time.monotonic() + wait_s
        while True:
            said = f" (the vehicle answered {nack})" if nack else ""
            if budget.expired():
                raise LinkError(f"{kind} download timed out waiting for {what}{said}",
                                result=nack or "timeout", stage="download", seq=seq)
            msg = link.recv(min(next_resend - time.monotonic(), budget.left()))
            if msg is None:
                if time.monotonic() < next_resend:
                    continue
                tries += 1
                if tries > retries:
                    raise LinkError(
                        f"{kind} download failed: no {what} after {retries} retries{said}",
                        result=nack or "timeout", stage="download", seq=seq,
                    )
                resend()
                next_resend = time.monotonic() + wait_s
                continue
            if (msg.get_type() == "MISSION_ACK" and _type_of(msg) == mission_type
                    and _is_for_us(link, msg) and int(msg.type) != MAV_MISSION_ACCEPTED):
                nack = result_name(int(msg.type))
            if pred(msg):
                return msg

    count_msg = wait_for(
        lambda m: m.get_type() == "MISSION_COUNT" and _type_of(m) == mission_type
        and _is_for_us(link, m),
        lambda: link.send("mission_request_list", mission_type),
        count_timeout_s, "MISSION_COUNT", None,
    )
    n = int(count_msg.count)
    out: list[MissionItem] = []
    for seq in range(n):

        def is_item(m: Any, s: int = seq) -> bool:
            return (m.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM") and int(m.seq) == s
                    and _type_of(m) == mission_type and _is_for_us(link, m))

        def request(s: int = seq) -> None:
            link.send("mission_request_int", s, mission_type)

        msg = wait_for(is_item, request, item_timeout_s, f"item {seq}", seq)
        out.append(item_from_msg(msg))
        if progress is not None:
            progress(seq + 1, n)
    link.send("mission_ack", MAV_MISSION_ACCEPTED, mission_type)
    return out


def clear(
    link: Link,
    mission_type: int = MAV_MISSION_TYPE_MISSION,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
) -> None:
    """Clear the vehicle's ``mission_type`` list (MISSION_CLEAR_ALL, wait MISSION_ACK)."""
    kind = mission_type_name(mission_type)
    for _ in range(retries + 1):
        link.send("mission_clear_all", mission_type)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = link.recv(left)
            if (msg is None or msg.get_type() != "MISSION_ACK"
                    or _type_of(msg) != mission_type or not _is_for_us(link, msg)):
                continue
            if int(msg.type) == MAV_MISSION_ACCEPTED:
                return
            name = result_name(int(msg.type))
            raise LinkError(f"vehicle refused to clear its {kind} ({name})",
                            result=name, stage="clear")
    raise LinkError(f"no answer to clearing the {kind} after {retries} retries",
                    result="timeout", stage="clear")


def set_current(
    link: Link, seq: int, *, timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES
) -> None:
    """Make mission item ``seq`` current (MISSION_SET_CURRENT; confirmed by MISSION_CURRENT)."""
    for _ in range(retries + 1):
        link.send("mission_set_current", seq)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = link.recv(left)
            if msg is not None and msg.get_type() == "MISSION_CURRENT" and int(msg.seq) == seq:
                return
    raise LinkError(f"vehicle did not make item {seq} current after {retries} retries",
                    result="timeout", stage="set_current", seq=seq)


def start_mission(
    link: Link, *, timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES
) -> None:
    """Start the mission (COMMAND_LONG MAV_CMD_MISSION_START, wait COMMAND_ACK)."""
    for attempt in range(retries + 1):
        link.send("command_long", MAV_CMD_MISSION_START, attempt, 0, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = link.recv(left)
            if msg is None or msg.get_type() != "COMMAND_ACK":
                continue
            if int(msg.command) != MAV_CMD_MISSION_START:
                continue
            if int(msg.result) == mavlink.MAV_RESULT_ACCEPTED:
                return
            name = mavlink.enums["MAV_RESULT"][int(msg.result)].name
            raise LinkError(f"vehicle refused to start the mission ({name})",
                            result=name, stage="start")
    raise LinkError(f"no answer to MAV_CMD_MISSION_START after {retries} retries",
                    result="timeout", stage="start")


# --------------------------------------------------------------------------- whole missions


@dataclass(frozen=True)
class UploadReport:
    """What ``upload_mission`` put on the vehicle: one UploadResult per list sent."""

    results: tuple[UploadResult, ...]
    duration_s: float
    target_system: int
    target_component: int
    notes: tuple[str, ...] = field(default=())

    @property
    def items(self) -> int:
        return sum(r.count for r in self.results)


def _lists(mission: Mission) -> list[tuple[int, tuple[MissionItem, ...]]]:
    out = [(MAV_MISSION_TYPE_MISSION, mission.items)]
    if mission.fence:
        out.append((MAV_MISSION_TYPE_FENCE, mission.fence))
    if mission.rally:
        out.append((MAV_MISSION_TYPE_RALLY, mission.rally))
    return out


def upload_mission(
    target: str | Link,
    mission: Mission,
    *,
    timeout_s: float | None = None,
    verify: bool = True,
    clear_on_failure: bool = False,
    check_home: bool = True,
    progress: Progress | None = None,
    connect_timeout_s: float = 10.0,
    item_timeout_s: float = DEFAULT_ITEM_TIMEOUT_S,
    count_timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    target_system: int | None = None,
    target_component: int | None = None,
    signing_key: Any = None,
) -> UploadReport:
    """Upload a Mission's items, then its fence and rally lists (when present), each verified.

    ``target`` is a connection string or an open Link. On failure the vehicle is read back
    to learn what it now holds, the LinkError message says so, and with
    ``clear_on_failure`` the failed list is cleared (and that is read back too).
    """
    link = (connect(target, timeout_s=connect_timeout_s, target_system=target_system,
                    target_component=target_component, signing_key=signing_key)
            if isinstance(target, str) else target)
    t0 = time.monotonic()
    lists = _lists(mission)
    total = sum(len(items) for _, items in lists)
    done = 0
    results: list[UploadResult] = []
    try:
        for mtype, items in lists:
            offset = done

            def prog(sent: int, _n: int, offset: int = offset) -> None:
                if progress is not None:
                    progress(offset + sent, total)

            left = None if timeout_s is None else max(0.1, timeout_s - (time.monotonic() - t0))
            try:
                results.append(upload(
                    link, items, mission_type=mtype, timeout_s=left, verify=verify,
                    check_home=check_home, progress=prog, item_timeout_s=item_timeout_s,
                    count_timeout_s=count_timeout_s, retries=retries,
                ))
            except LinkError as exc:
                raise _after_failure(link, exc, mtype, items, clear_on_failure, check_home,
                                     item_timeout_s, count_timeout_s, retries) from exc
            done += len(items)
        return UploadReport(
            results=tuple(results), duration_s=time.monotonic() - t0,
            target_system=link.target_system, target_component=link.target_component,
        )
    except LinkError as exc:
        from .signing import explain

        err = explain(link, exc)
        if err is exc:
            raise
        raise err from exc
    finally:
        if isinstance(target, str):
            link.close()


def _cancel_and_settle(link: Link, mission_type: int, *, quiet_s: float = 1.2,
                       limit_s: float = 6.0) -> None:
    """End the vehicle's side of a failed transfer before reading it back: send MISSION_ACK
    OPERATION_CANCELLED, then wait until it has asked for no item for ``quiet_s``. A vehicle
    still inside its own transfer timeout (MAVSDK stores the prefix it received when that
    runs out, up to ~2.5 s later) would otherwise change its list after the read-back."""
    link.send("mission_ack", MAV_MISSION_OPERATION_CANCELLED, mission_type)
    end = time.monotonic() + limit_s
    quiet_until = time.monotonic() + quiet_s
    while time.monotonic() < min(quiet_until, end):
        msg = link.recv(0.05)
        if (msg is not None and msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")
                and _type_of(msg) == mission_type):
            quiet_until = time.monotonic() + quiet_s


def _after_failure(
    link: Link,
    exc: LinkError,
    mission_type: int,
    items: Sequence[MissionItem],
    clear_on_failure: bool,
    check_home: bool,
    item_timeout_s: float,
    count_timeout_s: float,
    retries: int,
) -> LinkError:
    """A LinkError whose message ends with what a read-back finds on the vehicle."""
    kind = mission_type_name(mission_type)

    def holds() -> str:
        try:
            got = download(link, mission_type=mission_type, timeout_s=30.0,
                           count_timeout_s=count_timeout_s, item_timeout_s=item_timeout_s,
                           retries=retries)
        except LinkError as err:
            return f"a read-back failed too ({err}), so what it holds is unknown"
        want = [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]
        if got and compare_items(want, got, check_home=check_home) is None:
            return f"read back, the vehicle holds exactly this {kind} ({len(got)} items)"
        return f"read back, the vehicle holds {len(got)} {kind} items"

    failure = exc.failure if isinstance(exc, TransferError) else str(exc)
    if exc.result == "timeout" and exc.stage in ("count", "item", "ack"):
        # we gave up, the vehicle may not have (a NACK already ended its side)
        _cancel_and_settle(link, mission_type)
    # A read-back is better knowledge than the protocol's promise; after a failed
    # verify the error already says what the read-back found.
    note = exc.holds if exc.stage == "verify" and isinstance(exc, TransferError) else holds()
    if clear_on_failure:
        try:
            clear(link, mission_type, timeout_s=count_timeout_s, retries=retries)
            note = f"{note}; cleared the {kind}, then {holds()}"
        except LinkError as err:
            note = f"{note}; clearing failed: {err}"
    return TransferError(failure, note, result=exc.result, stage=exc.stage, seq=exc.seq)


def download_mission(
    target: str | Link,
    *,
    timeout_s: float | None = None,
    connect_timeout_s: float = 10.0,
    item_timeout_s: float = DEFAULT_ITEM_TIMEOUT_S,
    count_timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    target_system: int | None = None,
    target_component: int | None = None,
    progress: Progress | None = None,
    signing_key: Any = None,
) -> Mission:
    """Read mission, fence and rally lists into a Mission (home from mission item 0).

    A vehicle that refuses fence or rally transfers (MAV_MISSION_UNSUPPORTED, or no answer)
    gives empty lists for them; the mission list itself must download.
    """
    link = (connect(target, timeout_s=connect_timeout_s, target_system=target_system,
                    target_component=target_component, signing_key=signing_key)
            if isinstance(target, str) else target)
    kw: dict[str, Any] = dict(timeout_s=timeout_s, item_timeout_s=item_timeout_s,
                              count_timeout_s=count_timeout_s, retries=retries)
    try:
        items = download(link, mission_type=MAV_MISSION_TYPE_MISSION, progress=progress, **kw)
        extra: dict[int, list[MissionItem]] = {}
        for mtype in (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY):
            try:
                extra[mtype] = download(link, mission_type=mtype, **kw)
            except LinkError:
                extra[mtype] = []
    except LinkError as exc:
        from .signing import explain

        err = explain(link, exc)
        if err is exc:
            raise
        raise err from exc
    finally:
        if isinstance(target, str):
            link.close()
    home = items[0] if items else None
    return Mission(
        items=tuple(items),
        home_lat_deg=home.lat_deg if home else 0.0,
        home_lon_deg=home.lon_deg if home else 0.0,
        home_alt_m=home.alt_m if home else 0.0,
        fence=tuple(extra[MAV_MISSION_TYPE_FENCE]),
        rally=tuple(extra[MAV_MISSION_TYPE_RALLY]),
    )

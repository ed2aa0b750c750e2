"""The MAVLink 2 signature check on a pymavlink connection, in the C library's order, with
its counters per sending system and the diagnosis of a link that fails it."""

from __future__ import annotations

import hashlib
import hmac
import threading
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...errors import LinkError
from .keys import SigningKey, load_key
from .timestamps import (
    NEW_STREAM_WINDOW,
    TimestampStore,
    mavlink_timestamp,
)

MAX_STREAMS = 16  # MAVLINK_MAX_SIGNING_STREAMS of the C library
MSG_ID_RADIO_STATUS = 109
MSG_ID_RADIO = 166
MSG_ID_STATUSTEXT = 253
#: What ArduPilot accepts unsigned once it has a key (GCS_Signing.cpp ``accept_list``, on
#: every channel but 0, its USB port): the telemetry radio's own link reports, nothing else:
#: not heartbeats, not mission messages, not commands.
ARDUPILOT_UNSIGNED_OK = frozenset({MSG_ID_RADIO_STATUS, MSG_ID_RADIO})
#: What we accept unsigned from the vehicle's side (as MAVProxy's signing module: RADIO_STATUS,
#: which a SiK radio injects unsigned; and its older RADIO).
GCS_UNSIGNED_OK = ARDUPILOT_UNSIGNED_OK
#: Why a message was dropped.
UNSIGNED = "unsigned"
BAD_SIGNATURE = "bad signature"
REPLAYED = "replayed"  # not newer than the last of its stream
STALE = "stale"  # a new stream more than a minute behind us
TOO_MANY_STREAMS = "too many streams"
SIGNING_FAILURE = "the vehicle's messages are unsigned or signed with another key"


# --------------------------------------------------------------------------- counters


@dataclass
class SourceCounts:
    """What arrived from one system (mutable, updated as packets arrive)."""

    accepted_signed: int = 0
    allowed_unsigned: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    dropped_since_accepted: int = 0

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


@dataclass
class SigningStats:
    """Per sending system: signed packets accepted, unsigned ones let through (the allow
    list), and packets dropped by reason (UNSIGNED, BAD_SIGNATURE, REPLAYED, STALE, ...)."""

    sources: dict[int, SourceCounts] = field(default_factory=dict)

    def of(self, system: int) -> SourceCounts:
        return self.sources.setdefault(system, SourceCounts())

    @property
    def dropped_total(self) -> int:
        return sum(s.dropped_total for s in self.sources.values())

    def dropped_by_reason(self, system: int | None = None) -> dict[str, int]:
        out: dict[str, int] = {}
        for sysid, s in self.sources.items():
            if system is None or sysid == system:
                for why, n in s.dropped.items():
                    out[why] = out.get(why, 0) + n
        return out

    def summary(self) -> str:
        """One line for verbose output."""
        if not self.sources:
            return "signing: nothing received"
        parts = []
        for sysid in sorted(self.sources):
            s = self.sources[sysid]
            drops = ", ".join(f"{n} {why}" for why, n in sorted(s.dropped.items()))
            parts.append(f"system {sysid}: {s.accepted_signed} signed accepted"
                         + (f", {s.allowed_unsigned} unsigned allowed" if s.allowed_unsigned
                            else "")
                         + (f", dropped {drops}" if drops else ", none dropped"))
        return "signing: " + "; ".join(parts)


# --------------------------------------------------------------------------- the session


def _header_source(msgbuf: bytes | bytearray) -> tuple[int, int, int, bool]:
    """(system, component, message id, signed) from a raw packet's header."""
    if msgbuf[0] == 253 and len(msgbuf) >= 10:  # MAVLink 2
        return (msgbuf[5], msgbuf[6], msgbuf[7] | msgbuf[8] << 8 | msgbuf[9] << 16,
                bool(msgbuf[2] & 0x01))
    if len(msgbuf) >= 6:  # MAVLink 1: never signed
        return msgbuf[3], msgbuf[4], msgbuf[5], False
    return 0, 0, -1, False


class Signing:
    """Signing on one pymavlink connection: made by :func:`apply_to`.

    Every packet sent is signed; a received packet is decoded only if correctly signed and
    fresh, or unsigned with a message id in ``allow_unsigned``; any other comes out of
    ``recv_match`` as BAD_DATA and is counted in ``stats``. ``close()`` stores the last
    timestamp used (when there is a ``store``).
    """

    def __init__(self, conn: Any, key: SigningKey, *, link_id: int,
                 initial_timestamp: int, allow_unsigned: Collection[int],
                 store: TimestampStore | None) -> None:
        self.conn = conn
        self.key = key
        self.store = store
        self.allow_unsigned = frozenset(allow_unsigned)
        self.stats = SigningStats()
        self._lock = threading.RLock()
        self._reason: str | None = None
        self._source = 0
        mav = conn.mav
        self._mav = mav
        self._orig_send: Callable[..., None] = mav.send
        self._orig_decode: Callable[..., Any] = mav.decode
        conn.setup_signing(key.secret, sign_outgoing=True,
                           allow_unsigned_callback=self._allow_unsigned,
                           initial_timestamp=initial_timestamp, link_id=link_id)
        # pymavlink looks these up on the instance, so instance attributes replace them
        mav.check_signature = self._check_signature
        mav.decode = self._decode
        mav.send = self._send

    @property
    def timestamp(self) -> int:
        """The timestamp the next packet sent will carry."""
        return int(self._mav.signing.timestamp)

    @property
    def link_id(self) -> int:
        return int(self._mav.signing.link_id)

    def advance_to_clock(self, unix_s: float | None = None) -> None:
        """Move the timestamp up to the clock (ArduPilot does so on each GPS time fix)."""
        now = mavlink_timestamp(unix_s)
        with self._lock:
            if self._mav.signing.timestamp < now:
                self._mav.signing.timestamp = now

    def forget_streams(self) -> None:
        """Drop the per-stream timestamps (a vehicle reboot: they live in RAM)."""
        with self._lock:
            self._mav.signing.stream_timestamps.clear()

    def save(self) -> None:
        """Store the last timestamp used (the next run starts after it)."""
        if self.store is not None:
            with self._lock:
                ts = int(self._mav.signing.timestamp)
            self.store.save(max(0, ts - 1) if ts > 0 else 0)

    def close(self) -> None:
        self.save()

    def rekey(self, key: SigningKey, *, timestamp: int) -> None:
        """Sign and check with ``key`` from now on, the next timestamp at least ``timestamp``
        (a vehicle taking a new key from SETUP_SIGNING)."""
        with self._lock:
            self.save()
            self.key = key
            self._mav.signing.secret_key = key.secret
            if timestamp > self._mav.signing.timestamp:
                self._mav.signing.timestamp = timestamp

    def detach(self) -> None:
        """Turn signing off on the connection (SETUP_SIGNING with an all-zero key)."""
        with self._lock:
            self.save()
            for name in ("check_signature", "decode", "send"):
                self._mav.__dict__.pop(name, None)
            self.conn.disable_signing()

    # ------------------------------------------------------------ the hooks in pymavlink

    def _send(self, mavmsg: Any, force_mavlink1: bool = False) -> None:
        # one lock for signing (timestamp += 1) and checking (timestamp = max(...)), which
        # run in different threads (our heartbeat thread, the receiver)
        with self._lock:
            self._orig_send(mavmsg, force_mavlink1=force_mavlink1)

    def _decode(self, msgbuf: bytearray) -> Any:
        sysid, _comp, _msgid, _signed = _header_source(msgbuf)
        with self._lock:
            self._reason = None
            self._source = sysid
            return self._orig_decode(msgbuf)

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """The C library's mavlink_signature_check: signature first, then the stream's
        timestamp; only a packet that passes both moves anything."""
        signing = self._mav.signing
        digest = hashlib.sha256(self.key.secret + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            self._reason = BAD_SIGNATURE
            return False
        link_id = msgbuf[-13]
        ts = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (link_id, src_system, src_component)
        last = signing.stream_timestamps.get(stream)
        if last is None:
            if len(signing.stream_timestamps) >= MAX_STREAMS:
                self._reason = TOO_MANY_STREAMS
                return False
            if ts + NEW_STREAM_WINDOW < signing.timestamp:
                self._reason = STALE
                return False
        elif ts <= last:
            self._reason = REPLAYED
            return False
        signing.stream_timestamps[stream] = ts
        if ts > signing.timestamp:
            signing.timestamp = ts
        counts = self.stats.of(src_system)
        counts.accepted_signed += 1
        counts.dropped_since_accepted = 0
        return True

    def _allow_unsigned(self, _mav: Any, msg_id: int) -> bool:
        # pymavlink calls this for an unsigned packet, and for a signed one that failed
        # _check_signature (ArduPilot's callback lets both through for its allow list)
        why = self._reason or UNSIGNED
        counts = self.stats.of(self._source)
        if msg_id in self.allow_unsigned:
            counts.allowed_unsigned += 1
            return True
        counts.dropped[why] = counts.dropped.get(why, 0) + 1
        counts.dropped_since_accepted += 1
        return False

    # ------------------------------------------------------------ diagnosis

    def failure(self, target_system: int | None = None) -> str | None:
        """If the link fails because of signing, why: the target's (or, not knowing the
        target, every system's) latest messages were all dropped. None otherwise."""
        with self._lock:
            if target_system is not None:
                s = self.stats.sources.get(target_system)
                suspects = {target_system: s} if s is not None else {}
            else:
                suspects = {k: v for k, v in self.stats.sources.items()
                            if v.accepted_signed == 0}
            bad = {k: v for k, v in suspects.items() if v.dropped_since_accepted > 0}
            if not bad:
                return None
            parts = []
            for sysid in sorted(bad):
                drops = self.stats.dropped_by_reason(sysid)
                detail = ", ".join(f"{n} {why}" for why, n in sorted(drops.items()))
                parts.append(f"system {sysid}: {detail}")
        return (f"{SIGNING_FAILURE} (key {self.key.fingerprint}; dropped "
                + "; ".join(parts) + ")")

    def explain(self, exc: LinkError, target_system: int | None = None) -> LinkError:
        """``exc`` as a signing failure when signing explains it (a timeout while the
        target's messages were being dropped), else ``exc`` itself."""
        why = self.failure(target_system)
        if why is None or exc.result not in ("timeout", "connect", ""):
            return exc
        holds = getattr(exc, "holds", None)
        if holds is not None:  # a link.TransferError: keep "failure; what it holds" apart
            rebuild: Any = type(exc)
            return rebuild(f"{getattr(exc, 'failure', exc)}: {why}", holds, result="signing",
                           stage=exc.stage, seq=exc.seq)
        return LinkError(f"{exc}: {why}", result="signing", stage=exc.stage, seq=exc.seq)


def explain(link: Any, exc: LinkError) -> LinkError:
    """``exc`` from a transfer on ``link`` (a stealthplan.link.Link), with the signing
    diagnosis where signing explains it: the vehicle's messages dropped by our check, or,
    on an unsigned link, a vehicle that signs (and so ignores what we send)."""
    sig = getattr(link, "signing", None)
    if sig is not None:
        return sig.explain(exc, getattr(link, "target_system", None) or None)  # 0: unknown
    if getattr(link, "vehicle_signs", False) and exc.result in ("timeout", ""):
        err = LinkError(f"{exc}: the vehicle signs its messages (MAVLink 2 signing) and "
                        "ignores unsigned ones; give its key with --signing-key",
                        result="signing", stage=exc.stage, seq=exc.seq)
        return err
    return exc


def apply_to(
    conn: Any,
    key: SigningKey | str | Path,
    *,
    link_id: int = 1,
    allow_unsigned: Collection[int] = GCS_UNSIGNED_OK,
    store: TimestampStore | None | bool = True,
    initial_timestamp: int | None = None,
) -> Signing:
    """Sign everything ``conn`` (a pymavlink ``mavfile``) sends and accept only correctly
    signed, fresh packets (or unsigned ones of ``allow_unsigned``).

    ``key`` is a SigningKey or a key file path (``load_key``). ``store=True`` keeps the
    timestamp in ``TimestampStore.for_key(key)``; a TimestampStore keeps it there; None
    keeps none. The first timestamp is ``initial_timestamp`` if given, else
    ``max(now, stored + 1)``; it is stored at once and again by ``Signing.close()``.
    """
    k = key if isinstance(key, SigningKey) else load_key(key)
    st: TimestampStore | None
    if store is True:
        st = TimestampStore.for_key(k)
    elif store is False:
        st = None
    else:
        st = store
    if initial_timestamp is None:
        initial_timestamp = st.next_timestamp() if st is not None else mavlink_timestamp()
    s = Signing(conn, k, link_id=link_id, initial_timestamp=initial_timestamp,
                allow_unsigned=allow_unsigned, store=st)
    if st is not None:
        st.save(initial_timestamp)
    return s




def signing_of(conn: Any) -> Signing | None:
    """The Signing applied to ``conn``, if any."""
    send = getattr(getattr(conn, "mav", None), "send", None)
    owner = getattr(send, "__self__", None)
    return owner if isinstance(owner, Signing) else None


def setup_signing_message(conn: Any, key: SigningKey, *, target_system: int,
                          target_component: int, initial_timestamp: int) -> Any:
    """A SETUP_SIGNING message putting ``key`` on the target (as MAVProxy's ``signing
    setup``): the secret as 32 uint8 and the vehicle's first timestamp."""
    return conn.mav.setup_signing_encode(target_system, target_component, list(key.secret),
                                         initial_timestamp)

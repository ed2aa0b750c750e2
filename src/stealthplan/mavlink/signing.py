"""MAVLink 2 message signing on our links and on the fake vehicle (SPEC section 4).

A signed packet carries link id, a 48-bit timestamp (10 us units since 2015-01-01 00:00 UTC)
and the first 6 bytes of SHA-256(secret key + header + payload + CRC + link id + timestamp)
(MAVLink devguide, "Message signing"). A receiver keeps the last timestamp of each stream
(link id, system, component) and drops a packet whose timestamp is not newer; a stream it has
not seen yet is accepted only if its timestamp is at most one minute behind the receiver's
own (``NEW_STREAM_WINDOW``).

What this module adds to pymavlink's implementation (``mavutil.setup_signing``):

- the key file: 32 raw bytes, or 64 hex digits (surrounding whitespace ignored); a file
  group or others can access is refused, as ssh refuses an unprotected private key;
- the persistent timestamp: a restarted uploader starts at ``max(now, stored + 1)`` and
  stores the last one it used (``TimestampStore``), so no timestamp is ever used twice;
- the signature check done in the MAVLink C library's order (pymavlink's own records the
  stream timestamp *before* it checks the signature, so one forged packet with a far-future
  timestamp would make the receiver drop every genuine packet of that stream afterwards),
  with at most 16 streams as in the C library;
- counters of what was dropped and why, per sending system, and the diagnosis of a link on
  which the vehicle's messages all fail the check (``Signing.failure``).

Why one long module: key files, the persistent timestamp, the signature check and its counters
are the one concept of MAVLink 2 signing on a pymavlink connection; the exchange that puts a
key on a vehicle is link/setup_signing.py.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import tempfile
import threading
import time
from collections.abc import Callable, Collection, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError, LinkError

#: Environment variable naming the key file when ``--signing-key`` is not given (for CI).
KEY_FILE_ENV = "STEALTHPLAN_SIGNING_KEY_FILE"
#: Environment variable naming the directory of the persistent timestamps.
STATE_DIR_ENV = "STEALTHPLAN_SIGNING_STATE_DIR"

KEY_BYTES = 32
EPOCH_2015_UNIX_S = 1420070400
TICKS_PER_S = 100_000  # the timestamp's unit is 10 us
#: A stream not seen before is accepted if at most this far behind our timestamp (60 s).
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
MAX_STREAMS = 16  # MAVLINK_MAX_SIGNING_STREAMS of the C library
MAX_TIMESTAMP = (1 << 48) - 1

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


# --------------------------------------------------------------------------- keys


@dataclass(frozen=True)
class SigningKey:
    """A 32-byte MAVLink signing secret; ``path`` is where it was read from, if anywhere.

    ``repr`` and ``str`` never show the secret; ``fingerprint`` (a hash of it) names it.
    """

    secret: bytes = field(repr=False)
    path: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if len(self.secret) != KEY_BYTES:
            raise ValueError(f"a signing key is {KEY_BYTES} bytes, not {len(self.secret)}")

    @property
    def fingerprint(self) -> str:
        """16 hex digits identifying the key (SHA-256 of a label and the key): safe to show."""
        return hashlib.sha256(b"stealthplan signing key id\0" + self.secret).hexdigest()[:16]

    @property
    def disables(self) -> bool:
        """All zero: SETUP_SIGNING with this key (and timestamp 0) turns signing off."""
        return not any(self.secret)


def _hexdigits(text: bytes) -> bool:
    return all(c in b"0123456789abcdefABCDEF" for c in text)


def load_key(path: str | Path) -> SigningKey:
    """Read a key file: exactly 32 raw bytes, or 64 hex digits (whitespace around ignored).

    Raises InputError (exit 2) naming the file, never showing its content, when the file is
    missing, accessible by group or others (mode & 0o077, as ssh checks a private key), of
    the wrong length, not hex, or all zero (SETUP_SIGNING's "disable signing" value).
    """
    p = Path(path)
    where = str(p)
    try:
        fd = os.open(p, os.O_RDONLY)
    except FileNotFoundError:
        raise InputError("no such signing key file", file=where) from None
    except OSError as exc:
        raise InputError(f"cannot read the signing key: {exc.strerror}", file=where) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputError("the signing key is not a regular file", file=where)
        mode = stat.S_IMODE(st.st_mode)
        if os.name == "posix" and mode & 0o077:
            raise InputError(f"permissions {mode:04o} are too open: group or others can access "
                             f"the signing key (chmod 600 {where})", file=where)
        data = os.read(fd, 4096)
    finally:
        os.close(fd)
    if len(data) == KEY_BYTES and not _hexdigits(data.strip()):
        secret = data
    else:
        text = data.strip()
        if not _hexdigits(text):
            raise InputError(f"not a signing key: expected {KEY_BYTES} raw bytes or "
                             f"{2 * KEY_BYTES} hex digits, and it is neither (not hex, "
                             f"{len(data)} bytes)", file=where)
        if len(text) != 2 * KEY_BYTES:
            raise InputError(f"{len(text)} hex digits: a signing key is {2 * KEY_BYTES} hex "
                             f"digits ({KEY_BYTES} bytes)", file=where)
        secret = bytes.fromhex(text.decode("ascii"))
    if not any(secret):
        raise InputError("the signing key is all zero (that value means 'signing off')",
                         file=where)
    return SigningKey(secret, p)


def key_path(arg: str | Path | None) -> Path | None:
    """The key file to use: ``--signing-key`` if given, else $STEALTHPLAN_SIGNING_KEY_FILE
    if set and not empty, else None (no signing)."""
    if arg is not None:
        return Path(arg)
    env = os.environ.get(KEY_FILE_ENV, "").strip()
    return Path(env) if env else None


def resolve_key(arg: str | Path | None) -> SigningKey | None:
    """``load_key(key_path(arg))``, or None when neither the option nor the variable is set."""
    p = key_path(arg)
    return load_key(p) if p is not None else None


# --------------------------------------------------------------------------- timestamps


def mavlink_timestamp(unix_s: float | None = None) -> int:
    """``unix_s`` (default now) as a MAVLink signing timestamp: 10 us since 2015-01-01."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - EPOCH_2015_UNIX_S) * TICKS_PER_S))


def default_state_dir() -> Path:
    """$STEALTHPLAN_SIGNING_STATE_DIR, else $XDG_STATE_HOME/stealthplan/signing, else
    ~/.local/state/stealthplan/signing."""
    env = os.environ.get(STATE_DIR_ENV, "").strip()
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_STATE_HOME", "").strip()
    base = Path(xdg) if xdg else Path.home() / ".local" / "state"
    return base / "stealthplan" / "signing"


@dataclass(frozen=True)
class TimestampStore:
    """The last signing timestamp used with one key, in ``path`` (one decimal integer).

    ``for_key`` puts it at ``<state dir>/<key fingerprint>.<role>.ts``; written atomically
    (temporary file, fsync, rename) in a directory only the user can enter.
    """

    path: Path

    @classmethod
    def for_key(cls, key: SigningKey, *, role: str = "gcs",
                state_dir: str | Path | None = None) -> TimestampStore:
        d = Path(state_dir) if state_dir is not None else default_state_dir()
        return cls(d / f"{key.fingerprint}.{role}.ts")

    def load(self) -> int | None:
        """The stored timestamp, or None if there is none yet."""
        try:
            text = self.path.read_text(encoding="ascii").strip()
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read the signing timestamp: {exc}",
                             file=str(self.path)) from None
        if not text.isdigit() or int(text) > MAX_TIMESTAMP:
            raise InputError("not a signing timestamp (one decimal integer); if the clock is "
                             "right, deleting the file is safe", file=str(self.path))
        return int(text)

    def save(self, timestamp: int) -> None:
        """Store ``timestamp`` unless a larger one is stored already."""
        old = self.load()
        if old is not None and old >= timestamp:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd, tmp = tempfile.mkstemp(prefix=".ts-", dir=self.path.parent)
        try:
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(f"{int(timestamp)}\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            with _suppress_oserror():
                os.unlink(tmp)
            raise

    def next_timestamp(self, unix_s: float | None = None) -> int:
        """Where to start: ``max(now, stored + 1)``."""
        stored = self.load()
        now = mavlink_timestamp(unix_s)
        return now if stored is None else max(now, stored + 1)


@contextmanager
def _suppress_oserror() -> Iterator[None]:
    try:
        yield
    except OSError:
        pass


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


def vehicle_timestamp(store: TimestampStore | None, unix_s: float | None = None) -> int:
    """A vehicle's first timestamp: ArduPilot takes its stored one plus a minute (it stores
    it every 30 s, so nothing it accepted before a reboot is accepted again as a new
    stream), and the clock once it has GPS time; here the later of the two."""
    now = mavlink_timestamp(unix_s)
    stored = store.load() if store is not None else None
    return now if stored is None else max(now, stored + 1 + NEW_STREAM_WINDOW)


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

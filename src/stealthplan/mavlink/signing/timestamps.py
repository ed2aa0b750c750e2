"""MAVLink 2 signing timestamps: 10 us units since 2015, the persistent store that keeps a
restarted sender from reusing one, and a vehicle's first timestamp."""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ...errors import InputError
from .keys import SigningKey

#: Environment variable naming the directory of the persistent timestamps.
STATE_DIR_ENV = "STEALTHPLAN_SIGNING_STATE_DIR"
EPOCH_2015_UNIX_S = 1420070400
TICKS_PER_S = 100_000  # the timestamp's unit is 10 us
MAX_TIMESTAMP = (1 << 48) - 1
#: A stream not seen before is accepted if at most this far behind our timestamp (60 s).
NEW_STREAM_WINDOW = 60 * TICKS_PER_S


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

def vehicle_timestamp(store: TimestampStore | None, unix_s: float | None = None) -> int:
    """A vehicle's first timestamp: ArduPilot takes its stored one plus a minute (it stores
    it every 30 s, so nothing it accepted before a reboot is accepted again as a new
    stream), and the clock once it has GPS time; here the later of the two."""
    now = mavlink_timestamp(unix_s)
    stored = store.load() if store is not None else None
    return now if stored is None else max(now, stored + 1 + NEW_STREAM_WINDOW)

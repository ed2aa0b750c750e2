"""MAVLink 2 signing keys: the key file (32 raw bytes or 64 hex digits, refused when group
or others can read it), its fingerprint, and where it is found."""

from __future__ import annotations

import hashlib
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import InputError

#: Environment variable naming the key file when ``--signing-key`` is not given (for CI).
KEY_FILE_ENV = "STEALTHPLAN_SIGNING_KEY_FILE"
KEY_BYTES = 32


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

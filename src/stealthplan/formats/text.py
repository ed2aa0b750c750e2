"""What the file formats share: atomic writes, reading a text file, and the shortest float
text that reads back to the same number (a double, or MAVLink's float32)."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

from ..errors import InputError


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temp file in the same directory, then
    ``os.replace``, so readers never see a partial file."""
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                               dir=target.parent if str(target.parent) else ".")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def read_text(path: str | os.PathLike[str]) -> str:
    """A UTF-8 text file's content; :class:`InputError` if unreadable, empty or not UTF-8."""
    name = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=name) from exc
    if not data.strip():
        raise InputError("file is empty", file=name, key="line 1")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", file=name) from exc


def format_float(x: float) -> str:
    """Shortest text that parses back to exactly ``x``, without exponent ("25.0", "-1.5")."""
    if math.isnan(x):
        return "nan"
    r = repr(float(x))
    if "e" not in r and "E" not in r:
        return r
    import numpy as np  # only for the rare exponent case

    return str(np.format_float_positional(x, unique=True, trim="0"))


def format_float32(x: float) -> str:
    """Shortest text that reads back (as pymavlink and QGC read it: a double, then MAVLink's
    float32) to the same float32 as ``x``, without exponent: "360.84" for the float32 nearest
    360.84, which :func:`format_float` writes as "360.8399963378906". Values beyond the
    float32 range, which MAVLink cannot carry, keep :func:`format_float`'s text."""
    if math.isnan(x):
        return "nan"
    import numpy as np

    with np.errstate(over="ignore"):
        f = np.float32(x)
    if not np.isfinite(f):
        return format_float(x)
    return str(np.format_float_positional(f, unique=True, trim="0"))

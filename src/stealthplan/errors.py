"""Exception hierarchy. Each error knows its CLI exit code (SPEC section 4)."""

from __future__ import annotations


class StealthplanError(Exception):
    """Root of every error stealthplan raises on purpose."""

    exit_code = 1


class InputError(StealthplanError, ValueError):
    """Bad user input in a file: names the file and the key (or line) at fault. Exit 2."""

    exit_code = 2

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None) -> None:
        self.file = file
        self.key = key
        self.detail = message
        where = ": ".join(p for p in (file, key) if p)
        super().__init__(f"{where}: {message}" if where else message)


class ScenarioError(InputError):
    """A scenario TOML value is missing, unknown, of the wrong type or out of range."""


class TerrainError(InputError):
    """A terrain file cannot be used (corrupt, unusable CRS, NODATA everywhere, ...)."""


class ResourceError(StealthplanError):
    """A plan would need more memory than allowed. Exit 2: the input must be coarsened."""

    exit_code = 2


class NoPathError(StealthplanError):
    """No feasible path or trajectory exists; the message says what blocks it. Exit 3."""

    exit_code = 3


class LinkError(StealthplanError):
    """Vehicle or link failure (timeout, NACK, mismatch). Exit 4.

    ``result`` is a MAV_MISSION_RESULT name or a short tag ("timeout", "mismatch"),
    ``stage`` the protocol step ("count", "item", "ack", "download", "verify"),
    ``seq`` the item concerned, if any.
    """

    exit_code = 4

    def __init__(
        self, message: str, *, result: str = "", stage: str = "", seq: int | None = None
    ) -> None:
        self.result = result
        self.stage = stage
        self.seq = seq
        super().__init__(message)


class RollingError(LinkError):
    """A rolling upload that cannot go on (exit 4); the message says where the vehicle holds."""


class ClusterError(StealthplanError):
    """The Dask cluster cannot be reached, lost its workers or its scheduler. Exit 4, as a
    link failure: the address is in the message."""

    exit_code = 4


class MissingExtraError(StealthplanError):
    """An option needs an optional dependency that is not installed. Exit 2: the message
    names the command that installs it."""

    exit_code = 2

    def __init__(self, option: str, extra: str, module: str) -> None:
        self.option = option
        self.extra = extra
        self.module = module
        super().__init__(f"{option} needs the '{extra}' extra ({module} is not installed): "
                         f"pip install 'stealthplan[{extra}]'")

"""Whole missions: the mission list, then fence and rally (when present), each uploaded and
verified; on failure, what the vehicle then holds, read back (and optionally cleared)."""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..errors import LinkError
from ..mavlink import mavlink
from ..mission import (
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    Mission,
    MissionItem,
)
from .commands import clear
from .connection import Link, open_link
from .download import download
from .transfer import (
    DEFAULT_ITEM_TIMEOUT_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    Progress,
    TransferError,
    mission_type_name,
    mission_type_of,
)
from .upload import UploadResult, upload
from .verify import read_back

if TYPE_CHECKING:
    from ..mavlink.signing import SigningKey


@dataclass(frozen=True)
class UploadReport:
    """What ``upload_mission`` put on the vehicle: one UploadResult per list sent."""

    results: tuple[UploadResult, ...]
    duration_s: float
    target_system: int
    target_component: int

    @property
    def items(self) -> int:
        return sum(r.count for r in self.results)


def mission_lists(mission: Mission) -> list[tuple[int, tuple[MissionItem, ...]]]:
    """(mission_type, items) of each list ``mission`` uploads: the mission, then fence and
    rally when present."""
    out = [(MAV_MISSION_TYPE_MISSION, mission.items)]
    if mission.fence:
        out.append((MAV_MISSION_TYPE_FENCE, mission.fence))
    if mission.rally:
        out.append((MAV_MISSION_TYPE_RALLY, mission.rally))
    return out


@contextmanager
def _opened(target: str | Link, *, connect_timeout_s: float, target_system: int | None,
            target_component: int | None, signing_key: SigningKey | None) -> Iterator[Link]:
    """The link to ``target``, closed after if opened here; a LinkError leaving the block is
    explained by the link and names the other autopilots heard."""
    link, owned = open_link(target, connect_timeout_s=connect_timeout_s,
                            target_system=target_system, target_component=target_component,
                            signing_key=signing_key)
    try:
        yield link
    except LinkError as exc:
        err = link.name_others(link.explain(exc))
        if err is exc:
            raise
        raise err from exc
    finally:
        if owned:
            link.close()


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
    signing_key: SigningKey | None = None,
) -> UploadReport:
    """Upload a Mission's items, then its fence and rally lists (when present), each verified.

    ``target`` is a connection string or an open Link. On failure the vehicle is read back
    to learn what it now holds, the LinkError message says so, and with
    ``clear_on_failure`` the failed list is cleared (and that is read back too).
    ``signing_key`` signs a link opened here (``connect``); an open Link is as it was opened.
    """
    with _opened(target, connect_timeout_s=connect_timeout_s, target_system=target_system,
                 target_component=target_component, signing_key=signing_key) as link:
        t0 = time.monotonic()
        lists = mission_lists(mission)
        total = sum(len(items) for _, items in lists)
        done = 0
        results: list[UploadResult] = []
        timeouts: dict[str, Any] = dict(item_timeout_s=item_timeout_s,
                                        count_timeout_s=count_timeout_s, retries=retries)
        for mtype, items in lists:
            offset = done

            def prog(sent: int, _n: int, offset: int = offset) -> None:
                if progress is not None:
                    progress(offset + sent, total)

            left = None if timeout_s is None else max(0.1, timeout_s - (time.monotonic() - t0))
            try:
                results.append(upload(link, items, mission_type=mtype, timeout_s=left,
                                      verify=verify, check_home=check_home, progress=prog,
                                      **timeouts))
            except LinkError as exc:
                raise after_failure(link, exc, mtype, items, clear_on_failure=clear_on_failure,
                                    check_home=check_home, **timeouts) from exc
            done += len(items)
        return UploadReport(
            results=tuple(results), duration_s=time.monotonic() - t0,
            target_system=link.target_system, target_component=link.target_component,
        )


def cancel_and_settle(link: Link, mission_type: int, *, quiet_s: float = 1.2,
                      limit_s: float = 6.0) -> None:
    """End the vehicle's side of a failed transfer before reading it back: send MISSION_ACK
    OPERATION_CANCELLED, then wait until it has asked for no item for ``quiet_s``. A vehicle
    still inside its own transfer timeout (MAVSDK stores the prefix it received when that
    runs out, up to ~2.5 s later) would otherwise change its list after the read-back."""
    link.send("mission_ack", mavlink.MAV_MISSION_OPERATION_CANCELLED, mission_type)
    end = time.monotonic() + limit_s
    quiet_until = time.monotonic() + quiet_s
    while time.monotonic() < min(quiet_until, end):
        msg = link.recv(0.05)
        if (msg is not None and msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")
                and mission_type_of(msg) == mission_type):
            quiet_until = time.monotonic() + quiet_s


def after_failure(
    link: Link,
    exc: LinkError,
    mission_type: int,
    items: Sequence[MissionItem],
    *,
    clear_on_failure: bool,
    check_home: bool,
    item_timeout_s: float,
    count_timeout_s: float,
    retries: int,
) -> LinkError:
    """A LinkError whose message ends with what a read-back finds on the vehicle."""
    kind = mission_type_name(mission_type)
    timeouts: dict[str, Any] = dict(item_timeout_s=item_timeout_s,
                                    count_timeout_s=count_timeout_s, retries=retries)

    def holds() -> str:
        return read_back(link, items, mission_type=mission_type, check_home=check_home,
                         timeout_s=30.0, **timeouts).holds(kind)

    failure = exc.failure if isinstance(exc, TransferError) else str(exc)
    if exc.result == "timeout" and exc.stage in ("count", "item", "ack"):
        # we gave up, the vehicle may not have (a NACK already ended its side)
        cancel_and_settle(link, mission_type)
    # A read-back is better knowledge than the protocol's promise; after a failed
    # verify the error already says what the read-back found.
    note = exc.holds if exc.stage == "verify" and isinstance(exc, TransferError) else holds()
    if clear_on_failure:
        try:
            clear(link, mission_type, timeout_s=count_timeout_s, retries=retries)
            note = f"{note}; cleared the {kind}, then {holds()}"
        except LinkError as err:
            note = f"{note}; clearing failed: {err}, then {holds()}"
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
    signing_key: SigningKey | None = None,
) -> Mission:
    """Read mission, fence and rally lists into a Mission (home from mission item 0).

    A vehicle that refuses fence or rally transfers (MAV_MISSION_UNSUPPORTED, or no answer)
    gives empty lists for them; the mission list itself must download.
    """
    kw: dict[str, Any] = dict(timeout_s=timeout_s, item_timeout_s=item_timeout_s,
                              count_timeout_s=count_timeout_s, retries=retries)
    with _opened(target, connect_timeout_s=connect_timeout_s, target_system=target_system,
                 target_component=target_component, signing_key=signing_key) as link:
        items = download(link, mission_type=MAV_MISSION_TYPE_MISSION, progress=progress, **kw)
        extra: dict[int, list[MissionItem]] = {}
        for mtype in (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY):
            try:
                extra[mtype] = download(link, mission_type=mtype, **kw)
            except LinkError:
                extra[mtype] = []
    home = items[0] if items else None
    return Mission(
        items=tuple(items),
        home_lat_deg=home.lat_deg if home else 0.0,
        home_lon_deg=home.lon_deg if home else 0.0,
        home_alt_m=home.alt_m if home else 0.0,
        fence=tuple(extra[MAV_MISSION_TYPE_FENCE]),
        rally=tuple(extra[MAV_MISSION_TYPE_RALLY]),
    )

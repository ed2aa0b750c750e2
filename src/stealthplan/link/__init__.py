"""Ground-station side of the MAVLink mission protocol over any pymavlink connection.

The only part of the core that touches the network. Upload, download, verify, clear,
set-current and mission start for mission, fence and rally lists (SPEC sections 4 and 6),
following the MAVLink developer guide's mission protocol: the vehicle pulls items with
MISSION_REQUEST_INT (or legacy MISSION_REQUEST), every message that needs an answer is
resent after a timeout, at most ``retries`` times in a row, and an upload counts as done only
after MISSION_ACK ACCEPTED and, with ``verify``, a read-back that matches.

Modules, in the order a message meets them:

- ``connection``: ``connect`` (the one place a link is opened), ``Link`` (sends under one
  lock, the one receive path ``recv_any`` with its ``_accept`` hook, ``recv`` that passes
  only the target's messages, GCS heartbeats);
- ``target``: which autopilot is the target on a shared link (never a guess);
- ``rtt``: round-trip estimates and retransmission timeouts (RFC 6298);
- ``pacing``: what the vehicle does (its re-request timer, how it serves downloads);
- ``transfer``: the state-machine frame (``Transfer``, ``Step``, ``run``), timeouts, names;
- ``upload`` / ``download``: the two list transfers as state machines;
- ``commands``: one request/reply helper for clear, set-current and mission start;
- ``wire`` / ``verify``: item encoding, the comparison rules, the read-back step;
- ``missions``: whole missions (mission, fence, rally) and what a failure leaves behind.
"""

from ..errors import LinkError
from ..mavlink.wire import item_from_msg
from .commands import clear, request, set_current, start_mission
from .connection import Link, LinkStats, connect
from .download import Download, DownloadPhase, download
from .missions import UploadReport, download_mission, mission_lists, upload_mission
from .pacing import VehicleTimer
from .rtt import RttEstimator
from .target import AmbiguousTargetError, Autopilot
from .transfer import (
    DEFAULT_ITEM_TIMEOUT_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    MISSION_TYPE_NAMES,
    Progress,
    Step,
    Transfer,
    TransferError,
    mission_type_name,
    result_name,
)
from .upload import Upload, UploadPhase, UploadResult, upload
from .verify import (
    ALT_TOLERANCE_M,
    LATLON_TOLERANCE_E7,
    ReadBack,
    compare_items,
    item_difference,
    read_back,
)

__all__ = [
    "ALT_TOLERANCE_M",
    "AmbiguousTargetError",
    "Autopilot",
    "DEFAULT_ITEM_TIMEOUT_S",
    "DEFAULT_RETRIES",
    "DEFAULT_TIMEOUT_S",
    "LATLON_TOLERANCE_E7",
    "MISSION_TYPE_NAMES",
    "Download",
    "DownloadPhase",
    "Link",
    "LinkError",
    "LinkStats",
    "Progress",
    "ReadBack",
    "RttEstimator",
    "Step",
    "Transfer",
    "TransferError",
    "Upload",
    "UploadPhase",
    "UploadReport",
    "UploadResult",
    "VehicleTimer",
    "clear",
    "compare_items",
    "connect",
    "download",
    "download_mission",
    "item_difference",
    "item_from_msg",
    "mission_lists",
    "mission_type_name",
    "read_back",
    "request",
    "result_name",
    "set_current",
    "start_mission",
    "upload",
    "upload_mission",
]

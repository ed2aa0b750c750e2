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

The concept in three rooms: ``keys`` (the key file), ``timestamps`` (the persistent
timestamp) and ``check`` (the signature check, its counters and the diagnosis); the exchange
that puts a key on a vehicle is link/setup_signing.py.
"""


from .check import ARDUPILOT_UNSIGNED_OK as ARDUPILOT_UNSIGNED_OK
from .check import BAD_SIGNATURE as BAD_SIGNATURE
from .check import GCS_UNSIGNED_OK as GCS_UNSIGNED_OK
from .check import MAX_STREAMS as MAX_STREAMS
from .check import MSG_ID_RADIO as MSG_ID_RADIO
from .check import MSG_ID_RADIO_STATUS as MSG_ID_RADIO_STATUS
from .check import MSG_ID_STATUSTEXT as MSG_ID_STATUSTEXT
from .check import REPLAYED as REPLAYED
from .check import SIGNING_FAILURE as SIGNING_FAILURE
from .check import STALE as STALE
from .check import TOO_MANY_STREAMS as TOO_MANY_STREAMS
from .check import UNSIGNED as UNSIGNED
from .check import Signing as Signing
from .check import SigningStats as SigningStats
from .check import SourceCounts as SourceCounts
from .check import apply_to as apply_to
from .check import explain as explain
from .check import setup_signing_message as setup_signing_message
from .check import signing_of as signing_of
from .keys import KEY_BYTES as KEY_BYTES
from .keys import KEY_FILE_ENV as KEY_FILE_ENV
from .keys import SigningKey as SigningKey
from .keys import key_path as key_path
from .keys import load_key as load_key
from .keys import resolve_key as resolve_key
from .timestamps import EPOCH_2015_UNIX_S as EPOCH_2015_UNIX_S
from .timestamps import MAX_TIMESTAMP as MAX_TIMESTAMP
from .timestamps import NEW_STREAM_WINDOW as NEW_STREAM_WINDOW
from .timestamps import STATE_DIR_ENV as STATE_DIR_ENV
from .timestamps import TICKS_PER_S as TICKS_PER_S
from .timestamps import TimestampStore as TimestampStore
from .timestamps import default_state_dir as default_state_dir
from .timestamps import mavlink_timestamp as mavlink_timestamp
from .timestamps import vehicle_timestamp as vehicle_timestamp

"""SETUP_SIGNING: put a MAVLink 2 signing key on a vehicle over a trusted (wired) link, as
MAVProxy's ``signing setup`` does. The key and timestamp handling is :mod:`stealthplan.signing`;
this is the exchange with the vehicle, so it lives on the link side (``signing`` imports no
link code)."""

from __future__ import annotations

import time
from dataclasses import dataclass

from ..errors import InputError, LinkError
from ..mavlink.signing import (
    GCS_UNSIGNED_OK,
    MSG_ID_STATUSTEXT,
    SigningKey,
    TimestampStore,
    apply_to,
    setup_signing_message,
)
from .connection import connect


@dataclass(frozen=True)
class SetupResult:
    """What ``put_key_on_vehicle`` did: the target, the key's fingerprint, the vehicle's
    first timestamp sent, how many SETUP_SIGNING it took."""

    target_system: int
    target_component: int
    fingerprint: str
    initial_timestamp: int
    attempts: int


def put_key_on_vehicle(
    url: str,
    key: SigningKey,
    *,
    current_key: SigningKey | None = None,
    timeout_s: float = 10.0,
    answer_timeout_s: float = 1.5,
    retries: int = 4,
    target_system: int | None = None,
    target_component: int | None = None,
) -> SetupResult:
    """Send SETUP_SIGNING with ``key`` to the vehicle on ``url`` (as MAVProxy's ``signing
    setup``: target ids, the 32 key bytes, an initial timestamp of ``max(now, stored + 1)``)
    and succeed once the vehicle's messages arrive correctly signed with ``key``.

    The message itself goes out unsigned, or signed with ``current_key`` (a vehicle that has
    a key ignores an unsigned SETUP_SIGNING, except on ArduPilot's USB port). It carries the
    secret in clear: run it over a trusted, wired link only. Raises LinkError (exit 4).
    """
    if key.disables:
        raise InputError("an all-zero key turns signing off; refusing to send it",
                         file=str(key.path) if key.path else None)
    link = connect(url, timeout_s=timeout_s, target_system=target_system,
                   target_component=target_component, signing_key=current_key)
    store = TimestampStore.for_key(key)
    texts: list[str] = []
    first_signs = link.vehicle_signs
    try:
        ts = store.next_timestamp()
        msg = setup_signing_message(link.conn, key, target_system=link.target_system,
                                    target_component=link.target_component,
                                    initial_timestamp=ts)
        for attempt in range(1, retries + 2):
            # send under the current signing state, then listen with the new key
            if current_key is not None:
                assert link.signing is not None
                link.signing.allow_unsigned = GCS_UNSIGNED_OK | {MSG_ID_STATUSTEXT}
                link.signing.rekey(current_key, timestamp=0)
            elif link.signing is not None:
                link.signing.detach()
                link.signing = None
            link.send_raw(msg)
            if link.signing is None:
                # the vehicle's STATUSTEXT (why it refused) still comes the old way
                link.signing = apply_to(link.conn, key, store=store, initial_timestamp=ts,
                                        allow_unsigned=GCS_UNSIGNED_OK | {MSG_ID_STATUSTEXT})
            else:
                link.signing.rekey(key, timestamp=ts)
                link.signing.store = store
            deadline = time.monotonic() + answer_timeout_s
            while (left := deadline - time.monotonic()) > 0:
                m = link.recv(left)
                if m is None:
                    continue
                if m.get_type() == "STATUSTEXT":
                    texts.append(str(m.text))
                if getattr(m, "_signed", False):
                    return SetupResult(link.target_system, link.target_component,
                                       key.fingerprint, ts, attempt)
        said = f" (it said: {'; '.join(dict.fromkeys(texts))})" if texts else ""
        hint = (": it signed its messages before with a key we do not hold, and a vehicle "
                "with a key ignores an unsigned SETUP_SIGNING; give that key with "
                "--current-key, or set the key over USB"
                if first_signs and current_key is None else "")
        raise LinkError(
            f"the vehicle (system {link.target_system}) did not start signing with key "
            f"{key.fingerprint} after {retries + 1} SETUP_SIGNING{said}{hint}",
            result="signing", stage="setup-signing")
    finally:
        link.close()

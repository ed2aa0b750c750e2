"""Retransmission timeouts from measured round trips, as TCP computes them (RFC 6298).

SRTT and RTTVAR are smoothed from request-to-answer samples (alpha 1/8, beta 1/4); the
timeout is RTO = SRTT + max(G, 4 RTTVAR), clamped to [floor, ceiling]. Karn's rule: a
request that was sent more than once gives no sample (which copy was answered is unknown).
Without samples the timeout is RFC 6298's initial 1 s (at most the ceiling), doubled by each
expiry up to the ceiling (RFC 6298 section 5.5). With samples, a departure from RFC 6298:
the first ``FREE_EXPIRIES`` expiries in a row keep the timeout and only the later ones double
it (the link loses messages; a congested TCP path is not what a MAVLink request meets). A
clean sample, or progress (``progressed``), ends the back-off.

The ceiling is the devguide's timeout for the message concerned (1.5 s for a list or
command, 0.25 s for an item), so a silent link is never waited on longer than the devguide
says; a good link is waited on only a few round trips.
"""

from __future__ import annotations

from dataclasses import dataclass

ALPHA = 1 / 8
BETA = 1 / 4
K = 4
#: Clock granularity G (s): the vehicle's own loop (ArduPilot 50-400 Hz) and ours (5 ms).
GRANULARITY_S = 0.01
#: Timeout before the first sample (s), RFC 6298's initial RTO (at most the ceiling).
INITIAL_S = 1.0
#: Never resend sooner than this (s): a scheduler hiccup on a busy ground station is longer
#: than a loopback round trip, and a resend it causes costs the vehicle a duplicate.
FLOOR_S = 0.02
#: Back-offs ended by progress alone (``progressed``) before a clean sample must come.
RESETS_UNSAMPLED = 16
#: Expiries in a row that keep a measured RTO before it doubles. A lost message, not a slow
#: vehicle, is what times out a request waited on for several round trips: at 20 % loss
#: each way 36 % of requests time out once and 13 % twice by loss alone. Doubling from the
#: first expiry made those waits 2 and 4 times the RTO; a PX4's stop-and-wait read-back of
#: 500 items at 20 % loss took 13.2-20.0 s that way and 7.6-9.3 s with 2 here.
FREE_EXPIRIES = 2


@dataclass
class RttEstimator:
    """Smoothed round trip of one link (mutable, one per Link)."""

    srtt_s: float | None = None
    rttvar_s: float = 0.0
    samples: int = 0
    backoff: int = 0
    unsampled_resets: int = 0

    def sample(self, rtt_s: float) -> None:
        """Add one round trip of a request sent once (Karn's rule is the caller's)."""
        r = max(0.0, rtt_s)
        if self.srtt_s is None:
            self.srtt_s = r
            self.rttvar_s = r / 2
        else:
            self.rttvar_s = (1 - BETA) * self.rttvar_s + BETA * abs(self.srtt_s - r)
            self.srtt_s = (1 - ALPHA) * self.srtt_s + ALPHA * r
        self.samples += 1
        self.backoff = 0
        self.unsampled_resets = 0

    def progressed(self) -> None:
        """The vehicle asked for an item it had not asked for before: the link carries
        again, so the back-off ends, as TCP's does on an ACK of new data (the estimate
        itself waits for a clean sample, Karn's rule). Only ``RESETS_UNSAMPLED`` times in
        a row without a clean sample: a vehicle slower than the timeout has every item
        resent, never gives a clean sample, and would be resent to for ever; the back-off
        then grows until it waits long enough to be measured."""
        if self.backoff and self.unsampled_resets < RESETS_UNSAMPLED:
            self.unsampled_resets += 1
            self.backoff = 0

    def expired(self) -> None:
        """A timeout ran out: once ``FREE_EXPIRIES`` have in a row (at once without a sample),
        the next ones are twice as long each time (up to the ceiling)."""
        self.backoff = min(self.backoff + 1, 8 + FREE_EXPIRIES)

    def rto(self, ceiling_s: float, *, floor_s: float = FLOOR_S) -> float:
        """The retransmission timeout (s), at most ``ceiling_s``."""
        if self.srtt_s is None:
            return min(ceiling_s, INITIAL_S * 2 ** min(self.backoff, 8))
        base = max(floor_s, self.srtt_s + max(GRANULARITY_S, K * self.rttvar_s))
        return min(ceiling_s, base * 2 ** max(0, self.backoff - FREE_EXPIRIES))

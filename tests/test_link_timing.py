"""The link's timing rules as pure functions: RFC 6298 retransmission timeouts and the
vehicle's re-request timer (issue 16 section 3). No sockets, no clocks."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from stealthplan.link.pacing import SILENCE_FACTOR, VehicleTimer
from stealthplan.link.rtt import FLOOR_S, FREE_EXPIRIES, INITIAL_S, RttEstimator
from stealthplan.mavlink import mavlink


def test_rto_follows_rfc6298() -> None:
    est = RttEstimator()
    assert est.rto(1.5) == INITIAL_S  # no sample yet: RFC 6298's initial 1 s
    assert est.rto(0.25) == 0.25  # ... never above the devguide ceiling
    est.expired()
    assert est.rto(5.0) == 2 * INITIAL_S  # ... doubled at once while nothing is measured
    est.backoff = 0
    est.sample(0.2)  # first sample: SRTT = R, RTTVAR = R / 2
    assert (est.srtt_s, est.rttvar_s) == (0.2, 0.1)
    assert est.rto(1.5) == pytest.approx(0.2 + 4 * 0.1)
    est.sample(0.1)  # RTTVAR = 3/4 RTTVAR + 1/4 |SRTT - R|, then SRTT = 7/8 SRTT + 1/8 R
    assert est.rttvar_s == pytest.approx(0.75 * 0.1 + 0.25 * 0.1)
    assert est.srtt_s == pytest.approx(0.875 * 0.2 + 0.125 * 0.1)
    assert est.rto(1.5) == pytest.approx(est.srtt_s + 4 * est.rttvar_s)


def test_backoff_doubles_to_the_ceiling_and_a_sample_resets_it() -> None:
    est = RttEstimator()
    est.sample(0.05)
    base = est.rto(1.5)
    for _ in range(FREE_EXPIRIES):  # lost messages, not a slow vehicle: the RTO stays
        est.expired()
        assert est.rto(1.5) == pytest.approx(base)
    est.expired()
    assert est.rto(1.5) == pytest.approx(2 * base)
    est.expired()
    assert est.rto(1.5) == pytest.approx(4 * base)
    for _ in range(10):
        est.expired()
    assert est.rto(1.5) == 1.5
    est.sample(0.05)
    assert est.rto(1.5) < 2 * base


@given(st.lists(st.floats(0.0, 2.0), min_size=1, max_size=50), st.floats(0.05, 3.0))
def test_rto_is_within_floor_and_ceiling(samples: list[float], ceiling: float) -> None:
    est = RttEstimator()
    for r in samples:
        est.sample(r)
    rto = est.rto(ceiling)
    assert min(FLOOR_S, ceiling) <= rto <= ceiling
    # never sooner than the smoothed round trip (below the ceiling)
    assert rto >= min(ceiling, est.srtt_s or 0.0)


def heartbeat(autopilot: int) -> SimpleNamespace:
    return SimpleNamespace(autopilot=autopilot)


def test_vehicle_timer_prior_by_autopilot() -> None:
    ardupilot = VehicleTimer.for_heartbeat(heartbeat(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA), 1.5)
    mavsdk = VehicleTimer.for_heartbeat(heartbeat(mavlink.MAV_AUTOPILOT_GENERIC), 1.5)
    px4 = VehicleTimer.for_heartbeat(heartbeat(mavlink.MAV_AUTOPILOT_PX4), 1.5)
    other = VehicleTimer.for_heartbeat(heartbeat(mavlink.MAV_AUTOPILOT_INVALID), 1.5)
    # PX4's MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT (250 ms); an unknown autopilot: the default
    assert (ardupilot.timer_s, mavsdk.timer_s, px4.timer_s, other.timer_s) == (1.0, 0.5, 0.25,
                                                                               1.5)
    assert ardupilot.stateless_downloads and not mavsdk.stateless_downloads
    assert mavsdk.request_floor_s > ardupilot.request_floor_s
    assert mavsdk.silence_s() == SILENCE_FACTOR * 0.5
    # PX4 keeps a pointer (not stateless) but answers a repeated request for the item it
    # last sent as often as it comes: its requests are resent soonest, and a stuck
    # download never walks back on it (that request would abort it); MAVSDK's does
    assert not px4.stateless_downloads and px4.repeats_answered
    assert px4.request_floor_s < ardupilot.request_floor_s < mavsdk.request_floor_s
    assert mavsdk.walks_pointer and not px4.walks_pointer and not ardupilot.walks_pointer
    # only PX4 ignores an upload item it did not ask for: only it is sent items ahead
    assert px4.ignores_unasked_items
    assert not (ardupilot.ignores_unasked_items or mavsdk.ignores_unasked_items
                or other.ignores_unasked_items)


def test_vehicle_timer_learns_the_shortest_re_request() -> None:
    t = VehicleTimer(prior_s=1.5)
    t.request(0, 5, 10.0)
    t.request(0, 5, 10.05)  # a duplicated packet, not the timer
    assert t.measured_s is None and t.timer_s == 1.5
    t.request(0, 5, 10.75)  # 0.7 s after the last request for item 5
    t.request(0, 6, 11.0)
    t.request(0, 6, 12.4)  # a lost re-request makes an interval longer, never shorter
    assert t.measured_s == pytest.approx(0.7)
    t.new_transfer()
    t.request(0, 5, 20.0)  # a new transfer: item 5 again is not a re-request
    assert t.measured_s == pytest.approx(0.7)


@given(held=st.integers(0, 5000), step=st.integers(0, 200))
def test_a_stuck_walk_goes_back_in_rounds_that_cover_every_depth(held: int, step: int) -> None:
    # MAVSDK's pointer may sit any number of items back: each round of the walk goes 1, 2,
    # 4, ... items back within what is held and then asks the item itself, and round again
    from stealthplan.link.download import walk_back

    back = walk_back(held, step)
    assert 0 <= back <= held
    depth = max(1, held.bit_length())
    one_round = [walk_back(held, step - step % (depth + 1) + j) for j in range(depth + 1)]
    assert one_round[-1] == 0  # the item itself ends the round
    if held:
        # 1, 2, 4, ... the deepest reaches at least half of what is held
        assert one_round[:-1] == [min(2**j, held) for j in range(depth)]
        assert 2 * max(one_round) > held
    assert walk_back(held, step + depth + 1) == back  # the rounds repeat


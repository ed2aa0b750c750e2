"""``guard --rolling`` end to end (issue 25 item 5): table1's route on a vehicle that stores a
third of it, fed window by window by the real CLI (a subprocess), and a radar popping up on the
route ahead. The guard hands the re-plan to the feed as the new route ahead. Checked: the
flown sequence equals the new route (``route.waypoints``) item by item, with no hold, no mode
change and no mixed list, and the flown track stays out of the pop-up's coverage by the
planner's fields and by an independent line of sight on the DEM."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from harness.los import sightings
from harness.rolling_sim import NAV, Sim, flown_as_route
from stealthplan.formats import waypoints
from stealthplan.pipeline import plan_mission
from stealthplan.radar import Radar
from stealthplan.reach import extend_risk_field
from stealthplan.scenario import load_scenario
from stealthplan.vehicle import FlightParams

ROOT = Path(__file__).resolve().parent.parent
TABLE1 = ROOT / "missions" / "table1.toml"


def _at(poly: np.ndarray, fraction: float) -> np.ndarray:
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))])
    s = fraction * cum[-1]
    k = int(np.clip(np.searchsorted(cum, s) - 1, 0, len(poly) - 2))
    t = (s - cum[k]) / max(cum[k + 1] - cum[k], 1e-9)
    return np.asarray(poly[k] + t * (poly[k + 1] - poly[k]))


@settings(max_examples=60, deadline=None)
@given(n=st.integers(4, 40), flying=st.integers(1, 39), need=st.floats(0.0, 5000.0),
       dos=st.sets(st.integers(1, 39), max_size=8))
def test_departure_is_a_waypoint_far_enough_ahead(n: int, flying: int, need: float,
                                                 dos: set[int]) -> None:
    """departure_index: k - 1 is a positioned waypoint at least ``need`` ahead of the
    aircraft and MIN_AHEAD items past the one flown; no earlier index qualifies."""
    from stealthplan.mission import MAV_CMD_DO_CHANGE_SPEED, MissionItem
    from stealthplan.replan.rolling import MIN_AHEAD, departure_index

    assume(flying < n)
    route = [MissionItem(seq=i, command=MAV_CMD_DO_CHANGE_SPEED if i in dos else 16)
             for i in range(n)]
    xy = {i: np.array([300.0 * i, 0.0]) for i in range(1, n) if i not in dos}
    cum = np.array([300.0 * max(j for j in [0, *xy] if j <= i) for i in range(n)])
    along = 300.0 * flying - 100.0
    k = departure_index(route, xy, cum, flying=flying, along_m=along, need_m=need)

    def ok(k: int) -> bool:
        return (k >= flying + MIN_AHEAD and (k - 1) in xy and cum[k - 1] - along >= need
                and any(i in xy for i in range(1, k - 1)))

    if k is None:
        assert not any(ok(j) for j in range(2, n))
    else:
        assert ok(k) and not any(ok(j) for j in range(2, k))


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_guard_rolling_takes_a_replan_as_the_route_ahead(tmp_path: Path, autopilot: str) -> None:
    sc = load_scenario(TABLE1)
    base = plan_mission(sc)
    world = base.world
    route_xy = np.array(base.waypoints_xy_m)
    pop = _at(route_xy, 0.68)
    radar = Radar(x_m=float(pop[0]), y_m=float(pop[1]), range_m=800.0, height_agl_m=15.0,
                  name="pop-up")
    risk = extend_risk_field(world.risk, [radar])
    dense = np.vstack([_at(route_xy, f) for f in np.linspace(0.0, 1.0, 2000)])
    assert risk.is_high_risk(dense[:, 0], dense[:, 1]).any()  # the premise: the route is seen
    lat, lon = world.terrain.frame.point_to_wgs84(*pop)
    params = FlightParams(speed_mps=sc.flight.speed_mps, max_bank_deg=sc.flight.max_bank_deg,
                          dt_s=0.1)
    n_items = len(base.mission.items)
    sim = Sim(autopilot, n_items // 3, time_scale=30.0, flight_params=params)
    threats, out = tmp_path / "threats", tmp_path / "guard"
    threats.mkdir()
    try:
        cmd = [sys.executable, "-m", "stealthplan.cli", "guard", str(TABLE1), "--connect",
               sim.url, "--threats", str(threats), "--out", str(out), "--rolling",
               "--no-plot", "--max-replans", "1"]
        proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
        assert proc.stderr is not None
        lines = []
        for line in proc.stderr:  # the feed has started and the threats are watched
            lines.append(line)
            if line.startswith("window 1:"):
                break
        (threats / "popup.toml").write_text(
            f'[[radar]]\nname = "pop-up"\nlat = {lat:.9f}\nlon = {lon:.9f}\n'
            "height_agl_m = 15.0\ndetection_range_m = 800.0\n")
        err = "".join(lines) + proc.communicate(timeout=400)[1]
        assert proc.returncode == 0, err
        assert "Traceback" not in err and "departs at item" in err, err
        sim.fly_out(120.0)
        f = sim.vehicle.flight
        assert f is not None and f.done and f.holding is None
        new = list(waypoints.read(out / "001-popup" / "route.waypoints").items)
        assert len(new) != n_items or any(a != b for a, b in zip(new, base.mission.items,
                                                                strict=True))
        # every NAV item of the new route, flown in order: the old route up to the departure,
        # then the detour, then the old route again from where the detour rejoins it
        assert flown_as_route(sim, new) == len([it for it in new[1:] if it.command in NAV])
        report = json.loads((out / "001-popup" / "report.json").read_text())
        assert report["replan"]["popup_radars"] == ["pop-up"]
        # the route's waypoints, up to the last one (table1 ends in RTL: its straight leg
        # home is the plan's own warning, not the route)
        t_last = max(t for t, _, it in f.reached_items if it.command == 16)
        track = [p for p in f.track if p.t_s <= t_last]
        x, y = world.terrain.frame.from_wgs84([p.lat_deg for p in track],
                                              [p.lon_deg for p in track])
        xy = np.column_stack([x, y])
        assert float(risk.per_radar_at(xy[:, 0], xy[:, 1])[-1].max()) < 1.0
        rows, cols = world.terrain.shape
        r, c = world.terrain.cell_of(xy[:, 0], xy[:, 1])
        r, c = np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)  # turns overshooting the edge
        assert world.flyable[r, c].all(), "flown over unflyable terrain"
        assert not risk.high_risk[r, c].any(), "flown into a radar's coverage"
        xyz = np.column_stack([xy, [p.alt_m for p in track]])
        seen = sightings(world.terrain.elevation_m, world.terrain.cell_size_m, risk.radars, xyz,
                         high_risk_ratio=risk.high_risk_ratio, clear_margin_m=2.0)
        assert not seen, f"{len(seen)} track points seen by a radar, first {seen[:3]}"
    finally:
        sim.close()


@pytest.mark.slow
@pytest.mark.parametrize("how", ["plan", "upload"])
def test_rolling_holds_checked_against_the_scenario(tmp_path: Path, how: str) -> None:
    """``plan --upload --rolling`` and ``upload --rolling --scenario``: every window's hold
    is a circle checked clear of the scenario's terrain and radars (it was an attribute error
    before there was a test), and the flight is the plan's route, item by item."""
    sc = load_scenario(TABLE1)
    params = FlightParams(speed_mps=sc.flight.speed_mps, max_bank_deg=sc.flight.max_bank_deg,
                          dt_s=0.1)
    base = plan_mission(sc)
    sim = Sim("ardupilot", len(base.mission.items) // 3, time_scale=30.0, flight_params=params)
    out = tmp_path / "out"
    try:
        if how == "plan":
            argv = ["plan", str(TABLE1), "--out", str(out), "--no-plot", "--upload", sim.url,
                    "--rolling"]
        else:
            waypoints.write(tmp_path / "m.waypoints", base.mission)
            argv = ["upload", str(tmp_path / "m.waypoints"), "--connect", sim.url, "--rolling",
                    "--scenario", str(TABLE1)]
        proc = subprocess.run([sys.executable, "-m", "stealthplan.cli", *argv],
                              capture_output=True, text=True, timeout=400)
        err = proc.stderr
        assert proc.returncode == 0 and "Traceback" not in err, err
        windows = [ln for ln in err.splitlines() if ln.startswith("window ")]
        assert len(windows) >= 3, err
        assert all("checked clear of terrain and radar coverage" in ln for ln in windows), err
        sim.fly_out(120.0)
        f = sim.vehicle.flight
        assert f is not None and f.done and f.holding is None
        route = list(base.mission.items)
        assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])
    finally:
        sim.close()

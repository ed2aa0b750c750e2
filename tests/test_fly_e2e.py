"""Issue 5 end to end over loopback: plan a shipped mission, upload it to the fake vehicle with
verification, fly it with the bank-to-turn model, then run the planner's own checks on the
flown track: over flyable terrain, out of radar coverage, reaching the goal."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import free_port
from harness.los import sightings
from stealthplan import link
from stealthplan.geodesy import LocalFrame
from stealthplan.pipeline import plan_mission
from stealthplan.scenario import Scenario, load_scenario
from stealthplan.vehicle import FakeVehicle, FlightParams
from stealthplan.vehicle.fdm import FlightModel
from stealthplan.wind import Wind, ground_turn_radius_m

MISSIONS = Path(__file__).resolve().parent.parent / "missions"




def _dist_to_polyline(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    l2 = np.maximum((ab**2).sum(axis=1), 1e-12)
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(axis=2) / l2, 0.0, 1.0)
    proj = a[None] + t[..., None] * ab[None]
    return np.asarray(np.hypot(*(p[:, None, :] - proj).transpose(2, 0, 1)).min(axis=1))


def _route_bearing_deg(sc: Scenario) -> float:
    """Compass bearing from the scenario's start to its goal."""
    a, b = sc.start, sc.goal
    if a.lat_deg is not None and b.lat_deg is not None:
        frame = LocalFrame.centred(a.lat_deg, a.lon_deg)  # type: ignore[arg-type]
        x, y = frame.from_wgs84(b.lat_deg, b.lon_deg)
    else:
        assert a.x_m is not None and b.x_m is not None and a.y_m is not None and b.y_m is not None
        x, y = b.x_m - a.x_m, b.y_m - a.y_m
    return float(np.degrees(np.arctan2(x, y))) % 360.0


@pytest.mark.slow
@pytest.mark.parametrize(("name", "wind"), [("table1", None), ("demo", None),
                                            ("table1", "crosswind"), ("table1", "tailwind")])
def test_plan_upload_fly_stays_stealthy(name: str, wind: str | None, tmp_path: Path) -> None:
    sc = load_scenario(MISSIONS / f"{name}.toml")
    air = Wind()
    if wind is not None:
        # 10 m/s along the route (blowing from start to goal) or across it; planned for it
        bearing = _route_bearing_deg(sc)
        air = Wind(10.0, (bearing + (180.0 if wind == "tailwind" else 90.0)) % 360.0)
        sc = dataclasses.replace(sc, flight=dataclasses.replace(
            sc.flight, wind_mps=air.speed_mps, wind_from_deg=air.from_deg))
    result = plan_mission(sc)
    w = result.world
    mission = result.mission
    port = free_port()
    params = FlightParams(speed_mps=sc.flight.speed_mps, max_bank_deg=sc.flight.max_bank_deg,
                          dt_s=0.1)
    with FakeVehicle(f"udpin:127.0.0.1:{port}", fly=True, time_scale=400.0,
                     flight_params=params, flight_model=FlightModel(wind=air),
                     track_out=tmp_path / "track") as vehicle:
        report = link.upload_mission(f"udpout:127.0.0.1:{port}", mission, verify=True,
                                     item_timeout_s=0.25, count_timeout_s=1.0)
        assert report.items == len(mission.items)
        assert all(r.verified for r in report.results)
        held = link.download_mission(f"udpout:127.0.0.1:{port}")
        assert link.compare_items(list(mission.items), list(held.items)) is None
        with link.connect(f"udpout:127.0.0.1:{port}", timeout_s=5) as conn:
            link.start_mission(conn)
            t_end = time.monotonic() + 120.0
            while not vehicle.flight_done.is_set() and time.monotonic() < t_end:
                conn.recv(0.2)
        assert vehicle.flight_done.is_set(), "the flight did not finish"
        track = list(vehicle.flight.track)
    # the part of the flight the plan covers: up to the last NAV_WAYPOINT (RTL flies home)
    last_nav = mission.nav_waypoints[-1].seq
    pts = [p for p in track if p.seq <= last_nav]
    assert len(pts) > 20
    x, y = w.terrain.frame.from_wgs84([p.lat_deg for p in pts], [p.lon_deg for p in pts])
    xy = np.column_stack([x, y])
    # the planner's checks on the track: cells flyable and not high-risk
    rows, cols = w.terrain.shape
    cell = w.terrain.cell_size_m
    r = np.floor(rows - xy[:, 1] / cell).astype(int).clip(0, rows - 1)
    c = np.floor(xy[:, 0] / cell).astype(int).clip(0, cols - 1)
    poly = np.array([w.start_xy_m, *result.waypoints_xy_m[1:]])
    xte = _dist_to_polyline(xy, poly)
    bad = ~w.flyable[r, c] | w.risk.high_risk[r, c]
    where = [(round(float(a)), round(float(b)), round(float(e), 1), pts[k].seq)
             for k, (a, b, e) in enumerate(zip(x, y, xte, strict=True)) if bad[k]]
    assert w.flyable[r, c].all(), f"flown over unflyable terrain at {where[:5]}"
    assert not w.risk.high_risk[r, c].any(), f"flown into radar coverage at {where[:5]}"
    # and by an independent line of sight on the DEM (not the planner's viewshed or rho):
    # no track point is in a radar's coverage, a grazing ray (2 m) given the benefit of the doubt
    xyz = np.column_stack([xy, [p.alt_m for p in pts]])
    seen = sightings(w.terrain.elevation_m, cell, w.risk.radars, xyz,
                     high_risk_ratio=w.risk.high_risk_ratio, clear_margin_m=2.0)
    assert not seen, f"{len(seen)} track points seen by a radar, first {seen[:3]}"
    # reached the goal: the last waypoint is the goal, within the acceptance radius + a step
    goal = np.array(w.goal_xy_m)
    r_ground = ground_turn_radius_m(sc.flight.speed_mps, sc.flight.max_bank_deg, air)
    assert float(np.hypot(*(xy - goal).T).min()) <= 1.5 * r_ground
    assert max(abs(p.bank_deg) for p in track) <= sc.flight.max_bank_deg + 1e-9
    # cross-track error against the uploaded polyline (home + waypoints)
    print(f"{name} wind {air.speed_mps:g} m/s from {air.from_deg:.0f}: cross-track error mean "
          f"{xte.mean():.1f} m, 95% {np.percentile(xte, 95):.1f}"
          f" m, max {xte.max():.1f} m over {len(xy)} track points")
    assert np.percentile(xte, 95) < r_ground

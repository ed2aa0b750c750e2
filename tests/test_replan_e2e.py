"""Issue 14 end to end over loopback: the fake vehicle flies a shipped mission at a time scale,
a radar pops up on the route ahead, ``stealthplan replan`` (the real CLI, a subprocess) re-plans
in flight, and the flown track after the re-plan is checked with the planner's own fields:
out of the new radar's coverage (rho < 1 with its terrain line of sight), over flyable terrain,
within the bank limit, reaching the goal, without circling, in AUTO throughout, and never a
mixed mission flown. The same over a link losing 20 % of messages each way; and the fault
scripts (NACK at item k, reboot, silence) while flying, which end in the on-fail action."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import free_port
from harness.los import sightings
from stealthplan import link
from stealthplan.pipeline import plan_mission
from stealthplan.radar import Radar
from stealthplan.reach import extend_risk_field
from stealthplan.scenario import load_scenario
from stealthplan.vehicle import FakeVehicle, FlightParams, load_script, parse_script

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"
FIXTURES = ROOT / "sitl_fixtures"
TIME_SCALE = 30.0
#: the vehicle's clock while a re-plan runs, as SITL's SIM_SPEEDUP may be changed in flight:
#: half of real time, so that a loaded machine (planning and a faulty upload several times
#: slower than on a quiet one) does not fly the vehicle onto the items being replaced. The
#: re-plan measures the vehicle's clock rate and predicts in its seconds, so what is checked
#: (never a mixed mission, the pop-up avoided, the switch at once) does not change.
REPLAN_TIME_SCALE = 0.5


def _along(poly: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))])


def _at(poly: np.ndarray, s: float) -> np.ndarray:
    cum = _along(poly)
    k = int(np.clip(np.searchsorted(cum, s) - 1, 0, len(poly) - 2))
    t = (s - cum[k]) / max(cum[k + 1] - cum[k], 1e-9)
    return np.asarray(poly[k] + t * (poly[k + 1] - poly[k]))


class Flown:
    """A fake-vehicle flight of table1 with a pop-up radar placed on its route ahead."""

    def __init__(self, tmp_path: Path, *, script: Any = None, range_m: float = 800.0,
                 at: float = 0.68, trigger: float = 0.15) -> None:
        self.sc = load_scenario(MISSIONS / "table1.toml")
        self.base = plan_mission(self.sc)
        self.world = self.base.world
        self.route = np.array(self.base.waypoints_xy_m)
        self.length = float(_along(self.route)[-1])
        pop = _at(self.route, at * self.length)
        self.radar = Radar(x_m=float(pop[0]), y_m=float(pop[1]), range_m=range_m,
                           height_agl_m=15.0, name="pop-up")
        self.risk = extend_risk_field(self.world.risk, [self.radar])
        self.tmp = tmp_path
        lat, lon = self.world.terrain.frame.point_to_wgs84(*pop)
        self.popup_file = tmp_path / "popup.toml"
        self.popup_file.write_text(
            f'[[radar]]\nname = "pop-up"\nlat = {lat:.9f}\nlon = {lon:.9f}\n'
            f"height_agl_m = 15.0\ndetection_range_m = {range_m}\n")
        self.port = free_port()
        self.params = FlightParams(speed_mps=self.sc.flight.speed_mps,
                                   max_bank_deg=self.sc.flight.max_bank_deg, dt_s=0.1)
        self.vehicle = FakeVehicle(f"udpin:127.0.0.1:{self.port}", fly=True,
                                   time_scale=TIME_SCALE, flight_params=self.params,
                                   script=script, track_out=tmp_path / "track")
        self.trigger = trigger

    def route_high_risk(self) -> bool:
        """The old route crosses the pop-up's coverage (the test's premise)."""
        pts = np.vstack([_at(self.route, s) for s in np.linspace(0, self.length, 2000)])
        return bool(self.risk.is_high_risk(pts[:, 0], pts[:, 1]).any())

    def fly_to_trigger(self) -> None:
        url = f"udpout:127.0.0.1:{self.port}"
        rep = link.upload_mission(url, self.base.mission, verify=True, item_timeout_s=0.2,
                                  count_timeout_s=0.5)
        assert rep.items == len(self.base.mission.items)
        with link.connect(url, timeout_s=5) as conn:
            link.start_mission(conn)
        start = np.array(self.world.start_xy_m)
        t_end = time.monotonic() + 60.0
        while time.monotonic() < t_end:
            f = self.vehicle.flight
            if f is not None and f.track:
                x, y = self.xy_of([f.track[-1]])[0]
                if math.hypot(x - start[0], y - start[1]) > self.trigger * self.length:
                    return
            time.sleep(0.05)
        raise AssertionError("the vehicle did not get going")

    def xy_of(self, pts: list[Any]) -> np.ndarray:
        x, y = self.world.terrain.frame.from_wgs84([p.lat_deg for p in pts],
                                                   [p.lon_deg for p in pts])
        return np.column_stack([x, y])

    def replan(self, out: Path, *extra: str, timeout: float = 180.0
               ) -> subprocess.CompletedProcess[str]:
        """Run ``stealthplan replan``; the simulation runs at REPLAN_TIME_SCALE meanwhile (as
        SITL's SIM_SPEEDUP may be changed in flight), so a loaded CI machine's slow planning
        does not fly the vehicle past the pop-up; the re-plan measures the clock it sees."""
        self.vehicle.time_scale = REPLAN_TIME_SCALE
        try:
            return self._run(out, *extra, timeout=timeout)
        finally:
            self.vehicle.time_scale = TIME_SCALE

    def _run(self, out: Path, *extra: str, timeout: float) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "stealthplan.cli", "replan", str(MISSIONS / "table1.toml"),
               "--connect", f"udpout:127.0.0.1:{self.port}", "--radar", str(self.popup_file),
               "--out", str(out), "--no-plot", "-v", *extra]
        log = self.tmp / "replan.log"
        with open(log, "w") as err:
            proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=err, text=True,
                                  timeout=timeout)
        return subprocess.CompletedProcess(cmd, proc.returncode, proc.stdout, log.read_text())

    def wait_done(self, limit_s: float = 180.0) -> None:
        t_end = time.monotonic() + limit_s
        while not self.vehicle.flight_done.is_set() and time.monotonic() < t_end:
            time.sleep(0.1)


def _check_flown_after(fl: Flown, report: dict[str, Any]) -> dict[str, float]:
    v = fl.vehicle
    assert v.flight_done.is_set(), "the flight did not finish"
    assert v.set_currents, "no set-current reached the vehicle"
    t_switch, seq0 = v.set_currents[-1]
    track = list(v.flight.track)
    new = v.mission()
    last_nav = max(it.seq for it in new if it.command == 16 and it.seq > 0)
    after = [p for p in track if p.t_s >= t_switch and p.seq <= last_nav]
    assert len(after) > 30
    xy = fl.xy_of(after)
    terrain = fl.world.terrain
    rows, cols = terrain.shape
    r, c = terrain.cell_of(xy[:, 0], xy[:, 1])
    r, c = np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)
    assert fl.world.flyable[r, c].all(), "flown over unflyable terrain"
    rho_pop = fl.risk.per_radar_at(xy[:, 0], xy[:, 1])[-1]
    assert float(rho_pop.max()) < 1.0, f"flown into the pop-up's coverage (rho {rho_pop.max()})"
    assert not fl.risk.high_risk[r, c].any(), "flown into a radar's coverage"
    # and by an independent line of sight on the DEM (not the planner's viewshed or rho), the
    # pop-up among the radars; a grazing ray (2 m) given the benefit of the doubt
    xyz = np.column_stack([xy, [p.alt_m for p in after]])
    seen = sightings(terrain.elevation_m, terrain.cell_size_m, fl.risk.radars, xyz,
                     high_risk_ratio=fl.risk.high_risk_ratio, clear_margin_m=2.0)
    assert not seen, f"{len(seen)} track points seen by a radar, first {seen[:3]}"
    assert max(abs(p.bank_deg) for p in track) <= fl.sc.flight.max_bank_deg + 1e-9
    goal = np.array(fl.world.goal_xy_m)
    r_min = fl.params.turn_radius_m(fl.sc.flight.speed_mps)
    assert float(np.hypot(*(xy - goal).T).min()) <= 1.5 * r_min, "the goal was not reached"
    # no circling: the heading never turns through a full circle after the re-plan
    hdg = np.unwrap(np.radians([p.heading_deg for p in after]))
    assert float(hdg.max() - hdg.min()) < math.radians(330.0), "the vehicle circled"
    assert {p.mode for p in track} == {"AUTO"}, "the mode changed"
    assert v.mixed_loads == 0, f"flew mixed items {v.mixed_seqs}"
    # the whole flight is one track: before and after the re-plan
    assert track[0].t_s == 0.0 and any(p.t_s < t_switch for p in track)
    rp = report["replan"]
    dist = float(np.hypot(xy[:, 0] - fl.radar.x_m, xy[:, 1] - fl.radar.y_m).min())
    figures = {"latency_s": rp["latency"]["measured_s"], "max_rho_popup": float(rho_pop.max()),
               "min_distance_to_popup_m": dist,
               "prediction_error_m": rp["outcome"]["prediction_error_m"]}
    print(f"replan figures: {figures}")
    return figures


@pytest.mark.slow
@pytest.mark.parametrize("script", [None, "lossy_20.toml"], ids=["clean", "lossy_20"])
def test_replan_in_flight_avoids_popup(tmp_path: Path, script: str | None) -> None:
    fl = Flown(tmp_path, script=None if script is None else load_script(FIXTURES / script))
    assert fl.route_high_risk(), "the pop-up does not cover the old route"
    with fl.vehicle:
        fl.fly_to_trigger()
        out = tmp_path / "out"
        proc = fl.replan(out)
        assert proc.returncode == 0, proc.stderr
        fl.wait_done()
    report = json.loads((out / "report.json").read_text())
    for name in ("mission.waypoints", "mission.plan", "path.geojson"):
        assert (out / name).is_file()
    rp = report["replan"]
    assert rp["state"]["mode"] == "AUTO" and rp["latency"]["measured_s"] > 0
    assert rp["predicted_start"]["lead_in_m"] >= report["trajectory"]["min_turn_radius_m"]
    assert not report["trajectory"]["intrudes_high_risk"]
    _check_flown_after(fl, report)
    rows = (tmp_path / "track.csv").read_text().splitlines()
    assert rows[0].split(",")[:4] == ["t_s", "lat_deg", "lon_deg", "alt_m"]
    assert "mode" in rows[0] and "seq" in rows[0] and "bank_deg" in rows[0]


@pytest.mark.slow
@pytest.mark.parametrize("faults, holds_new", [
    ({"vehicle": {"storage": "in_place", "nack_at": 30,
                  "nack_code": "MAV_MISSION_INVALID_PARAM7"}}, False),
    ({"vehicle": {"storage": "in_place", "reboot_at": 30, "reboot_s": 0.5}}, True),
    ({"vehicle": {"silent": True}}, False),
], ids=["nack_item30", "reboot_item30", "silent"])
def test_faulty_upload_in_flight_never_flies_a_mixed_mission(
        tmp_path: Path, faults: dict[str, Any], holds_new: bool) -> None:
    # the fault applies to every upload, so the first (the briefed mission) goes in first
    fl = Flown(tmp_path)
    with fl.vehicle:
        fl.fly_to_trigger()
        fl.vehicle.script = parse_script(faults)
        out = tmp_path / "out"
        proc = fl.replan(out)
        # a NACK every time and a silent vehicle: exit 4, loitering; a reboot: the retry works
        if holds_new:
            assert proc.returncode == 0, proc.stderr
        else:
            assert proc.returncode == 4, proc.stderr
            assert "LOITER" in proc.stderr and "Traceback" not in proc.stderr
        time.sleep(3.0)
    v = fl.vehicle
    assert v.mixed_loads == 0, f"flew mixed items {v.mixed_seqs}"
    modes = {p.mode for p in v.flight.track}
    assert modes == ({"AUTO"} if holds_new else {"AUTO", "LOITER"})
    if not holds_new:
        # loitering where it was: out of the pop-up's coverage
        xy = fl.xy_of([p for p in v.flight.track if p.mode == "LOITER"])
        assert float(fl.risk.per_radar_at(xy[:, 0], xy[:, 1])[-1].max()) < 1.0


def test_replan_bad_input_leaves_vehicle_untouched(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[radar]]\nx_m = 10.0\ny_m = 20.0\ndetection_range_m = 500.0\n'
                   'heigth_agl_m = 15.0\n')
    port = free_port()
    with FakeVehicle(f"udpin:127.0.0.1:{port}") as vehicle:
        cmd = [sys.executable, "-m", "stealthplan.cli", "replan",
               str(MISSIONS / "table1.toml"), "--connect", f"udpout:127.0.0.1:{port}",
               "--radar", str(bad), "--out", str(tmp_path / "o")]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2
        assert str(bad) in proc.stderr and "radar[0].heigth_agl_m" in proc.stderr
        assert vehicle.gcs_heartbeats == 0  # validated before the link was opened
        # a vehicle on the ground, not in AUTO: exit 4 saying so
        good = tmp_path / "good.toml"
        good.write_text('[[radar]]\nx_m = 5000.0\ny_m = 5000.0\ndetection_range_m = 500.0\n')
        cmd[cmd.index(str(bad))] = str(good)
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 4
        assert "MANUAL, not AUTO" in proc.stderr
        assert vehicle.uploads_completed == 0
    assert not (tmp_path / "o").exists()
    # no vehicle at all: exit 4 naming what is missing
    cmd[cmd.index(f"udpout:127.0.0.1:{port}")] = f"udpout:127.0.0.1:{free_port()}"
    proc = subprocess.run([*cmd, "--connect-timeout", "1"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 4 and "no autopilot heartbeat" in proc.stderr


@pytest.mark.slow
def test_guard_replans_when_a_threats_file_appears(tmp_path: Path) -> None:
    fl = Flown(tmp_path)
    threats = tmp_path / "threats"
    threats.mkdir()
    out = tmp_path / "guard"
    with fl.vehicle:
        fl.fly_to_trigger()
        fl.vehicle.time_scale = REPLAN_TIME_SCALE
        cmd = [sys.executable, "-m", "stealthplan.cli", "guard", str(MISSIONS / "table1.toml"),
               "--connect", f"udpout:127.0.0.1:{fl.port}", "--threats", str(threats),
               "--out", str(out), "--no-plot", "--max-replans", "1", "--duration", "150"]
        proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
        assert proc.stderr is not None
        for line in proc.stderr:  # warm: the planner is ready and watching
            if line.startswith("guarding"):
                break
        (threats / "typo.toml").write_text("[[radar]]\nx_m = 1.0\ny_m = 1.0\nrange_m = 5.0\n")
        (threats / "popup.toml").write_text(fl.popup_file.read_text())
        err = proc.communicate(timeout=200)[1]
        fl.vehicle.time_scale = TIME_SCALE
        # the bad file is reported, skipped, and the worst exit code is its 2
        assert proc.returncode == 2, err
        assert "typo.toml: radar[0]" in err and "Traceback" not in err
        fl.wait_done()
    done = sorted(out.iterdir())
    assert [d.name for d in done] == ["001-popup"]
    report = json.loads((done[0] / "report.json").read_text())
    assert report["replan"]["popup_radars"] == ["pop-up"]
    _check_flown_after(fl, report)

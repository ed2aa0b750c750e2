"""Uncertainty draws and radar viewsheds on a real Dask cluster: `dask scheduler` and two
`dask worker` processes on loopback, against the same run in this process (bitwise), plus the
failure paths."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from conftest import BASE_SCENARIO, RADARS, free_port
from stealthplan import distributed
from stealthplan.errors import ClusterError
from stealthplan.pipeline import build_radars, cluster_viewsheds, plan_mission
from stealthplan.radar import compute_viewshed, risk_field, viewshed_pieces
from stealthplan.scenario import load_scenario
from stealthplan.uncertainty import (
    DrawPlan,
    Ensemble,
    RadarUncertainty,
    compute_draws,
    run_draws,
)
from stealthplan.uncertainty.stage import load_grid

pytestmark = pytest.mark.slow

STARTUP_S = 180.0  # a loaded 2-core machine starts a dask process in 5-30 s
ROUTE = np.array([[300.0, 300.0], [1200.0, 1900.0], [2700.0, 2700.0]])


def _dask(*args: str, log: Path) -> subprocess.Popen[bytes]:
    fh = log.open("wb")
    # the dask CLI of this interpreter; workers import this checkout (PYTHONPATH is inherited)
    cmd = [sys.executable, "-m", "distributed.cli.dask_" + args[0], *args[1:]]
    return subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=os.environ.copy(),
                            start_new_session=True)


def _stop(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=15)


@contextmanager
def _cluster(logs: Path) -> Iterator[tuple[str, dict[str, subprocess.Popen[bytes]]]]:
    """A scheduler and workers w0, w1 (one thread, 1 GiB, no nanny: a kill is a death)."""
    from distributed import Client

    port = free_port(__import__("socket").SOCK_STREAM)
    address = f"tcp://127.0.0.1:{port}"
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        procs["scheduler"] = _dask("scheduler", "--host", "127.0.0.1", "--port", str(port),
                                   "--no-dashboard", log=logs / "scheduler.log")
        for name in ("w0", "w1"):
            procs[name] = _dask("worker", address, "--name", name, "--nthreads", "1",
                                "--memory-limit", "1GiB", "--no-nanny", "--no-dashboard",
                                "--host", "127.0.0.1", "--death-timeout", "120",
                                log=logs / f"{name}.log")
        deadline = time.monotonic() + STARTUP_S
        with Client(address, timeout=STARTUP_S, set_as_default=False) as c:
            while len(c.nthreads()) < 2:
                dead = [n for n, p in procs.items() if p.poll() is not None]
                if dead or time.monotonic() > deadline:
                    text = "\n".join((logs / f"{n}.log").read_text()[-2000:] for n in procs)
                    pytest.fail(f"dask cluster did not start ({dead} exited):\n{text}")
                time.sleep(0.5)
        yield address, procs
    finally:
        for name in ("w0", "w1", "scheduler"):
            if name in procs:
                _stop(procs[name])


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory
            ) -> Iterator[tuple[str, dict[str, subprocess.Popen[bytes]]]]:
    with _cluster(tmp_path_factory.mktemp("dask-logs")) as c:
        yield c


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> str:
    p = tmp_path_factory.mktemp("scen") / "scenario.toml"
    p.write_text(BASE_SCENARIO + RADARS)
    return str(p)


def _plan(path: str, samples: int = 16) -> DrawPlan:
    sc = load_scenario(path)
    radars = build_radars(sc, load_grid(path).terrain)
    unc = (RadarUncertainty(200.0, 50.0), RadarUncertainty(120.0, 0.0))
    return DrawPlan(radars=radars, uncertainties=unc, seed=5, samples=samples)


def _assert_same(a: Ensemble, b: Ensemble) -> None:
    assert np.array_equal(a.rho_sum, b.rho_sum)
    assert a.rho_sum.tobytes() == b.rho_sum.tobytes()  # bitwise, not merely equal
    assert np.array_equal(a.high_count, b.high_count)
    assert np.array_equal(a.seen_count, b.seen_count)
    assert [r.index for r in a.records] == [r.index for r in b.records]
    for x, y in zip(a.records, b.records, strict=True):
        assert x.radars == y.radars and x.antenna_alt_m == y.antenna_alt_m
        assert x.visible_z == y.visible_z


def _local(path: str, plan: DrawPlan) -> Ensemble:
    distributed.clear_cache()
    shape = load_grid(path).terrain.shape
    return run_draws(plan, grid_key=path, loader=load_grid, shape=shape)


def test_draws_on_the_cluster_equal_the_local_run(cluster, scenario: str) -> None:  # type: ignore[no-untyped-def]
    address, _ = cluster
    plan = _plan(scenario)
    local = _local(scenario, plan)
    shape = local.shape
    distributed.clear_cache()  # nothing loaded here: the workers load the terrain themselves
    with distributed.DaskRunner(address) as runner:
        remote = run_draws(plan, grid_key=scenario, loader=load_grid, runner=runner, shape=shape)
        workers = set(runner.workers())
        held = runner.client.run(distributed.cached_keys)
    assert distributed.cached_keys() == []
    _assert_same(local, remote)
    assert len(workers) == 2
    assert set(remote.workers) <= workers  # every piece ran on a worker, none here
    assert local.workers == ["local"] * len(plan.pieces())
    for w in set(remote.workers):
        assert scenario in held[w]  # it loaded the scenario's terrain from the path
    nominal = risk_field(load_grid(scenario).terrain, plan.radars, load_grid(scenario).altitude_m)
    p_local = local.route_p_detect(ROUTE, nominal, speed_mps=20.0)
    p_remote = remote.route_p_detect(ROUTE, nominal, speed_mps=20.0)
    assert p_local.tobytes() == p_remote.tobytes()
    assert np.ptp(p_local) > 0.0


def test_unreachable_scheduler_is_a_clean_cluster_error() -> None:
    port = free_port(__import__("socket").SOCK_STREAM)  # nothing listens there
    address = f"tcp://127.0.0.1:{port}"
    t0 = time.monotonic()
    with pytest.raises(ClusterError, match=address) as info:
        distributed.DaskRunner(address, timeout_s=2.0)
    assert time.monotonic() - t0 < 30.0
    assert info.value.exit_code == 4
    assert "\n" not in str(info.value)


def test_a_worker_dying_mid_run_still_gives_the_same_draws(tmp_path: Path,
                                                           scenario: str) -> None:
    plan = _plan(scenario, samples=24)
    local = _local(scenario, plan)
    distributed.clear_cache()
    with _cluster(tmp_path) as (address, procs), distributed.DaskRunner(address) as runner:
        names = {a: info["name"] for a, info in
                 runner.client.scheduler_info()["workers"].items()}
        ens = Ensemble.empty(plan, local.shape)
        pieces = [(plan, idx) for idx in plan.pieces()]
        killed = ""
        for chunk in runner.map(compute_draws, pieces, loader=load_grid, key=scenario):
            ens.add(chunk)
            if not killed:  # the worker that ran the first piece dies with results on it
                killed = chunk.worker
                procs[names[killed]].kill()
                procs[names[killed]].wait(timeout=30)
        alive = runner.workers()
    _assert_same(local, ens)
    assert killed in names and alive == sorted(set(names) - {killed})


def _plan_locally_and_on(address: str, sc: Path, tmp_path: Path, run_cli) -> dict:  # type: ignore[no-untyped-def]
    """``plan`` of ``sc`` here and with ``--scheduler address``: assert report.json (but its
    timings) and mission.waypoints are the same; return the report."""
    reports = []
    for name, extra in (("local", []), ("cluster", ["--scheduler", address])):
        distributed.clear_cache()
        code, _, err = run_cli("plan", sc, "--out", tmp_path / name, "--no-plot", *extra)
        assert code == 0, err
        r = json.loads((tmp_path / name / "report.json").read_text())
        r.pop("timings_s")
        reports.append(r)
    assert reports[0] == reports[1]
    assert ((tmp_path / "local" / "mission.waypoints").read_bytes()
            == (tmp_path / "cluster" / "mission.waypoints").read_bytes())
    return reports[0]


def test_plan_and_sweep_with_scheduler_equal_the_local_run(cluster, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                           run_cli) -> None:
    address, _ = cluster
    from harness.scenarios import UNCERTAIN

    sc = tmp_path / "unc.toml"
    sc.write_text(BASE_SCENARIO + UNCERTAIN + '\n[search]\nrobust = "mean"\nsamples = 12\n')
    report = _plan_locally_and_on(address, sc, tmp_path, run_cli)
    assert report["detection"]["uncertain"]["samples"] == 12
    rows = []
    for extra in ([], ["--scheduler", address]):
        code, out, err = run_cli("sweep", sc, "--w", "0,0.5,1", "--format", "json", *extra)
        assert code == 0, err
        rows.append(json.loads(out))
    assert rows[0] == rows[1] and [r["w"] for r in rows[0]] == [None, 0.0, 0.5, 1.0]


#: Four radars on BASE_SCENARIO's grid, three of them masked by its hills (one unmasked).
MASKED_RADARS = RADARS + """
[[radar]]
name = "centre"
x_m = 1500.0
y_m = 1600.0
height_agl_m = 5.0
detection_range_m = 350.0

[[radar]]
name = "north"
x_m = 2400.0
y_m = 2500.0
height_agl_m = 10.0
detection_range_m = 300.0
masking = false
"""


def _same_risk(a, b) -> None:  # type: ignore[no-untyped-def]
    assert a.rho.tobytes() == b.rho.tobytes()  # bitwise, not merely equal
    assert a.high_risk.tobytes() == b.high_risk.tobytes()
    assert a.visible_bits.tobytes() == b.visible_bits.tobytes()
    assert a.antenna_alt_m == b.antenna_alt_m


def test_plan_viewsheds_on_the_cluster_equal_the_local_run(cluster, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                           run_cli) -> None:
    address, _ = cluster
    sc = tmp_path / "masked.toml"
    sc.write_text(BASE_SCENARIO + MASKED_RADARS)
    scenario = load_scenario(str(sc))
    distributed.clear_cache()
    local = plan_mission(scenario)
    assert not local.world.risk.visible(2).all()  # the hills mask the radars
    distributed.clear_cache()  # nothing loaded here: the workers load the terrain themselves
    with distributed.DaskRunner(address) as runner:
        remote = plan_mission(scenario, runner=runner)
        got = cluster_viewsheds(scenario, remote.world.terrain, remote.world.risk.radars,
                                runner=runner)
        workers = set(runner.workers())
        held = runner.client.run(distributed.cached_keys)
    assert distributed.cached_keys() == []
    _same_risk(local.world.risk, remote.world.risk)
    a, b = local.report.as_dict(), remote.report.as_dict()
    a.pop("timings_s")
    b.pop("timings_s")
    assert a == b
    assert sorted(got) == [0, 1, 2]  # one piece per masked radar, none for "north"
    assert {g.worker for g in got.values()} <= workers  # every one ran on a worker
    for w in {g.worker for g in got.values()}:
        assert str(sc.resolve()) in held[w]  # it loaded the scenario's terrain from the path
    _plan_locally_and_on(address, sc, tmp_path, run_cli)  # and through the CLI


def test_a_long_range_plan_on_the_cluster_equals_the_local_run(  # type: ignore[no-untyped-def]
        cluster, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same plan as a long-range grid would be (the thresholds lowered here: windowed
    viewsheds on the workers, rho in two levels, coarse to fine): the two-level rho, its
    refined blocks and the report are the local run's, bit for bit."""
    from stealthplan import radar as radar_mod
    from stealthplan.search import levels as levels_mod

    address, _ = cluster
    monkeypatch.setattr(radar_mod, "WINDOW_MIN_CELLS", 0)
    monkeypatch.setattr(levels_mod, "LEVELS_MIN_CELLS", 0)
    monkeypatch.setattr(levels_mod, "COARSE_TARGET_CELLS", 900)
    sc = tmp_path / "masked.toml"
    sc.write_text(BASE_SCENARIO + MASKED_RADARS)
    scenario = load_scenario(str(sc))
    distributed.clear_cache()
    local = plan_mission(scenario)
    distributed.clear_cache()
    with distributed.DaskRunner(address) as runner:
        remote = plan_mission(scenario, runner=runner)
        workers = set(runner.workers())
    la, ra = local.world.risk.rho_levels, remote.world.risk.rho_levels
    assert la is not None and ra is not None
    assert la.refined.any() and not la.refined.all()
    # the corridor's tiles ran as tasks on the workers, none here; the local run made none
    assert sum(ra.tile_workers.values()) > 0 and set(ra.tile_workers) <= workers
    assert not la.tile_workers and distributed.cached_keys() == []
    assert local.world.risk.los_windows is not None  # the windowed layout
    _same_risk(local.world.risk, remote.world.risk)
    assert la.coarse.tobytes() == ra.coarse.tobytes()
    assert np.array_equal(la.refined, ra.refined)
    a, b = local.report.as_dict(), remote.report.as_dict()
    a.pop("timings_s")
    b.pop("timings_s")
    assert a == b and len(a["search"]["levels"]) == 3
    # the runner closed with the plan: a later refinement runs here, to the same values
    ra.refine_all()
    la.refine_all()
    assert local.world.risk.rho.tobytes() == remote.world.risk.rho.tobytes()
    assert set(ra.tile_workers) <= workers


def test_a_worker_dying_mid_run_still_gives_the_same_viewsheds(tmp_path: Path) -> None:
    sc = tmp_path / "masked.toml"
    sc.write_text(BASE_SCENARIO + MASKED_RADARS)
    key = str(sc.resolve())
    grid = load_grid(key)
    radars = build_radars(load_scenario(key), grid.terrain)
    local = risk_field(grid.terrain, radars, grid.altitude_m)
    pieces = viewshed_pieces(grid.terrain, radars) * 4  # enough pieces to outlive the kill
    distributed.clear_cache()
    with _cluster(tmp_path) as (address, procs), distributed.DaskRunner(address) as runner:
        names = {a: info["name"] for a, info in
                 runner.client.scheduler_info()["workers"].items()}
        got = []
        killed = ""
        for res in runner.map(compute_viewshed, pieces, loader=load_grid, key=key):
            got.append(res)
            if not killed:  # the worker that ran the first piece dies with results on it
                killed = res.worker
                procs[names[killed]].kill()
                procs[names[killed]].wait(timeout=30)
        alive = runner.workers()
    assert killed in names and alive == sorted(set(names) - {killed})
    assert [g.index for g in got] == [p.index for p in pieces]
    n = len(pieces) // 4
    for k in range(1, 4):  # each repeat came back the same, whichever worker ran it
        assert [g.visible_z for g in got[k * n:(k + 1) * n]] == [g.visible_z for g in got[:n]]
    by_index = {g.index: g for g in got[-n:]}
    _same_risk(local, risk_field(grid.terrain, radars, grid.altitude_m,
                                 visibility=lambda i: by_index[i].visible()))

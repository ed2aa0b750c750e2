"""Progress of long work (issue 24): the core reports through a callback, the console shows
it on the stage's live line (a terminal) or as a line when done, never with --quiet."""

from __future__ import annotations

import io

import numpy as np

from stealthplan import progress
from stealthplan.cli.console import Console
from stealthplan.geodesy import LocalFrame
from stealthplan.radar import Radar, risk_field
from stealthplan.terrain import synthetic_terrain


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_live_line_carries_the_count_on_a_terminal() -> None:
    clock, out = Clock(), Tty()
    con = Console(stream=out, clock=clock, live=False)
    con.stage("risk")
    clock.t = 3.0
    con.progress("viewsheds", 37, 100)
    con.tick()
    assert "risk ... 3 s  viewsheds 37/100" in out.getvalue()


def test_without_a_terminal_one_line_when_done_in_a_long_stage() -> None:
    clock, out = Clock(), io.StringIO()
    con = Console(stream=out, clock=clock, live=False)
    con.stage("risk")
    con.progress("viewsheds", 3, 3)  # a short stage: nothing
    assert out.getvalue() == ""
    clock.t = 5.0
    con.progress("viewsheds", 99, 100)
    con.progress("viewsheds", 100, 100)
    assert out.getvalue().splitlines() == ["viewsheds: 100/100"]


def test_quiet_shows_nothing() -> None:
    clock, out = Clock(), Tty()
    con = Console(stream=out, clock=clock, live=False, quiet=True)
    con.stage("risk")
    clock.t = 9.0
    con.progress("viewsheds", 100, 100)
    con.tick()
    assert out.getvalue() == ""


def test_the_risk_field_reports_each_radar_to_the_installed_reporter() -> None:
    t = synthetic_terrain("hills", seed=2, size=(80, 80), cell_size_m=30.0,
                          frame=LocalFrame.centred(36.5, -84.4))
    radars = tuple(Radar(x_m=300.0 + 400.0 * i, y_m=1200.0, range_m=500.0, name=f"r{i}")
                   for i in range(5))
    got: list[tuple[str, int, int]] = []
    alt = np.full(t.shape, 700.0)
    with progress.reporting(lambda what, k, n: got.append((what, k, n))):
        risk_field(t, radars, alt, on_radar=progress.callback("viewsheds"))
    assert sorted(got) == [("viewsheds", k, 5) for k in range(1, 6)]
    assert progress.callback("viewsheds") is None  # outside the block nobody listens
    progress.report("tiles read", 1, 1)  # and reporting is a no-op

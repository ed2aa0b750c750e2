"""The README's examples run as written (issue 29): every shell block marked
``<!-- runnable -->`` is extracted and run in order, with the console script on PATH, against
the fake vehicle over real UDP sockets; and the documents the README and the errors point at
exist."""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import free_port

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: Pages other engineers write in parallel; the README links them ahead of the merge.
PARALLEL_PAGES = {"docs/detection.md", "docs/longrange.md", "docs/rolling.md", "docs/zones.md",
                  "docs/link.md"}
BLOCK_TIMEOUT_S = 400  # a cold numba cache on a loaded 2-core machine: the plan compiles


def runnable_blocks(text: str) -> list[str]:
    """The ```sh blocks that follow a ``<!-- runnable -->`` marker, in order."""
    return re.findall(r"<!-- runnable -->\s*\n```sh\n(.*?)```", text, flags=re.S)


def _shim(bin_dir: Path) -> None:
    """A ``stealthplan`` on PATH that runs this checkout (as the installed script would)."""
    bin_dir.mkdir()
    exe = bin_dir / "stealthplan"
    exe.write_text(f"#!/bin/sh\nexec {sys.executable} -m stealthplan.cli \"$@\"\n")
    exe.chmod(0o755)


def test_readme_marks_its_examples() -> None:
    blocks = runnable_blocks(README.read_text())
    assert len(blocks) >= 4
    joined = "\n".join(blocks)
    for command in ("stealthplan plan", "stealthplan fly", "stealthplan fake-vehicle",
                    "stealthplan upload", "stealthplan replan"):
        assert command in joined, command


def test_readme_examples_run_as_written(tmp_path: Path) -> None:
    text = README.read_text()
    blocks = runnable_blocks(text)
    work = tmp_path / "work"
    work.mkdir()
    (work / "missions").symlink_to(ROOT / "missions")
    _shim(tmp_path / "bin")
    env = dict(os.environ)
    env["PATH"] = f"{tmp_path / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(ROOT / "src"), env.get("PYTHONPATH", "")) if p)
    env.pop("STEALTHPLAN_SIGNING_KEY_FILE", None)
    outputs: list[str] = []
    for block in blocks:
        # another port than the README's, so that parallel runs do not collide
        script = block.replace("14550", str(free_port()))
        wrapped = ("set -eu\ntrap 'for j in $(jobs -p); do kill $j 2>/dev/null; done' EXIT\n"
                   + script)
        p = subprocess.run(["bash", "-c", wrapped], cwd=work, env=env, capture_output=True,
                           text=True, timeout=BLOCK_TIMEOUT_S)
        assert p.returncode == 0, f"{block}\nexit {p.returncode}\n{p.stdout}\n{p.stderr}"
        outputs.append(p.stdout + p.stderr)
    out = work / "out"
    # 1. the plan wrote every file
    for name in ("mission.waypoints", "mission.plan", "path.geojson", "report.json",
                 "plot.png"):
        assert (out / "demo" / name).is_file(), name
    # 3. the flight check
    flown = json.loads((out / "flown.json").read_text())
    assert flown["finished"] and flown["check"]["ok"]
    # 4. the vehicle flew the uploaded mission to its end and wrote its track
    rows = list(csv.DictReader((out / "track.csv").open()))
    assert len(rows) > 100
    items = json.loads((out / "demo" / "report.json").read_text())["mission"]["items"]
    assert int(rows[-1]["seq"]) >= items - 1  # the last item reached (the fake counts past)
    assert (out / "track.geojson").is_file()
    vehicle_said = next(o for o, b in zip(outputs, blocks, strict=True)
                        if "--exit-after-flight" in b)
    stopped = re.search(r"fake vehicle stopped: flew \d+ s simulated, [\d.]+ km, at item "
                        r"(\d+) of (\d+) \(done\); track written to \S+track\.csv",
                        vehicle_said)
    assert stopped, vehicle_said
    # ... and the README says what it prints, and how to stop it
    assert "fake vehicle stopped: flew" in text and "Ctrl-C" in text and "kill" in text
    # 5. the re-plan went onto the flying vehicle, which was stopped and wrote its track
    report = json.loads((out / "replan" / "report.json").read_text())
    assert "replan" in report
    replan_said = outputs[-1]
    assert "re-planned around 1 pop-up radar" in replan_said, replan_said
    assert "fake vehicle stopped: flew" in replan_said and "still flying" in replan_said
    assert len((out / "track-replan.csv").read_text().splitlines()) > 2


def test_command_table_lists_every_flag_the_examples_use() -> None:
    text = README.read_text()
    table = text.split("## Commands", 1)[1].split("\n## ", 1)[0]
    flags = set(re.findall(r"(?<![\w-])--[a-z][a-z-]+", "\n".join(runnable_blocks(text))))
    assert flags
    missing = sorted(f for f in flags if f"`{f}" not in table)
    assert not missing, missing


def test_commands_page_lists_every_flag() -> None:
    from stealthplan.cli.main import build_parser

    page = (ROOT / "docs" / "commands.md").read_text()
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, sp in sub.choices.items():
        section = page.split(f"\n## {name}\n", 1)
        assert len(section) == 2, f"no section for {name}"
        body = section[1].split("\n## ", 1)[0]
        for action in sp._actions:
            for opt in action.option_strings:
                if opt.startswith("--") and opt not in ("--help", "--quiet", "--verbose") \
                        and f"`{opt}" not in body:
                    missing.append(f"{name} {opt}")
    assert not missing, missing


def _links(path: Path) -> list[str]:
    return re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text())


@pytest.mark.parametrize("page", [README, *sorted((ROOT / "docs").glob("*.md"))],
                         ids=lambda p: p.name)
def test_relative_links_exist(page: Path) -> None:
    broken = []
    for link in _links(page):
        if re.match(r"[a-z]+:", link):
            continue
        target = (page.parent / link).resolve()
        if str(target.relative_to(ROOT)) in PARALLEL_PAGES:
            continue
        if not target.exists():
            broken.append(link)
    assert not broken, broken

"""The paper's Table 1 over lambda (``search.risk_weight``) on missions/table1.toml, with
beta = 1 (``node_risk_weight``, eq. 10's risk term in f(n)) as the scenario has it: one
``stealthplan sweep`` per lambda, each on a copy of the scenario with only ``risk_weight``
changed (docs/paper-readings.md, "Table 1 over lambda").

Usage: ``PYTHONPATH=src python3 tests/benchmarks/table1_lambda.py [--lambdas 1,2,5,10,20,50]
[--beta 1]``. Prints one markdown table: explored nodes per w (columns) and lambda (rows),
then the path cost of each.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

from stealthplan.scenario import load_scenario
from stealthplan.studies import sweep

ROOT = Path(__file__).resolve().parents[2]
WS = [i / 10 for i in range(11)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lambdas", default="1,2,5,10,20,50")
    ap.add_argument("--beta", type=float, default=1.0)
    a = ap.parse_args()
    text = (ROOT / "missions" / "table1.toml").read_text()
    assert re.search(r"(?m)^risk_weight = ", text)
    nodes: dict[float, list[int]] = {}
    cost: dict[float, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for lam in (float(x) for x in a.lambdas.split(",")):
            path = Path(tmp) / f"table1-lambda{lam:g}.toml"
            path.write_text(re.sub(r"(?m)^risk_weight = .*$", f"risk_weight = {lam!r}", text))
            rows = sweep(load_scenario(path), WS, beta=a.beta)
            nodes[lam] = [r.explored_nodes for r in rows]
            cost[lam] = [r.path_cost for r in rows]
    head = "| lambda | A* | " + " | ".join(f"w={w:g}" for w in WS) + " |"
    sep = "|---:|" + "---:|" * (len(WS) + 1)
    print(f"explored nodes (beta = {a.beta:g}):\n")
    print(head)
    print(sep)
    for lam, n in nodes.items():
        print(f"| {lam:g} | " + " | ".join(str(x) for x in n) + " |")
    print("\npath cost (m):\n")
    print(head)
    print(sep)
    for lam, c in cost.items():
        print(f"| {lam:g} | " + " | ".join(f"{x:.0f}" for x in c) + " |")


if __name__ == "__main__":
    main()

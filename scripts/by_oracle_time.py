#!/usr/bin/env python3
"""A controller's success on the same missions, binned by how long the
oracle (which sees the whole map) needs for each: how much of the time
limit a mission leaves for exploring. Both files are `eval --records`
arrays from the same --envs, --episodes, --seed, --realism and worlds
(docs/results.md, "How long the missions are").

    python3 scripts/by_oracle_time.py ORACLE_RECORDS CONTROLLER_RECORDS [--bins 100,150,200]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from results_ci import wilson95  # noqa: E402


def labels(edges: list[int]) -> list[str]:
    """The bins' names: below the first edge, between two, from the last."""
    inner = [f"{lo}-{hi}" for lo, hi in zip(edges, edges[1:])]
    return [f"< {edges[0]}", *inner, f">= {edges[-1]}"]


def binned(oracle: list[dict], flown: list[dict], edges: list[int]) -> dict:
    """(env, bin) -> [successes, missions] over the missions the oracle
    solved, each binned by the oracle's steps; the files must hold the
    same missions."""
    key = lambda r: (r["env"], r["index"], r["seed"])  # noqa: E731
    by = {key(r): r for r in oracle}
    if len(by) != len(flown) or any(key(r) not in by for r in flown):
        raise ValueError("the two files do not hold the same missions")
    names = labels(edges)
    cells: dict = {}
    for r in flown:
        o = by[key(r)]
        if o["outcome"] != "success":
            continue
        name = names[sum(o["steps"] >= b for b in edges)]
        c = cells.setdefault((r["env"], name), [0, 0])
        c[0] += r["outcome"] == "success"
        c[1] += 1
    return cells


def table(cells: dict, envs: list[str], edges: list[int]) -> str:
    """The markdown table: success % (missions) [Wilson 95 %] per cell."""
    out = ["| oracle steps | " + " | ".join(f"ENV-{e}" for e in envs) + " |"]
    out.append("|---" * (len(envs) + 1) + "|")
    for name in labels(edges):
        row = []
        for e in envs:
            k, n = cells.get((e, name), (0, 0))
            if n == 0:
                row.append("-")
            else:
                lo, hi = wilson95(k, n)
                row.append(f"{100 * k / n:.0f} ({n}) [{100 * lo:.0f}, {100 * hi:.0f}]")
        out.append(f"| {name} | " + " | ".join(row) + " |")
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("oracle")
    ap.add_argument("controller")
    ap.add_argument("--bins", default="100,150,200", help="oracle steps, ascending")
    a = ap.parse_args()
    edges = [int(b) for b in a.bins.split(",")]
    if edges != sorted(set(edges)):
        print(f"--bins {a.bins}: the edges must ascend", file=sys.stderr)
        return 2
    oracle = json.load(open(a.oracle))
    flown = json.load(open(a.controller))
    try:
        cells = binned(oracle, flown, edges)
    except ValueError as e:
        print(f"{a.oracle}, {a.controller}: {e}", file=sys.stderr)
        return 2
    envs = list(dict.fromkeys(r["env"] for r in flown))
    solved = sum(n for _, n in cells.values())
    print(f"{solved} of {len(flown)} missions solved by the oracle; cells: success % (missions) [Wilson 95 %]")
    print(table(cells, envs, edges))
    return 0


if __name__ == "__main__":
    sys.exit(main())

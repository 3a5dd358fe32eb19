#!/usr/bin/env python3
"""A controller's success on the same missions, binned by how long the
oracle (which sees the whole map) needs for each: how much of the time
limit a mission leaves for exploring. Both files are `eval --records`
arrays from the same --envs, --episodes, --seed, --realism and worlds.

    python3 scripts/by_oracle_time.py ORACLE_RECORDS CONTROLLER_RECORDS [--bins 100,150,200]
"""
import argparse
import json
import math


def wilson(k, n, z=1.96):
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (c - h, c + h)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("oracle")
    ap.add_argument("controller")
    ap.add_argument("--bins", default="100,150,200", help="oracle steps, ascending")
    a = ap.parse_args()
    edges = [int(b) for b in a.bins.split(",")]
    oracle = json.load(open(a.oracle))
    flown = json.load(open(a.controller))
    key = lambda r: (r["env"], r["index"], r["seed"])
    by = {key(r): r for r in oracle}
    if len(by) != len(flown) or any(key(r) not in by for r in flown):
        raise SystemExit("the two files do not hold the same missions")
    envs = sorted({r["env"] for r in flown}, key=[r["env"] for r in flown].index)
    labels = [f"< {edges[0]}"] + [f"{lo}-{hi}" for lo, hi in zip(edges, edges[1:])] + [f">= {edges[-1]}"]
    cells = {(e, l): [0, 0] for e in envs for l in labels}
    solved = 0
    for r in flown:
        o = by[key(r)]
        if o["outcome"] != "success":
            continue
        solved += 1
        i = sum(o["steps"] >= b for b in edges)
        c = cells[(r["env"], labels[i])]
        c[0] += r["outcome"] == "success"
        c[1] += 1
    print(f"{solved} of {len(flown)} missions solved by the oracle; cells: success % (missions) [Wilson 95 %]")
    print("| oracle steps | " + " | ".join(f"ENV-{e}" for e in envs) + " |")
    print("|---" * (len(envs) + 1) + "|")
    for l in labels:
        row = []
        for e in envs:
            k, n = cells[(e, l)]
            if n == 0:
                row.append("-")
            else:
                lo, hi = wilson(k, n)
                row.append(f"{100 * k / n:.0f} ({n}) [{100 * lo:.0f}, {100 * hi:.0f}]")
        print(f"| {l} | " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()

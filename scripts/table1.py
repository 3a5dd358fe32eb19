#!/usr/bin/env python3
"""Table I on the recalibrated worlds: the paper's columns beside ours.

Reads `navbridge eval --json` files (one per controller, the same worlds,
realism and evaluation seed) and prints the markdown table of
docs/results.md, "Table I on the recalibrated worlds": per environment and
on average, success, collision and trapped with their Wilson 95 %
intervals, as `eval` computed them (nothing is recomputed here).

    python3 scripts/table1.py --col "FRSVG(0)=results/table1/frsvg0-px4-like.json" \
        --col "reactive=results/dense/reactive-px4-like.json"

The paper's three columns are its Table I as docs/results.md has quoted it
since its first Table I (sparse worlds there, the paper's own worlds here:
the point of the recalibration is that ours should be as hard).
"""
import argparse
import json
import sys

PAPER = {  # env -> metric -> (DDPG, RSVG(0), FRSVG(0)), percent
    "I": {"success": (51.50, 81.00, 98.25), "collision": (0.25, 1.00, 2.25), "trapped": (47.50, 21.25, 1.00)},
    "II": {"success": (48.25, 78.75, 98.50), "collision": (0.50, 1.25, 3.50), "trapped": (59.25, 16.75, 0.25)},
    "III": {"success": (37.00, 65.25, 96.75), "collision": (1.25, 1.75, 1.75), "trapped": (52.75, 13.75, 1.75)},
    "IV": {"success": (34.75, 59.25, 97.00), "collision": (0.75, 13.50, 0.75), "trapped": (61.50, 22.50, 0.50)},
    "average": {"success": (42.88, 71.06, 97.63), "collision": (0.69, 4.38, 2.06), "trapped": (55.25, 18.56, 0.88)},
}
METRICS = ("success", "collision", "trapped")


def rate(row, metric):
    r, ci = row[f"{metric}_rate"], row[f"{metric}_ci"]
    return f"{100 * r:.2f} % [{100 * ci['lo']:.1f}, {100 * ci['hi']:.1f}]"


def rows_by_env(report):
    out = {r["env"]: r for r in report["envs"]}
    out["average"] = report["average"]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--col", action="append", required=True, metavar="NAME=JSON",
                    help="one of our columns: its header and an `eval --json` file")
    args = ap.parse_args()
    cols = []
    for c in args.col:
        name, sep, path = c.partition("=")
        if not sep:
            sys.exit(f"--col {c!r}: expected NAME=JSON")
        with open(path) as f:
            cols.append((name, rows_by_env(json.load(f))))
    head = ["env", "metric", "paper DDPG", "paper RSVG(0)", "paper FRSVG(0)"] + [n for n, _ in cols]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for env in ("I", "II", "III", "IV", "average"):
        for i, m in enumerate(METRICS):
            label = ("**average**" if env == "average" else f"ENV-{env}") if i == 0 else ""
            paper = [f"{v:.2f} %" for v in PAPER[env][m]]
            ours = []
            for name, rows in cols:
                if env not in rows:
                    sys.exit(f"{name}: no ENV-{env} in its report")
                ours.append(rate(rows[env], m))
            print("| " + " | ".join([label, m] + paper + ours) + " |")


if __name__ == "__main__":
    main()

"""Success by where the mission starts and ends (inside a perimeter block's
outline or not), from missions.csv: python3 classes.py"""
import csv
from collections import defaultdict
from math import sqrt

def wilson(k, n, z=1.96):
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return 100 * (c - h), 100 * (c + h)

rows = list(csv.DictReader(open(__file__.replace("classes.py", "missions.csv"))))
names = {("0", "0"): "neither", ("1", "0"): "start in a block", ("0", "1"): "goal in a block", ("1", "1"): "both"}
groups = defaultdict(list)
for r in rows:
    groups[names[(r["start_in_block"], r["goal_in_block"])]].append(r)
groups["all"] = rows
print("| missions | n | share | base | blocks known | buildings known | base's lost |")
print("|---|---|---|---|---|---|---|")
lost = sum(r["base"] != "success" for r in rows)
for k in ["neither", "start in a block", "goal in a block", "both", "all"]:
    g = groups[k]
    cells = []
    for col in ["base", "blocks_known", "buildings_known"]:
        s = sum(r[col] == "success" for r in g)
        lo, hi = wilson(s, len(g))
        cells.append(f"{100 * s / len(g):.1f} % [{lo:.1f}, {hi:.1f}]")
    l = sum(r["base"] != "success" for r in g)
    print(f"| {k} | {len(g)} | {100 * len(g) / len(rows):.1f} % | " + " | ".join(cells) + f" | {l} ({100 * l / lost:.0f} %) |")

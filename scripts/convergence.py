#!/usr/bin/env python3
"""Episodes and wall time to converge, from training metrics.csv files.

"Converged" = the first episode on the full task (the last curriculum stage)
at which the success rate of the last 100 finished full-task training episodes reaches
THRESHOLD (default 0.9). Also prints the full-task success rate over the
last 500 training episodes.

    python3 scripts/convergence.py results/learning/*-metrics.csv
"""
import csv
import sys

threshold = 0.9
paths = sys.argv[1:]
if paths and paths[0].startswith("--threshold="):
    threshold = float(paths.pop(0).split("=", 1)[1])
print(f"| run | episodes | env steps | wall time | first full-task episode with 100-episode success >= {threshold:.0%} (wall time) | full-task success, last 500 |")
print("|---|---|---|---|---|---|")
for path in paths:
    rows = list(csv.DictReader(open(path)))
    last_stage = max(int(r["stage"]) for r in rows)
    window, hit = [], None
    for r in rows:
        if int(r["stage"]) != last_stage:
            continue
        window.append(r["outcome"] == "success")
        window = window[-100:]
        if hit is None and len(window) == 100 and sum(window) / 100 >= threshold:
            hit = r
    full = [r["outcome"] == "success" for r in rows if int(r["stage"]) == last_stage][-500:]
    end = rows[-1]
    when = (f"{hit['episode']} ({float(hit['wall_s']) / 60:.0f} min)" if hit else "not reached")
    print(f"| {path} | {end['episode']} | {end['env_steps']} | {float(end['wall_s']) / 60:.0f} min "
          f"| {when} | {sum(full) / max(len(full), 1):.1%} |")

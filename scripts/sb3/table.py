"""The table of docs/results.md's "Outside trainers (Stable-Baselines3)":
success / collision / trapped with Wilson 95 % intervals, per environment
and on average, for our three policies (results/main-env/) beside the
outside trainers (results/sb3/), all on evaluation seed 0.

    .venv-sb3/bin/python scripts/sb3/table.py > /tmp/table.md
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from scipy.stats import binomtest

ROOT = Path(__file__).resolve().parents[2]
OURS = [
    ("our FRSVG(0)", "results/main-env/frsvg0.json", "policies/frsvg0.json"),
    ("our RSVG(0)", "results/main-env/rsvg0.json", "policies/rsvg0.json"),
    ("our DDPG", "results/main-env/ddpg.json", "policies/ddpg.json"),
]
OUTSIDE = [
    ("SB3 SAC", "results/sb3/sac.json"),
    ("SB3 PPO", "results/sb3/ppo.json"),
    ("sb3-contrib RecurrentPPO (stopped)", "results/sb3/recurrent_ppo.json"),
    ("sb3-contrib RecurrentPPO (full budget)", "results/sb3/recurrent_ppo-full.json"),
]
RATES = ("success", "collision", "trapped")


def cell(rate: float, n: int) -> str:
    """`rate` of `n` episodes with its Wilson 95 % interval (scipy)."""
    k = round(rate * n)
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return f"{100 * k / n:.2f} % [{100 * ci.low:.1f}, {100 * ci.high:.1f}]"


def rows(report: dict) -> list[tuple[str, int, dict]]:
    out = [(f"ENV-{e['env']}", e["episodes"], e) for e in report["envs"]]
    n = sum(e["episodes"] for e in report["envs"])
    return out + [("average", n, report["average"])]


def training_facts(name: str, report: dict, card: str | None) -> str:
    if card is not None:
        t = json.loads((ROOT / card).read_text())["training"]
        return f"{t['env_steps']:,} steps, {t['wall_time_s'] / 60:.0f} min"
    run = report["sb3"]["run"]
    done = "" if run["completed"] else " (stopped)"
    return (
        f"{run['env_steps']:,} steps{done}, {run['wall_time_s'] / 60:.0f} min "
        f"(CPU {run['cpu_time_s'] / 60:.0f} min, 1-min load {run['mean_load_1min']})"
    )


def main() -> int:
    present = [(n, p, c) for n, p, c in OURS] + [(n, p, None) for n, p in OUTSIDE if (ROOT / p).is_file()]
    reports = [(n, json.loads((ROOT / p).read_text()), c) for n, p, c in present]
    print("| env | metric | " + " | ".join(n for n, _, _ in reports) + " |")
    print("|---|---|" + "---|" * len(reports))
    table = [rows(r) for _, r, _ in reports]
    for i, (env, _, _) in enumerate(table[0]):
        for j, rate in enumerate(RATES):
            label = f"**{env}**" if env == "average" else env
            cells = [cell(t[i][2][f"{rate}_rate"], t[i][1]) for t in table]
            print(f"| {label if j == 0 else ''} | {rate} | " + " | ".join(cells) + " |")
    print("| training | env steps, wall time | " + " | ".join(training_facts(n, r, c) for n, r, c in reports) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

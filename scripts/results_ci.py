#!/usr/bin/env python3
"""Markdown tables of docs/results.md with Wilson 95 % intervals on every
rate, computed from the committed evaluation reports (results/*.json).

The interval is the one `navbridge eval` now writes into its reports
(src/stats.rs, `success_ci` ...): the same formula, pinned here to the same
published values (statsmodels' `proportion_confint(method="wilson")`).
Reports written before the intervals existed carry rates and episode
counts; rates are counts / episodes, so the counts are recovered exactly.

    python3 scripts/results_ci.py table1     # Table I (sparse worlds), ours beside the paper's
    python3 scripts/results_ci.py table1 "ours FRSVG(0)=results/x.json" ...   # the same from any eval reports
    python3 scripts/results_ci.py reactive   # the reactive baseline, per environment
    python3 scripts/results_ci.py sweeps     # density and scale (Fig. 10 / 11)
    python3 scripts/results_ci.py ablation   # Table II and the entropy bonus
    python3 scripts/results_ci.py ci 0.576 250   # one rate over n episodes (tables whose JSON is not committed)
    python3 scripts/results_ci.py --self-test
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RES = ROOT / "results"
Z95 = 1.959963984540054
RATES = ("success", "collision", "trapped")


def wilson95(hits: int, n: int) -> tuple[float, float]:
    """Wilson score 95 % interval of hits / n ([0, 1] when n is 0)."""
    if n == 0:
        return 0.0, 1.0
    p = min(hits, n) / n
    z2 = Z95 * Z95
    d = 1 + z2 / n
    c = (p + z2 / (2 * n)) / d
    h = Z95 / d * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    lo = 0.0 if hits == 0 else max(0.0, c - h)
    hi = 1.0 if hits >= n else min(1.0, c + h)
    return lo, hi


def paired_gap95(both: int, only_a: int, only_b: int, neither: int) -> tuple[float, float]:
    """95 % interval of p_a - p_b for paired outcomes (each mission flown
    by both sides): Newcombe's method 10 (Statistics in Medicine 17, 1998),
    Wilson intervals of each side combined with the pairs' correlation.
    `only_a`: successes of side a alone."""
    n = both + only_a + only_b + neither
    if n == 0:
        return -1.0, 1.0
    pa, pb = (both + only_a) / n, (both + only_b) / n
    la, ua = wilson95(both + only_a, n)
    lb, ub = wilson95(both + only_b, n)
    den = (both + only_a) * (only_b + neither) * (both + only_b) * (only_a + neither)
    phi = (both * neither - only_a * only_b) / math.sqrt(den) if den else 0.0
    d = pa - pb
    lo = d - math.sqrt(max(0.0, (pa - la) ** 2 - 2 * phi * (pa - la) * (ub - pb) + (ub - pb) ** 2))
    hi = d + math.sqrt(max(0.0, (ua - pa) ** 2 - 2 * phi * (ua - pa) * (pb - lb) + (pb - lb) ** 2))
    return max(-1.0, lo), min(1.0, hi)


def cell(row: dict, rate: str, digits: int = 2) -> str:
    """'98.25 % [97.6, 98.7]' for a report row's rate."""
    n = row["episodes"]
    r = row[f"{rate}_rate"]
    lo, hi = wilson95(round(r * n), n)
    return f"{100 * r:.{digits}f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def short(row: dict, rate: str) -> str:
    """'95.6 [92.3, 97.5]' (percent), for the sweep tables' dense cells."""
    n = row["episodes"]
    r = row[f"{rate}_rate"]
    lo, hi = wilson95(round(r * n), n)
    return f"{100 * r:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def load(rel: str) -> dict:
    return json.loads((RES / rel).read_text())


def rows(report: dict) -> list[tuple[str, dict]]:
    out = [(f"ENV-{r['env']}", r) for r in report["envs"]]
    return out + [("**average**", report["average"])]


# The paper's Table I (ENV-I..IV then the average: success, collision,
# trapped, %), as docs/results.md has quoted it since the first Table I.
PAPER = {
    "DDPG": [(51.50, 0.25, 47.50), (48.25, 0.50, 59.25), (37.00, 1.25, 52.75),
             (34.75, 0.75, 61.50), (42.88, 0.69, 55.25)],
    "RSVG(0)": [(81.00, 1.00, 21.25), (78.75, 1.25, 16.75), (65.25, 1.75, 13.75),
                (59.25, 13.50, 22.50), (71.06, 4.38, 18.56)],
    "FRSVG(0)": [(98.25, 2.25, 1.00), (98.50, 3.50, 0.25), (96.75, 1.75, 1.75),
                 (97.00, 0.75, 0.50), (97.63, 2.06, 0.88)],
}


def table1(ours: list[tuple[str, dict]] | None = None) -> str:
    """Table I, the paper's columns beside `ours` ((header, report) pairs);
    by default the sparse worlds' columns."""
    ours = ours or [
        ("our DDPG", load("main-env/ddpg.json")),
        ("our RSVG(0)", load("main-env/rsvg0.json")),
        ("our FRSVG(0)", load("main-env/frsvg0.json")),
        ("our FRSVG(0) sampled", load("main-env/frsvg0-sampled.json")),
        ("our reactive", load("reactive.json")),
    ]
    head = ["env", "metric"] + [f"paper {k}" for k in PAPER] + [n for n, _ in ours]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    # "short" (an arrival believed on the position estimate, outside the
    # goal radius) is a row only where a report counted one; reports from
    # before it was counted have none.
    shorts = any(r.get("short_rate", 0) > 0 for _, rep in ours for _, r in rows(rep))
    for i, (env, _) in enumerate(rows(ours[0][1])):
        for j, rate in enumerate(RATES):
            paper = [f"{PAPER[k][i][j]:.2f} %" for k in PAPER]
            mine = [cell(rows(rep)[i][1], rate) for _, rep in ours]
            lines.append("| " + " | ".join([env if j == 0 else "", rate] + paper + mine) + " |")
        if shorts:
            mine = [cell({"short_rate": 0.0, **rows(rep)[i][1]}, "short") for _, rep in ours]
            lines.append("| " + " | ".join(["", "short"] + ["-"] * len(PAPER) + mine) + " |")
    return "\n".join(lines)


def reactive() -> str:
    rep = load("reactive.json")
    lines = [
        "| env | episodes | success | collision | trapped | mean path (m) | mean steps |",
        "|---|---|---|---|---|---|---|",
    ]
    for env, r in rows(rep):
        rates = " | ".join(cell(r, k) for k in RATES)
        lines.append(
            f"| {env.strip('*')} | {r['episodes']} | {rates} | {r['mean_path_length_m']:.1f} | {r['mean_steps']:.1f} |"
        )
    return "\n".join(lines)


def sweeps() -> str:
    out = []
    for kind, points, what in [
        ("density", ["0.5", "1", "1.5", "2"], "ENV-IV"),
        ("scale", ["1", "2", "4"], "ENV-I..IV"),
    ]:
        who = ["reactive", "frsvg0", "rsvg0", "ddpg"]
        out.append(
            f"{kind} ({what}, 250 episodes per environment and point, seed 0): "
            "success / collision / trapped % [Wilson 95 %] · mean path"
        )
        out.append("")
        out.append(f"| {kind} | " + " | ".join(who) + " |")
        out.append("|---|" + "---|" * len(who))
        for x in points:
            cells = []
            for c in who:
                a = load(f"sweeps/{c}-{kind}-{x}.json")["average"]
                cells.append(
                    " / ".join(short(a, k) for k in RATES) + f" · {a['mean_path_length_m']:.0f} m"
                )
            out.append(f"| {x} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def ablation() -> str:
    runs = [
        ("ours: -3.0 ; 0.0 (0.2)", load("ablation/frsvg0-rvel-3.0-rstep-0.0.json")),
        ("ours: -0.5 ; -0.5 (0.2), shipped", load("main-env/frsvg0.json")),
        ("ours: -0.5 ; -0.5 (0), no entropy", load("ablation/frsvg0-no-entropy.json")),
    ]
    lines = [
        "| r_vel ; r_step (entropy) | success | trapped | collision | mean path | ENV-IV success / trapped |",
        "|---|---|---|---|---|---|",
        "| paper: -3.0 ; 0.0 | 14.75 % | 72.50 % | 3.25 % | 1274.63 m | |",
        "| paper: -0.5 ; -0.6 | 95.25 % | 2.25 % | 1.00 % | 425.78 m | |",
    ]
    for name, rep in runs:
        a = rep["average"]
        iv = next(r for r in rep["envs"] if r["env"] == "IV")
        lines.append(
            f"| {name} | {cell(a, 'success')} | {cell(a, 'trapped')} | {cell(a, 'collision')} "
            f"| {a['mean_path_length_m']:.1f} m | {short(iv, 'success')} / {short(iv, 'trapped')} |"
        )
    return "\n".join(lines)


def self_test() -> None:
    """The published values src/stats.rs is tested against."""
    for (k, n), (lo, hi) in {
        (0, 10): (0.0, 0.27753),
        (10, 10): (0.72247, 1.0),
        (50, 100): (0.40383, 0.59617),
        (1, 10): (0.01788, 0.40415),
    }.items():
        a, b = wilson95(k, n)
        assert abs(a - lo) < 5e-5 and abs(b - hi) < 5e-5, (k, n, a, b)
    # The paired gap (no published value pinned here): it holds the
    # observed gap, flips sign with the sides, narrows with agreement.
    for cells in [(40, 6, 2, 52), (12, 0, 5, 33), (0, 0, 0, 30), (25, 3, 3, 19)]:
        lo, hi = paired_gap95(*cells)
        n = sum(cells)
        d = (cells[1] - cells[2]) / n
        assert -1 <= lo <= d <= hi <= 1, (cells, lo, hi)
        flo, fhi = paired_gap95(cells[0], cells[2], cells[1], cells[3])
        assert abs(flo + hi) < 1e-12 and abs(fhi + lo) < 1e-12, cells
    agree = paired_gap95(45, 1, 1, 53)
    split = paired_gap95(23, 23, 23, 31)
    assert agree[1] - agree[0] < (split[1] - split[0]) / 2, (agree, split)
    print("ok")


def main(argv: list[str]) -> int:
    what = {"table1": table1, "reactive": reactive, "sweeps": sweeps, "ablation": ablation}
    if argv == ["--self-test"]:
        self_test()
        return 0
    if len(argv) == 3 and argv[0] == "ci":
        print(cell({"episodes": int(argv[2]), "x_rate": float(argv[1])}, "x"))
        return 0
    if len(argv) > 1 and argv[0] == "table1":
        cols = [c.partition("=") for c in argv[1:]]
        if any(not sep for _, sep, _ in cols):
            print("table1 NAME=REPORT.json ...: each column as its header, '=', an eval --json file", file=sys.stderr)
            return 2
        print(table1([(name, json.loads(Path(path).read_text())) for name, _, path in cols]))
        return 0
    if len(argv) != 1 or argv[0] not in what:
        print(__doc__, file=sys.stderr)
        return 2
    print(what[argv[0]]())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

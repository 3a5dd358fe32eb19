#!/usr/bin/env python3
"""What harsh's gusts do to the ground velocity under the old and the new
wind law of src/realism/wind.rs (docs/realism.md, "Wind"): the error's σ,
a 1 s step's drift, and the part of that drift the previous step's drift
does not predict. Pure Python, seeded; one axis.

    python3 scripts/gust_law.py [--sigma 1.0] [--tau 3.0] [--lag-tau 0.8]
"""
import argparse
import math
import random
import statistics

H = 0.05
DRAG, VEL_I = 0.45, 0.4


def gusts(n, sigma, tau, rng):
    a = math.exp(-H / tau)
    g = [rng.gauss(0, sigma)]
    for _ in range(n - 1):
        g.append(g[-1] * a + rng.gauss(0, sigma * math.sqrt(1 - a * a)))
    return g


def old_law(g):
    absorbed, out = g[0], []
    for w in g:
        absorbed += (w - absorbed) * H / 1.0
        out.append(w - absorbed)
    return out


def drag_law(g, gain_p):
    e, b, out = 0.0, DRAG * g[0], []
    for w in g:
        e = (e + (DRAG * w - b) * H) / (1 + H * (DRAG + gain_p))
        b += VEL_I * e * H
        out.append(e)
    return out


def report(name, err):
    step = int(round(1.0 / H))
    drift = [sum(err[k:k + step]) * H for k in range(0, len(err) - step, step)]
    surprise = [b - a for a, b in zip(drift, drift[1:])]
    print(f"{name:>10}: error σ {statistics.pstdev(err):.3f} m/s, "
          f"1 s drift σ {statistics.pstdev(drift):.3f} m, "
          f"unpredicted by the last step σ {statistics.pstdev(surprise):.3f} m")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigma", type=float, default=1.0, help="gust σ, m/s (harsh: 1)")
    ap.add_argument("--tau", type=float, default=3.0, help="gust correlation time, s")
    ap.add_argument("--lag-tau", type=float, default=0.8, help="velocity loop τ, s (harsh: 0.8)")
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    g = gusts(a.steps, a.sigma, a.tau, random.Random(a.seed))
    report("old", old_law(g))
    report("drag + PI", drag_law(g, 1.0 / a.lag_tau))


if __name__ == "__main__":
    main()

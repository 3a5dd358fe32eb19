"""Vector-env throughput from Python: navbridge.VectorEnv (stepped in Rust
on all cores) against gymnasium.vector.SyncVectorEnv of the single
navbridge env, for n = 1, 8, 64, and the per-step Python overhead of the
single env. One run, side by side; docs/benchmarks.md has the numbers.

    .venv/bin/python python/bench/vector_throughput.py [--steps 2000] [--env IV]

Both sides fly the same seeded uniform random actions from the same seeds,
through next-step autoresets (a reset draws and builds a new world, as in
training); steps/s counts environment steps (n per vector step).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import navbridge


def run(venv, actions: np.ndarray) -> float:
    venv.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        venv.step(a)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=2000, help="environment steps per case (n x vector steps)")
    ap.add_argument("--env", default="IV")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}, env ENV-{a.env}")
    print(f"{'n':>4} {'VectorEnv steps/s':>18} {'SyncVectorEnv steps/s':>22} {'ratio':>6} {'Rust share':>10}")
    for n in (1, 8, 64):
        t = max(a.steps // n, 20)
        actions = rng.uniform(-1, 1, (t, n, 3)).astype(np.float32)
        ours = navbridge.VectorEnv(n, env=a.env)
        w_ours = run(ours, actions)
        theirs = SyncVectorEnv(
            [lambda: navbridge.make_env(a.env) for _ in range(n)],
            autoreset_mode=AutoresetMode.NEXT_STEP,
        )
        w_theirs = run(theirs, actions)
        print(
            f"{n:>4} {n * t / w_ours:>18.0f} {n * t / w_theirs:>22.0f} {w_theirs / w_ours:>6.1f}"
            f" {ours.core_seconds / w_ours:>9.0%}"
        )
    # Per-step Python overhead of the single env: its step() from Python
    # minus the Rust core's time for the same steps (VectorEnv(1)'s clock).
    t = a.steps
    actions = rng.uniform(-1, 1, (t, 3)).astype(np.float32)
    env = navbridge.make_env(a.env)
    env.reset(seed=0)
    start = time.perf_counter()
    for act in actions:
        _, _, term, trunc, _ = env.step(act)
        if term or trunc:
            env.reset()
    py = (time.perf_counter() - start) / t
    one = navbridge.VectorEnv(1, env=a.env)
    w = run(one, actions[:, None, :])
    core = one.core_seconds / t
    print(
        f"single env: {1e6 * py:.1f} us per step from Python, {1e6 * core:.1f} us in Rust, "
        f"{1e6 * (py - core):.1f} us Python overhead per step (VectorEnv(1): {1e6 * w / t:.1f} us per step)"
    )


if __name__ == "__main__":
    main()

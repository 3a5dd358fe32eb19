#!/usr/bin/env python3
"""How much memory does a recurrent policy use? Flies the `eval` episodes
with the policy's state cleared every K steps.

`Policy.reset()` clears the LSTM's state and the previous action (the
policy's two inputs beyond the observation), so K = 1 makes a recurrent
policy memoryless and K = 0 (never) is the policy as `eval` flies it. A
policy whose success does not fall as K shrinks uses no memory worth the
name: it is a reactive rule in an LSTM's clothes.

    .venv/bin/python scripts/memory_probe.py --policy results/rdemo/frsvg0-rdemo-ep2400.safetensors \
        --envs I,II,III,IV --episodes 100 --realism px4-like --every 0,64,16,4,1 --json F

The episodes are `eval --seed S`'s (`eval_episode_seed(S, row, i)`), so
the K = 0 row reproduces `navbridge eval --policy P --seed S --realism R
--envs E --episodes N` exactly (the script checks it when given
`--check-against` an `eval --json` file of the same run). Needs the
navbridge Python package (scripts/test-all.sh installs it in .venv).
"""
import argparse
import json
import tempfile

import navbridge
from results_ci import wilson95
from wire_vs_harness import OUTCOMES


def fly(env, policy, seed, every):
    obs, _ = env.reset(seed=seed)
    policy.reset()
    t = 0
    while True:
        if every and t > 0 and t % every == 0:
            policy.reset()
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        t += 1
        if terminated or truncated:
            return info["outcome"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", required=True)
    ap.add_argument("--envs", default="I,II,III,IV")
    ap.add_argument("--scenario", action="append", default=[],
                    help="a scenario file instead of the built-in envs, as eval --scenario; repeat for several")
    ap.add_argument("--episodes", type=int, default=100, help="per environment")
    ap.add_argument("--seed", type=int, default=0, help="evaluation seed, as eval --seed")
    ap.add_argument("--realism", default="px4-like")
    ap.add_argument("--every", default="0,64,16,4,1",
                    help="comma-separated K: clear the state every K steps (0: never)")
    ap.add_argument("--check-against", help="an eval --json of the same episodes: K = 0 must match it")
    ap.add_argument("--json")
    a = ap.parse_args()
    envs = a.scenario or a.envs.split(",")
    policy = navbridge.Policy.load(a.policy)
    # A newer layout's policy reads more floats: the env gives its layout.
    config = None
    if policy.observation_width != navbridge.OBS_DIM:
        layout = 1 + navbridge.OBSERVATION_WIDTHS.index(policy.observation_width)
        tmp = tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False)
        tmp.write(f"observation_layout = {layout}\n")
        tmp.close()
        config = tmp.name
    out = {"policy": a.policy, "seed": a.seed, "realism": a.realism, "episodes_per_env": a.episodes, "rows": []}
    for k in [int(x) for x in a.every.split(",")]:
        counts = {}
        for row, e in enumerate(envs):
            env = (navbridge.make_env(scenario=e, realism=a.realism, config=config) if a.scenario
                   else navbridge.make_env(e, realism=a.realism, config=config))
            oc = [fly(env, policy, navbridge.eval_episode_seed(a.seed, row, i), k) for i in range(a.episodes)]
            counts[e] = {o: oc.count(o) for o in OUTCOMES}
            env.close()
        n = a.episodes * len(envs)
        s = sum(c["success"] for c in counts.values())
        coll = sum(c["collision"] for c in counts.values())
        lo, hi = wilson95(s, n)
        out["rows"].append({"every": k, "envs": counts, "success": s, "collision": coll, "episodes": n})
        per = " ".join(f"{e} {100 * counts[e]['success'] / a.episodes:.0f}%" for e in envs)
        print(f"K={k:>3}: success {100 * s / n:.2f} % [{100 * lo:.1f}, {100 * hi:.1f}], "
              f"collision {100 * coll / n:.2f} % ({per})", flush=True)
        if k == 0 and a.check_against:
            with open(a.check_against) as f:
                ref = json.load(f)
            for e, row in zip(envs, ref["envs"]):
                got = counts[e]["success"] / a.episodes
                assert abs(got - row["success_rate"]) < 1e-9, (row["env"], got, row["success_rate"])
            print("K=0 matches", a.check_against)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()

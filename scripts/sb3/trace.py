"""A fingerprint of the package's episodes: 16 seeded episodes (4 worlds x 4
seeds, even and odd) under one fixed action sequence, hashed. Two builds of
navbridge that print the same file fly the same episodes (used to check that
the runs trained on a pre-commit wheel of branch `py` saw what the committed
package gives: docs/results.md).

    .venv-sb3/bin/python scripts/sb3/trace.py /tmp/trace.json
"""

import hashlib
import json
import sys

import numpy as np

import navbridge

out = {}
actions = np.random.default_rng(123).uniform(-1, 1, (120, 3)).astype(np.float32)
for world in ["I", "II", "III", "IV"]:
    env = navbridge.make_env(env=world)
    for seed in [2, 4, 1 << 41, navbridge.eval_episode_seed(0, 0, 0)]:
        obs, info = env.reset(seed=seed)
        h, rewards = hashlib.sha256(obs.tobytes()), []
        for a in actions:
            obs, r, terminated, truncated, info = env.step(a)
            h.update(obs.tobytes())
            rewards.append(r)
            if terminated or truncated:
                break
        out[f"{world}/{seed}"] = [h.hexdigest(), float(np.sum(rewards)), len(rewards), info["outcome"]]
json.dump(out, open(sys.argv[1], "w"), indent=1)
print(len(out), "traces")

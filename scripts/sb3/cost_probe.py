"""What a trainer's settings cost per environment step, without the
simulator: the trainer learns on a stand-in env of our spaces (41 inputs,
3 actions, 100-step episodes, random observations), so only the trainer's
own work is timed. This chose the departures in algos.py (docs/results.md).

    .venv-sb3/bin/python scripts/sb3/cost_probe.py sac --n-envs 4 --width 64 --steps 2000
    .venv-sb3/bin/python scripts/sb3/cost_probe.py recurrent_ppo --n-envs 8 --n-steps 64 --batch 512 --lstm 64 --steps 4096
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class StandIn(gym.Env):
    """Random 41-d observations, zero reward, truncated after 100 steps."""

    observation_space = spaces.Box(-1, 1, (41,), np.float32)
    action_space = spaces.Box(-1, 1, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(41, np.float32), {}

    def step(self, action):
        self.t += 1
        return self.np_random.random(41).astype(np.float32), 0.0, False, self.t >= 100, {}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("algo", choices=["sac", "ppo", "recurrent_ppo"])
    p.add_argument("--n-envs", type=int, default=4)
    p.add_argument("--steps", type=int, default=2048)
    p.add_argument("--width", type=int, default=64, help="SAC hidden widths")
    p.add_argument("--n-steps", type=int, default=128, help="(Recurrent)PPO steps per slot and rollout")
    p.add_argument("--batch", type=int, default=128, help="(Recurrent)PPO minibatch")
    p.add_argument("--lstm", type=int, default=256, help="RecurrentPPO LSTM width")
    a = p.parse_args()

    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import DummyVecEnv
    from sb3_contrib import RecurrentPPO

    torch.set_num_threads(1)
    venv = DummyVecEnv([StandIn] * a.n_envs)
    if a.algo == "sac":
        model = SAC("MlpPolicy", venv, learning_starts=0, policy_kwargs=dict(net_arch=[a.width] * 2), device="cpu", seed=0)
    elif a.algo == "ppo":
        model = PPO("MlpPolicy", venv, n_steps=a.n_steps, batch_size=a.batch, device="cpu", seed=0)
    else:
        model = RecurrentPPO(
            "MlpLstmPolicy", venv, n_steps=a.n_steps, batch_size=a.batch,
            policy_kwargs=dict(lstm_hidden_size=a.lstm), device="cpu", seed=0,
        )
    t0 = time.monotonic()
    model.learn(a.steps)
    wall = time.monotonic() - t0
    print(f"{a}: {a.steps / wall:.0f} env steps/s ({wall:.1f} s), load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()

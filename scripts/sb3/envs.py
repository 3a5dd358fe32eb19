"""The training side of the Stable-Baselines3 check: the benchmark worlds as
SB3 vector environments, built from the navbridge package (the same Rust core
``navbridge eval`` runs), and the observation our recurrent policies see.

Choices (docs/results.md, "Outside trainers (Stable-Baselines3)"):

* Worlds: the four Gymnasium ids in one SB3 ``DummyVecEnv``; slot ``i`` flies
  ``navbridge/ENV-{I,II,III,IV}-v0`` by ``i % 4``, so every update sees all
  four worlds. (``navbridge.VectorEnv`` steps one world kind per vector and
  uses Gymnasium's next-step autoreset, SB3 wants same-step autoreset; the
  simulator is ~10 us a step against ~1 ms of torch per step, so Python
  stepping costs little here.)
* Seeds: every reset is seeded explicitly with an *even* episode seed
  (:func:`training_seed`); evaluation episodes (``navbridge eval``,
  ``navbridge.eval_episode_seed``) are odd, so no training episode is an
  evaluation episode, by construction. ``reset(seed=s)`` flies episode seed
  ``s`` itself (docs/python.md); the wrapper checks ``info["episode_seed"]``.
* Observation: the env's Box(38,) followed by the previous action (3, zero
  at the start of an episode), the 41 inputs our FRSVG(0) and RSVG(0) take
  (policy card: ``prev_action_input``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import navbridge

#: The benchmark worlds, in the order of `navbridge eval --envs I,II,III,IV`.
WORLDS = ("I", "II", "III", "IV")


def training_seed(run_seed: int, slot: int, episode: int) -> int:
    """The even episode seed of a slot's `episode`-th reset in run `run_seed`.

    Distinct for every (run_seed < 2**22, slot < 256, episode < 2**32) and
    even, so never an evaluation seed (those are odd, src/seed.rs).
    """
    if not (0 <= run_seed < 1 << 22 and 0 <= slot < 1 << 8 and 0 <= episode < 1 << 32):
        raise ValueError(
            f"training seed out of range: run seed {run_seed} (< 2^22), slot {slot} (< 256), "
            f"episode {episode} (< 2^32)"
        )
    return ((run_seed << 40) | (slot << 32) | episode) << 1


class PreviousAction(gym.ObservationWrapper):
    """Appends the previous action (zeros after reset) to the observation:
    Box(38,) -> Box(41,), the input of our recurrent policies."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        inner = env.observation_space
        low = np.concatenate([inner.low, -np.ones(3, np.float32)])
        high = np.concatenate([inner.high, np.ones(3, np.float32)])
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._prev = np.zeros(3, np.float32)

    def reset(self, **kwargs: Any):
        self._prev = np.zeros(3, np.float32)
        return super().reset(**kwargs)

    def step(self, action):
        # What the vehicle flies: the core clamps to [-1, 1] (vehicle::sanitize).
        self._prev = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        return super().step(action)

    def observation(self, observation):
        return with_previous(observation, self._prev)


def with_previous(observation: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """The 41-vector: observation then previous action, float32."""
    return np.concatenate([np.asarray(observation, np.float32), prev]).astype(np.float32)


class TrainingSeeds(gym.Wrapper):
    """Seeds every reset with the next even training seed of its slot (any
    seed SB3 passes is replaced), and puts the world's name in `info`."""

    def __init__(self, env: gym.Env, run_seed: int, slot: int, world: str) -> None:
        super().__init__(env)
        self.run_seed, self.slot, self.world = run_seed, slot, world
        self.episodes = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        s = training_seed(self.run_seed, self.slot, self.episodes)
        self.episodes += 1
        obs, info = self.env.reset(seed=s, options=options)
        if info.get("episode_seed") != s or s % 2:
            raise RuntimeError(f"slot {self.slot}: reset flew seed {info.get('episode_seed')}, not {s}")
        info["world"] = self.world
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["world"] = self.world
        return obs, reward, terminated, truncated, info


def make_slot(run_seed: int, slot: int, monitor_dir: str | None):
    """A thunk for slot `slot`: world by slot % 4, training seeds, previous
    action, and SB3's Monitor (returns, lengths, outcome, world) as CSV."""

    def thunk() -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        world = WORLDS[slot % len(WORLDS)]
        env: gym.Env = navbridge.make_env(env=world)
        env = TrainingSeeds(env, run_seed, slot, world)
        env = PreviousAction(env)
        filename = None if monitor_dir is None else f"{monitor_dir}/slot{slot:02d}"
        return Monitor(env, filename, info_keywords=("outcome", "world"))

    return thunk


def training_vec_env(n_envs: int, run_seed: int, monitor_dir: str | None):
    """`n_envs` slots (a multiple of 4, so the worlds are equally stepped)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    if n_envs < 1 or n_envs % len(WORLDS):
        raise ValueError(f"n_envs {n_envs}: must be a positive multiple of {len(WORLDS)}")
    return DummyVecEnv([make_slot(run_seed, i, monitor_dir) for i in range(n_envs)])

"""A Gymnasium 1.x vector environment stepped in Rust on all cores."""

from __future__ import annotations

import os
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _navbridge
from ._checks import check_layout, check_realism, check_seed, number, path_or_none
from .env import action_space, observation_space


class VectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of one environment (see :class:`NavbridgeEnv`),
    stepped together by the Rust core on a rayon pool (all cores), numpy
    arrays in and out, no Python loop over the environments.

    Autoreset is next-step (Gymnasium 1.x's default): the step after a
    slot's episode ends resets that slot, ignores its action, and returns
    the new episode's first observation with reward 0 and neither flag set
    (``info["stepped"]`` is False there). ``reset(seed=s)`` seeds slot i
    with ``s + i`` (a list gives one seed per slot), exactly as
    ``gymnasium.vector.SyncVectorEnv`` seeds its copies of
    :class:`NavbridgeEnv`, and the episodes after it follow the same
    per-slot seed streams, so both give the same numbers.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        env: str = "IV",
        realism: str | None = None,
        density: float = 1.0,
        scale: float = 1.0,
        scenario: str | os.PathLike[str] | None = None,
        config: str | os.PathLike[str] | None = None,
        seed: int | None = None,
        observation_layout: int | None = None,
    ) -> None:
        realism = check_realism(realism)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int):
            raise TypeError(f"invalid num_envs: {num_envs!r} is not an integer")
        if not isinstance(env, str):
            raise TypeError(f"invalid env: {env!r} is not a string such as 'IV'")
        self._core = _navbridge.VectorEnv(
            num_envs,
            env=env,
            scenario=path_or_none(scenario, "scenario"),
            density=number(density, "density"),
            scale=number(scale, "scale"),
            config=path_or_none(config, "config"),
            seed=check_seed(seed),
            realism=realism,
            observation_layout=check_layout(observation_layout),
        )
        self.num_envs = num_envs
        self.single_observation_space = observation_space(self._core.observation_width)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self.max_steps: int = self._core.max_steps

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seeds: list[int | None] | None
        if seed is None:
            seeds = None
        elif isinstance(seed, (list, tuple)):
            if len(seed) != self.num_envs:
                raise ValueError(
                    f"invalid seed: {len(seed)} seeds for {self.num_envs} environments"
                )
            seeds = [check_seed(s) for s in seed]
        else:
            first = check_seed(seed)
            assert first is not None
            seeds = [check_seed(first + i) for i in range(self.num_envs)]
        if seeds is not None and seeds[0] is not None:
            super().reset(seed=seeds[0])
        obs, episode_seeds = self._core.reset(seeds)
        every = np.ones(self.num_envs, dtype=bool)
        info = {"episode_seed": np.frombuffer(episode_seeds, np.uint64), "_episode_seed": every}
        return self._obs(obs), info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = np.ascontiguousarray(actions, dtype=np.float32)
        if a.shape != (self.num_envs, 3):
            raise ValueError(
                f"invalid actions: expected shape ({self.num_envs}, 3), got {a.shape}"
            )
        obs, rewards, terminated, truncated, raw = self._core.step(a)
        return (
            self._obs(obs),
            np.frombuffer(rewards, np.float64),
            np.frombuffer(terminated, np.bool_),
            np.frombuffer(truncated, np.bool_),
            _vector_info(raw, self.num_envs),
        )

    def _obs(self, raw: bytearray) -> np.ndarray:
        return np.frombuffer(raw, np.float32).reshape(self.num_envs, self._core.observation_width)

    @property
    def core_seconds(self) -> float:
        """Seconds spent stepping inside Rust so far (the rest of a step's
        time is the Python side: docs/benchmarks.md)."""
        return self._core.core_seconds


def _vector_info(raw: dict[str, Any], n: int) -> dict[str, Any]:
    """Gymnasium's vector info layout: an array per key and a ``_key`` mask
    saying which slots carry it (reward terms only where a slot stepped)."""
    every = np.ones(n, dtype=bool)
    stepped = np.frombuffer(raw["stepped"], np.bool_)
    terms: dict[str, np.ndarray] = {}
    for k, v in raw["reward_terms"].items():
        terms[k] = np.frombuffer(v, np.float32)
        terms["_" + k] = stepped
    return {
        "outcome": np.array(raw["outcome"], dtype=object),
        "_outcome": every,
        "distance_to_goal_m": np.frombuffer(raw["distance_to_goal_m"], np.float32),
        "_distance_to_goal_m": every,
        "episode_seed": np.frombuffer(raw["episode_seed"], np.uint64),
        "_episode_seed": every,
        "stepped": stepped,
        "_stepped": every,
        "reward_terms": terms,
        "_reward_terms": stepped,
    }

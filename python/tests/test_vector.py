"""The vector environment against Gymnasium's SyncVectorEnv of the single
env: same numbers, step by step, through next-step autoresets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import navbridge


@pytest.mark.parametrize("layout", [1, 2, 3])
def test_vector_env_equals_sync_vector_env(short_config, tmp_path, layout: int) -> None:
    """Every observation layout: 38 floats, 41 with the velocity, 42 with
    the headroom."""
    if layout > 1:
        wide = tmp_path / f"layout{layout}.toml"
        wide.write_text(f"observation_layout = {layout}\n" + short_config.read_text())
        short_config = wide
    n = 5
    ours = navbridge.VectorEnv(n, env="IV", config=short_config)
    theirs = SyncVectorEnv(
        [lambda: navbridge.make_env("IV", config=short_config) for _ in range(n)],
        autoreset_mode=AutoresetMode.NEXT_STEP,
    )
    assert ours.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert ours.single_observation_space == theirs.single_observation_space
    assert ours.single_action_space == theirs.single_action_space
    assert ours.observation_space == theirs.observation_space
    assert ours.action_space == theirs.action_space
    assert ours.single_observation_space.shape == ({1: 38, 2: 41, 3: 42}[layout],)
    o1, i1 = ours.reset(seed=21)
    o2, i2 = theirs.reset(seed=21)
    assert np.array_equal(o1, o2) and o1 in ours.observation_space
    assert np.array_equal(i1["episode_seed"], i2["episode_seed"])
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(40):
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        s1, s2 = ours.step(a), theirs.step(a)
        for x, y in zip(s1[:4], s2[:4]):
            assert x.dtype == y.dtype and np.array_equal(x, y)
        assert s1[0] in ours.observation_space
        assert list(s1[4]["outcome"]) == list(s2[4]["outcome"])
        assert np.array_equal(s1[4]["distance_to_goal_m"], s2[4]["distance_to_goal_m"])
        resets += int(np.sum(~s1[4]["stepped"]))
    assert resets >= n, "the run must cross autoresets"
    assert ours.core_seconds > 0
    theirs.close()
    ours.close()


def test_vector_env_bad_arguments() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        navbridge.VectorEnv(0)
    with pytest.raises(ValueError, match="unknown environment"):
        navbridge.VectorEnv(2, env="VI")
    v = navbridge.VectorEnv(3, env="I")
    with pytest.raises(ValueError, match="3 seeds|seeds for 3"):
        v.reset(seed=[1, 2])
    v.reset(seed=[1, None, 3])
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        v.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="not finite"):
        v.step(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="realism"):
        navbridge.VectorEnv(2, realism="sim2real")

"""The Gymnasium environment: Gymnasium's own checker on every id, the
observation and seeding contract, rendering, and bad arguments."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import navbridge


@pytest.mark.parametrize("env_id", list(navbridge.ENV_IDS.values()))
def test_check_env_passes_for_every_id(env_id: str) -> None:
    env = gym.make(env_id)
    check_env(env.unwrapped)
    assert env.observation_space.shape == (38,)
    assert env.observation_space.dtype == np.float32
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    env.close()


def test_reset_seed_flies_the_eval_episode(cli_eval) -> None:
    """reset(seed=eval_episode_seed(S, row, i)) + the bundled policy gives
    exactly the episodes `navbridge eval --seed S` scores."""
    report = cli_eval("--envs", "III", "--episodes", "3", "--seed", "4")
    policy = navbridge.Policy.bundled()
    env = navbridge.make_env("III", observation_layout=policy.observation_layout)
    outcomes, steps, paths, returns = [], [], [], []
    for i in range(3):
        obs, info = env.reset(seed=navbridge.eval_episode_seed(4, 0, i))
        assert info["episode_seed"] == navbridge.eval_episode_seed(4, 0, i)
        policy.reset()
        ret = np.float32(0.0)
        while True:
            obs, r, terminated, truncated, info = env.step(policy.act(obs))
            ret = np.float32(ret + np.float32(r))
            if terminated or truncated:
                break
        assert terminated == (info["outcome"] in ("success", "collision"))
        assert truncated == (info["outcome"] == "trapped")
        outcomes.append(info["outcome"])
        steps.append(info["steps"])
        paths.append(info["path_length_m"])
        returns.append(float(ret))
    row = report["envs"][0]
    assert row["success_rate"] == outcomes.count("success") / 3
    assert row["collision_rate"] == outcomes.count("collision") / 3
    assert row["mean_steps"] == sum(steps) / 3
    assert row["mean_path_length_m"] == sum(paths) / 3
    assert row["mean_return"] == sum(returns) / 3


def test_info_and_unseeded_resets_are_reproducible() -> None:
    a, b = navbridge.make_env("I", seed=3), navbridge.make_env("I")
    o1, i1 = a.reset()
    o2, i2 = b.reset(seed=3)
    assert np.array_equal(o1, o2) and i1["episode_seed"] == 3
    assert np.array_equal(a.reset()[0], b.reset()[0])
    _, r, _, _, info = a.step(np.zeros(3, np.float32))
    assert set(info["reward_terms"]) == {"transfer", "obstacle", "speed", "safe", "step", "terminal"}
    assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-4)
    assert info["distance_to_goal_m"] > 0 and info["outcome"] == "running"


def test_render_draws_the_trajectory_as_it_grows() -> None:
    # Flown by the bundled policy on ENV-I (no operating band), so that the
    # 20 steps are a flight, not a crash into the recalibrated forest.
    policy = navbridge.Policy.bundled()
    env = navbridge.make_env("I", render_mode="rgb_array", observation_layout=3)
    obs, _ = env.reset(seed=11)
    first = env.render()
    assert first is not None and first.shape == (480, 480, 3) and first.dtype == np.uint8
    drawn = []
    for k in range(1, 21):
        obs, _, terminated, truncated, _ = env.step(policy.act(obs))
        assert not (terminated or truncated)
        if k in (10, 20):
            later = env.render()
            assert later.shape == first.shape
            drawn.append(np.count_nonzero(np.any(later != first, axis=2)))
    assert 0 < drawn[0] < drawn[1], f"the track is drawn and grows: {drawn} pixels"
    assert navbridge.make_env("II").render() is None


def test_bad_arguments_raise_with_the_rust_message(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown environment \"V\""):
        navbridge.make_env("V")
    with pytest.raises(gym.error.Error):
        gym.make("navbridge/ENV-V-v0")
    with pytest.raises(ValueError, match="--density"):
        navbridge.make_env("I", density=-1.0)
    with pytest.raises(ValueError, match="--scale"):
        navbridge.make_env("I", scale=1000.0)
    with pytest.raises(ValueError, match="realism"):
        navbridge.make_env("I", realism="noisy")
    navbridge.make_env("I", realism="ideal")
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        navbridge.make_env(scenario=tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("dt_s = 1.0\nno_such_field = 3\n")
    with pytest.raises(ValueError, match="bad.toml.*line 2"):
        navbridge.make_env("I", config=bad)
    with pytest.raises(ValueError, match="render_mode"):
        navbridge.make_env("I", render_mode="human")
    env = navbridge.make_env("I")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    env.reset(seed=1)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(TypeError):
        navbridge.make_env(4)


def test_stepping_a_finished_episode_raises(short_config) -> None:
    env = navbridge.make_env("I", config=short_config)
    env.reset(seed=2)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.array([0.0, -1.0, 0.0], np.float32))
        done = term or trunc
    with pytest.raises(RuntimeError, match="step after the episode ended"):
        env.step(np.zeros(3, np.float32))


def test_realism_presets_change_what_the_policy_sees_and_are_seeded() -> None:
    """px4-like flies the same episode with noisy ranges and a drifting
    estimate; the same seed gives the same noise."""
    ideal = navbridge.make_env("II", realism="ideal")
    noisy = navbridge.make_env("II", realism="px4-like")
    again = navbridge.make_env("II", realism="px4-like")
    a, _ = ideal.reset(seed=11)
    b, _ = noisy.reset(seed=11)
    c, _ = again.reset(seed=11)
    assert not np.array_equal(a, b)
    assert np.array_equal(b, c)
    for _ in range(5):
        b = noisy.step(np.array([0.0, 1.0, 0.0], dtype=np.float32))[0]
        c = again.step(np.array([0.0, 1.0, 0.0], dtype=np.float32))[0]
    assert np.array_equal(b, c)


def test_layout_2_appends_the_velocity_and_layout_1_policies_read_its_prefix(tmp_path, root) -> None:
    """``observation_layout = 2`` in the config gives Box(41,) whose last
    three values are the vehicle's velocity (0 at rest, forward after a full
    throttle step); a layout-1 policy (the sparse-era bundled one) acts the
    same on the 41 floats as on their first 38, and refuses any other width
    by name."""
    cfg = tmp_path / "layout2.toml"
    cfg.write_text("observation_layout = 2\n")
    env = navbridge.make_env("I", config=cfg)
    check_env(env.unwrapped)
    assert env.observation_space.shape == (41,)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (41,) and np.all(obs[38:] == 0.0)
    obs, *_ = env.step(np.array([0.0, 1.0, 0.0], np.float32))
    assert obs[38] > 0.1, obs[38:]
    plain, _ = navbridge.make_env("I").reset(seed=3)
    assert np.array_equal(plain, env.reset(seed=3)[0][:38])
    policy = navbridge.Policy.load(root / "results/sparse-bundled/frsvg0.safetensors")
    assert (policy.observation_width, policy.observation_layout) == (38, 1)
    wide, _ = env.reset(seed=5)
    policy.reset()
    a = policy.act(wide)
    policy.reset()
    assert np.array_equal(a, policy.act(wide[:38]))
    with pytest.raises(ValueError, match=r"expected shape \(38,\) or \(41,\) or \(42,\)"):
        policy.act(wide[:40])


def test_layout_3_appends_the_headroom_below_the_band(tmp_path) -> None:
    """``observation_layout = 3`` gives Box(42,): layout 2's 41 floats, then
    the headroom below the operating ceiling over 20 m, in [-1, 1]. ENV-I
    has no band (a 100 m ceiling, missions at 3-20 m): it reads 1; ENV-IV's
    band tops out at 30 m, so some starts read below 1."""
    cfg = tmp_path / "layout3.toml"
    cfg.write_text("observation_layout = 3\n")
    narrower = tmp_path / "layout2.toml"
    narrower.write_text("observation_layout = 2\n")
    env = navbridge.make_env("IV", config=cfg)
    check_env(env.unwrapped)
    assert env.observation_space.shape == (42,)
    two = navbridge.make_env("IV", config=narrower)
    heads = []
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        assert np.array_equal(obs[:41], two.reset(seed=seed)[0])
        heads.append(obs[41])
    assert all(0.0 < h <= 1.0 for h in heads) and min(heads) < 1.0, heads
    forest = navbridge.make_env("I", config=cfg)
    assert forest.reset(seed=1)[0][41] == 1.0
    # The keyword sets the same field: the bundled policy's layout.
    assert navbridge.Policy.bundled().observation_layout == 3
    kw = navbridge.make_env("IV", observation_layout=3)
    assert kw.observation_space.shape == (42,)
    assert np.array_equal(kw.reset(seed=2)[0], env.reset(seed=2)[0])
    with pytest.raises(ValueError, match="observation layout 4"):
        navbridge.make_env("IV", observation_layout=4)
    for huge in (-1, 2**32, 2**70):
        with pytest.raises(ValueError, match="observation_layout"):
            navbridge.make_env("IV", observation_layout=huge)
    with pytest.raises(TypeError, match="observation_layout"):
        navbridge.make_env("IV", observation_layout="3")


def test_a_card_s_memory_horizon_bounds_what_the_policy_remembers(tmp_path) -> None:
    """A card with ``memory_steps`` flies on at most that much LSTM
    history: after it, the first observation moves the action a hundredth
    as much as without (only the previous action, an input that is never
    cleared, still carries a trace of it)."""
    import json
    import shutil

    sparse = Path(__file__).resolve().parents[2] / "results/sparse-bundled"
    shutil.copy(sparse / "frsvg0.safetensors", tmp_path / "m.safetensors")
    card = json.loads((sparse / "frsvg0.json").read_text())
    card["memory_steps"] = 4
    (tmp_path / "m.json").write_text(json.dumps(card))
    bounded = navbridge.Policy.load(tmp_path / "m.safetensors")
    whole = navbridge.Policy.load(sparse / "frsvg0.safetensors")
    assert navbridge.Policy.bundled().memory_steps == 32
    assert (bounded.memory_steps, whole.memory_steps) == (4, None)

    def fly(policy, first: float) -> np.ndarray:
        policy.reset()
        for t in range(12):
            a = policy.act(np.full(38, first if t == 0 else 0.3, np.float32))
        return a

    gap = lambda p: float(np.max(np.abs(fly(p, -1.0) - fly(p, 1.0))))
    assert gap(whole) > 1e-3
    assert gap(bounded) < gap(whole) / 10, (gap(bounded), gap(whole))
    card["memory_steps"] = 1
    (tmp_path / "m.json").write_text(json.dumps(card))
    with pytest.raises(ValueError, match="memory_steps"):
        navbridge.Policy.load(tmp_path / "m.safetensors")

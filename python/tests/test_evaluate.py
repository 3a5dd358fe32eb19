"""`navbridge.evaluate` against the CLI's JSON on the same seeds, Python
controllers scored by the same harness, and the policy's recurrent state."""

from __future__ import annotations

import numpy as np
import pytest

import navbridge


def test_evaluate_equals_the_cli_json(cli_eval, root) -> None:
    args = ("--envs", "I,IV", "--episodes", "4", "--seed", "9", "--density", "1.5")
    kw = dict(envs="I,IV", episodes=4, seed=9, density=1.5)
    assert navbridge.evaluate("reactive", **kw) == cli_eval("--controller", "reactive", *args)
    assert navbridge.evaluate("bug", **kw) == cli_eval("--controller", "bug", *args)
    assert navbridge.evaluate("mapper", **kw) == cli_eval("--controller", "mapper", *args)
    # Under a lag, where it is not the plain mapper.
    lag = ("--realism", "px4-like")
    looped = navbridge.evaluate("mapper-loop", realism="px4-like", **kw)
    assert looped == cli_eval("--controller", "mapper-loop", *args, *lag)
    assert looped["policy"] == "mapper-loop"
    assert looped != navbridge.evaluate("mapper", realism="px4-like", **kw)
    assert navbridge.evaluate(None, **kw) == cli_eval(*args)
    governed = navbridge.evaluate(None, realism="px4-like", governor=True, **kw)
    assert governed == cli_eval(*args, *lag, "--governor")
    assert governed["governed"] is True
    assert governed != navbridge.evaluate(None, realism="px4-like", **kw)
    with pytest.raises(ValueError, match="governor"):
        navbridge.evaluate(None, governor="yes", **kw)
    escaped = navbridge.evaluate(None, realism="px4-like", escape=True, **kw)
    assert escaped == cli_eval(*args, *lag, "--escape")
    assert escaped["escaped"] is True
    with pytest.raises(ValueError, match="escape"):
        navbridge.evaluate(None, escape=1, **kw)
    with pytest.raises(ValueError, match="escape.*planner"):
        navbridge.evaluate("mapper-loop", escape=True, **kw)
    guided = navbridge.evaluate(None, realism="px4-like", escape=True, guide=True, **kw)
    assert guided == cli_eval(*args, *lag, "--escape", "--guide")
    assert guided["guided"] is True
    with pytest.raises(ValueError, match="guide.*escape"):
        navbridge.evaluate(None, guide=True, **kw)
    known = navbridge.evaluate("mapper-loop", realism="px4-like", known_buildings=True, **kw)
    assert known == cli_eval("--controller", "mapper-loop", *args, *lag, "--known-buildings")
    assert known["known_buildings"] is True
    with pytest.raises(ValueError, match="known_buildings"):
        navbridge.evaluate("mapper-loop", known_buildings="yes", **kw)
    wrong = navbridge.evaluate("mapper-loop", realism="px4-like", known_buildings=True,
                               prior_offset=2, prior_missing=0.3, **kw)
    assert wrong == cli_eval("--controller", "mapper-loop", *args, *lag, "--known-buildings",
                             "--prior-offset", "2", "--prior-missing", "0.3")
    assert wrong["prior_error"] == {"offset_m": 2.0, "missing": pytest.approx(0.3)}
    with pytest.raises(ValueError, match="prior_offset.*needs known_buildings=True"):
        navbridge.evaluate("mapper-loop", prior_offset=2, **kw)
    with pytest.raises(ValueError, match="prior_missing.*outside"):
        navbridge.evaluate("mapper-loop", known_buildings=True, prior_missing=2, **kw)
    policy = str(root / "policies" / "frsvg0.safetensors")
    cli = cli_eval("--policy", policy, *args)
    assert navbridge.evaluate(navbridge.Policy.load(policy), **kw) == cli
    assert navbridge.evaluate(policy, threads=1, **kw) == cli
    assert cli["policy"] == policy and cli["algo"] == "frsvg0"
    # With the oracle's path efficiency, as `navbridge eval` by default.
    # (Seed 2: one of its two ENV-I missions succeeds, so there is an
    # efficiency to compare; seed 1's both fail on today's ENV-I.)
    few = dict(envs="I", episodes=2, seed=2)
    planned = navbridge.evaluate("reactive", efficiency=True, **few)
    assert planned == cli_eval("--controller", "reactive", "--envs", "I", "--episodes", "2",
                               "--seed", "2", "--efficiency")
    assert planned["average"]["path_efficiency"] > 0


def test_a_python_controller_is_scored_like_the_same_rust_one(root) -> None:
    """A layout-1 policy (the sparse-era bundled one) driven from Python
    through a plain callable gives the numbers the Rust harness gives it
    directly."""
    sparse = root / "results" / "sparse-bundled" / "frsvg0.safetensors"
    inner = navbridge.Policy.load(sparse)
    seen = {"resets": 0}

    class Outside:
        def reset(self) -> None:
            seen["resets"] += 1
            inner.reset()

        def act(self, obs: np.ndarray) -> np.ndarray:
            assert obs.dtype == np.float32 and obs.shape == (38,)
            return inner.act(obs)

    kw = dict(envs="II", episodes=3, seed=2)
    ours = navbridge.evaluate(navbridge.Policy.load(sparse), **kw)
    outside = navbridge.evaluate(Outside(), name="outside", **kw)
    assert outside["policy"] == "outside" and outside["algo"] == "python"
    assert outside["envs"] == ours["envs"] and outside["average"] == ours["average"]
    assert seen["resets"] == 3


def test_policy_keeps_its_recurrent_state() -> None:
    p = navbridge.Policy.bundled()
    env = navbridge.make_env("I", observation_layout=p.observation_layout)
    obs, _ = env.reset(seed=5)
    a1 = p.act(obs)
    a2 = p.act(obs)
    p.reset()
    a3 = p.act(obs)
    assert a1.shape == (3,) and a1.dtype == np.float32
    assert np.array_equal(a1, a3)
    assert not np.array_equal(a1, a2), "the second step sees the carried state"
    assert p.algorithm == "frsvg0" and p.path == navbridge.BUNDLED_POLICY


def test_a_damaged_policy_file_is_a_value_error(tmp_path, root) -> None:
    card = (root / "policies" / "frsvg0.json").read_text()
    (tmp_path / "p.json").write_text(card)
    (tmp_path / "p.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="p.safetensors"):
        navbridge.Policy.load(tmp_path / "p.safetensors")
    (tmp_path / "q.json").write_text("{")
    (tmp_path / "q.safetensors").write_bytes((root / "policies" / "frsvg0.safetensors").read_bytes())
    with pytest.raises(ValueError, match="q.json"):
        navbridge.Policy.load(tmp_path / "q.safetensors")


def test_bad_evaluations_raise(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown environment \"V\""):
        navbridge.evaluate("reactive", envs="I,V", episodes=1)
    with pytest.raises(ValueError, match="episodes"):
        navbridge.evaluate("reactive", episodes=0)
    with pytest.raises(ValueError, match="execution"):
        navbridge.evaluate("reactive", episodes=1, execution="sample")
    with pytest.raises(ValueError, match="execution"):
        navbridge.evaluate("bug", episodes=1, execution="sample")
    with pytest.raises(ValueError, match="realism"):
        navbridge.evaluate("reactive", episodes=1, realism="noisy")
    with pytest.raises(FileNotFoundError, match="nope"):
        navbridge.Policy.load(tmp_path / "nope.safetensors")
    with pytest.raises(FileNotFoundError, match="nope"):
        navbridge.evaluate(str(tmp_path / "nope.safetensors"), episodes=1)
    with pytest.raises(TypeError, match="controller"):
        navbridge.evaluate(42, episodes=1)
    with pytest.raises(ValueError, match="3 floats"):
        navbridge.evaluate(lambda obs: [0.0, 1.0], envs="I", episodes=1)

    def broken(obs):
        raise KeyError("inside the controller")

    with pytest.raises(KeyError, match="inside the controller"):
        navbridge.evaluate(broken, envs="I", episodes=2)
    with pytest.raises(ValueError, match="observation"):
        navbridge.Policy.bundled().act(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match=r"got \(38,\); this policy reads observation layout 3"):
        navbridge.Policy.bundled().act(np.zeros(38, np.float32))


def test_realism_is_the_cli_s() -> None:
    """evaluate(realism=...) is `eval --realism`: the report carries the
    resolved knobs, and ideal reports carry none."""
    ideal = navbridge.evaluate("reactive", envs="IV", episodes=4, realism="ideal")
    harsh = navbridge.evaluate("reactive", envs="IV", episodes=4, realism="harsh")
    assert "realism" not in ideal
    assert harsh["realism"]["preset"] == "harsh"
    assert harsh["realism"]["latency_ms"] == 300.0
    assert harsh["envs"][0]["mean_steps"] != ideal["envs"][0]["mean_steps"]

"""Checks of the SB3 scripts (not in CI: they need .venv-sb3):

    .venv-sb3/bin/python -m pytest scripts/sb3/test_sb3.py

Bad arguments exit 2 naming the argument; training seeds are even and
distinct; a short run of each trainer trains on even seeds only, saves
what evaluate.py needs, and is scored by our harness on odd seeds.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from envs import training_seed, training_vec_env  # noqa: E402


def run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(HERE / script), *args], capture_output=True, text=True, timeout=900
    )


@pytest.mark.parametrize(
    "args, word",
    [
        (["--algo", "td3", "--out", "x"], "--algo"),
        (["--algo", "sac", "--out", "x", "--steps", "0"], "--steps"),
        (["--algo", "sac", "--out", "x", "--seed", "-1"], "--seed"),
        (["--algo", "sac", "--out", "x", "--checkpoint-every", "0"], "--checkpoint-every"),
    ],
)
def test_train_rejects_bad_arguments(args, word):
    r = run("train.py", *args)
    assert r.returncode == 2, r.stderr
    assert word in r.stderr


def test_train_refuses_a_used_directory(tmp_path):
    (tmp_path / "run.json").write_text("{}")
    r = run("train.py", "--algo", "ppo", "--out", str(tmp_path))
    assert r.returncode == 2 and "already holds a run" in r.stderr


def test_evaluate_rejects_missing_run_and_model(tmp_path):
    r = run("evaluate.py", "--run", str(tmp_path / "nope"), "--json", str(tmp_path / "r.json"))
    assert r.returncode == 2 and "no run.json" in r.stderr
    r = run("evaluate.py", "--run", str(tmp_path), "--model", str(tmp_path / "m.zip"), "--json", "r.json")
    assert r.returncode == 2 and "m.zip" in r.stderr


def test_training_seeds_are_even_distinct_and_checked():
    seeds = {training_seed(s, slot, e) for s in (0, 1, 5) for slot in range(8) for e in range(50)}
    assert len(seeds) == 3 * 8 * 50 and all(s % 2 == 0 for s in seeds)
    with pytest.raises(ValueError, match="slot"):
        training_seed(0, 256, 0)


def test_vector_env_flies_the_four_worlds_on_training_seeds():
    venv = training_vec_env(4, 3, None)
    venv.reset()
    infos = venv.reset_infos
    assert [i["world"] for i in infos] == ["I", "II", "III", "IV"]
    assert all(i["episode_seed"] % 2 == 0 for i in infos)
    assert venv.observation_space.shape == (41,)
    with pytest.raises(ValueError, match="multiple of 4"):
        training_vec_env(6, 0, None)


@pytest.mark.parametrize("algo", ["sac", "ppo", "recurrent_ppo"])
def test_short_run_is_saved_and_scored(tmp_path, algo):
    out = tmp_path / algo
    r = run("train.py", "--algo", algo, "--out", str(out), "--steps", "600", "--checkpoint-every", "400")
    assert r.returncode == 0, r.stderr[-2000:]
    facts = json.loads((out / "run.json").read_text())
    assert facts["env_steps"] == 600 and facts["completed"]
    assert (out / "checkpoints" / "steps_400" / "model.zip").is_file()
    assert list((out / "monitor").glob("slot*.monitor.csv"))
    report_path = tmp_path / f"{algo}.json"
    r = run("evaluate.py", "--run", str(out), "--json", str(report_path), "--episodes", "2")
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads(report_path.read_text())
    assert [e["env"] for e in report["envs"]] == ["I", "II", "III", "IV"]
    assert all(e["episodes"] == 2 for e in report["envs"])
    assert report["seed"] == 0 and report["algo"] == "python"

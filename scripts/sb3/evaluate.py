"""Scores a trained outside model with our harness: `navbridge.evaluate` with
the model as a Python controller, on the evaluation seeds of
`navbridge eval --seed 0` (odd episode seeds, never trained on), and writes
the report `navbridge eval --json` writes, plus the run's training facts.

    .venv-sb3/bin/python scripts/sb3/evaluate.py --run runs/sb3/sac --json results/sb3/sac.json

The model acts deterministically (SB3's `predict(deterministic=True)`: the
mean action, squashed for SAC), as our policies fly their mean action.
Exit codes: 0 done, 2 bad arguments (missing run or model).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from algos import TRAINERS, Trainer  # noqa: E402
from envs import with_previous  # noqa: E402


class Sb3Controller:
    """An SB3 model as a navbridge controller: keeps the previous action
    (the 41-input observation of training) and, for RecurrentPPO, the LSTM
    state; both reset before every episode."""

    def __init__(self, model, trainer: Trainer, normalizer) -> None:
        self.model, self.trainer, self.normalizer = model, trainer, normalizer
        self.__name__ = f"sb3-{trainer.name}"
        self.reset()

    def reset(self) -> None:
        self.prev = np.zeros(3, np.float32)
        self.state = None
        self.start = np.ones((1,), dtype=bool)

    def act(self, obs: np.ndarray) -> list[float]:
        x = with_previous(obs, self.prev)[None, :]
        if self.normalizer is not None:
            x = self.normalizer.normalize_obs(x)
        if self.trainer.recurrent:
            a, self.state = self.model.predict(x, state=self.state, episode_start=self.start, deterministic=True)
            self.start = np.zeros((1,), dtype=bool)
        else:
            a, _ = self.model.predict(x, deterministic=True)
        self.prev = np.clip(np.asarray(a[0], np.float32), -1.0, 1.0)
        return [float(v) for v in self.prev]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, required=True, help="a train.py run directory")
    p.add_argument("--model", type=Path, help="model.zip to score (default: RUN/model.zip)")
    p.add_argument("--json", type=Path, required=True, help="where the report goes")
    p.add_argument("--envs", default="I,II,III,IV")
    p.add_argument("--episodes", type=int, default=500, help="per environment")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed (navbridge eval --seed)")
    a = p.parse_args(argv)
    a.model = a.model or a.run / "model.zip"
    if not (a.run / "run.json").is_file() and a.model == a.run / "model.zip":
        p.error(f"--run {a.run}: no run.json (not a finished or stopped train.py run); pass --model")
    if not a.model.is_file():
        p.error(f"--model {a.model}: no such file")
    if a.episodes < 1:
        p.error(f"--episodes {a.episodes}: must be positive")
    return a


def trainer_of(args: argparse.Namespace) -> Trainer:
    """The trainer named in run.json, else guessed from the directory name."""
    run_json = args.run / "run.json"
    name = json.loads(run_json.read_text())["algo"] if run_json.is_file() else args.run.name
    if name not in TRAINERS:
        raise SystemExit(f"error: {args.run}: unknown trainer {name!r} (one of {sorted(TRAINERS)})")
    return TRAINERS[name]


def training_summary(run: Path, last: int = 500) -> dict:
    """Training episodes from the Monitor CSVs: count, and success over the
    last `last` (by wall-clock end time, all slots together)."""
    rows = []
    for f in sorted((run / "monitor").glob("*.monitor.csv")):
        with f.open() as fh:
            next(fh)  # Monitor's JSON header line
            rows += list(csv.DictReader(fh))
    rows.sort(key=lambda r: float(r["t"]))
    tail = rows[-last:]
    rate = sum(r["outcome"] == "success" for r in tail) / max(len(tail), 1)
    return {"episodes": len(rows), f"success_last_{last}": round(rate, 4)}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    trainer = trainer_of(args)

    import torch

    import navbridge

    torch.set_num_threads(1)
    model = trainer.model_class().load(args.model, device="cpu")
    normalizer = None
    if trainer.normalize:
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        from envs import make_slot

        stats = args.model.parent / "vecnormalize.pkl"
        if not stats.is_file():
            raise SystemExit(f"error: {stats}: missing (the observation statistics {trainer.name} trained with)")
        normalizer = VecNormalize.load(str(stats), DummyVecEnv([make_slot(0, 0, None)]))
        normalizer.training = False
    controller = Sb3Controller(model, trainer, normalizer)
    t0 = time.monotonic()
    report = navbridge.evaluate(controller, envs=args.envs, episodes=args.episodes, seed=args.seed)
    wall = time.monotonic() - t0
    run_json = args.run / "run.json"
    report["sb3"] = {
        "model": str(args.model),
        "run": json.loads(run_json.read_text()) if run_json.is_file() else None,
        "training": training_summary(args.run),
        "eval_wall_time_s": round(wall, 1),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n")
    print(f"{args.json}: {wall:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

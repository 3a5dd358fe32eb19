"""Trains one outside trainer (SAC, PPO or RecurrentPPO) on ENV-I..IV with
our FRSVG(0)'s environment-step budget, and keeps what is needed to score it.

    .venv-sb3/bin/python scripts/sb3/train.py --algo sac --out runs/sb3/sac

DIR gets model.zip (+ vecnormalize.pkl for PPO / RecurrentPPO), checkpoints/
(every --checkpoint-every env steps), monitor/slotNN.monitor.csv (SB3's
Monitor: return, length, time, outcome and world of every training episode),
progress.csv (SB3's logger) and run.json (steps reached, wall and CPU time,
mean load, hyperparameters, versions). SIGINT / SIGTERM stop the run at the
next step and save it as it is (run.json: "completed": false), so a run cut
off by a deadline is still scored, with the steps it reached.
Exit codes: 0 done or stopped, 2 bad arguments.
"""

from __future__ import annotations

import os

# One thread per process (2 shared cores); before torch is imported.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import json
import signal
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from algos import BUDGET_STEPS, TRAINERS, Trainer  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", required=True, choices=sorted(TRAINERS))
    p.add_argument("--out", type=Path, required=True, help="run directory (must not hold a run)")
    p.add_argument("--steps", type=int, default=BUDGET_STEPS, help="environment steps (default: FRSVG(0)'s)")
    p.add_argument("--seed", type=int, default=0, help="run seed: torch, numpy and the training episode seeds")
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="env steps between checkpoints")
    a = p.parse_args(argv)
    if a.steps < 1:
        p.error(f"--steps {a.steps}: must be positive")
    if not 0 <= a.seed < 1 << 22:
        p.error(f"--seed {a.seed}: must be in 0..2^22")
    if a.checkpoint_every < 1:
        p.error(f"--checkpoint-every {a.checkpoint_every}: must be positive")
    if (a.out / "run.json").exists():
        p.error(f"--out {a.out}: already holds a run (run.json); pick another directory")
    return a


def make_callback(trainer: Trainer, args: argparse.Namespace, venv, stop: dict):
    """Stops at the budget or on a signal, checkpoints, samples the load."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Harness(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.loads: list[float] = []
            self.next_checkpoint = args.checkpoint_every

        def _on_step(self) -> bool:
            n = self.num_timesteps
            if n % 1000 < trainer.n_envs:
                self.loads.append(os.getloadavg()[0])
            if n >= self.next_checkpoint:
                save(self.model, venv, args.out / "checkpoints" / f"steps_{n}", trainer)
                self.next_checkpoint += args.checkpoint_every
            return n < args.steps and not stop["signal"]

    return Harness()


def save(model, venv, where: Path, trainer: Trainer) -> None:
    where.mkdir(parents=True, exist_ok=True)
    model.save(where / "model.zip")
    if trainer.normalize:
        venv.save(str(where / "vecnormalize.pkl"))


def versions() -> dict[str, str]:
    import importlib.metadata as md

    return {p: md.version(p) for p in ("torch", "stable-baselines3", "sb3-contrib", "gymnasium", "navbridge")}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    trainer = TRAINERS[args.algo]

    import torch
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from envs import training_vec_env

    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "monitor").mkdir(exist_ok=True)
    venv = training_vec_env(trainer.n_envs, args.seed, str(args.out / "monitor"))
    if trainer.normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=trainer.kwargs["gamma"])
    model = trainer.model_class()(env=venv, seed=args.seed, device="cpu", verbose=1, **trainer.kwargs)
    model.set_logger(configure(str(args.out), ["stdout", "csv"]))

    stop = {"signal": False}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.update(signal=True))
    callback = make_callback(trainer, args, venv, stop)
    started = datetime.now(timezone.utc)
    t0, c0 = time.monotonic(), time.process_time()
    # The callback stops at exactly --steps; total_timesteps only has to exceed it.
    model.learn(total_timesteps=args.steps + 10 * 4096, callback=callback, log_interval=10)
    wall, cpu = time.monotonic() - t0, time.process_time() - c0
    save(model, venv, args.out, trainer)
    venv.close()

    run = {
        "algo": trainer.name,
        "budget_steps": args.steps,
        "env_steps": int(model.num_timesteps),
        "completed": model.num_timesteps >= args.steps,
        "stopped_by_signal": stop["signal"],
        "seed": args.seed,
        "n_envs": trainer.n_envs,
        "normalize": trainer.normalize,
        "hyperparameters": {k: repr(v) if not isinstance(v, (int, float, str)) else v for k, v in trainer.kwargs.items()},
        "started_utc": started.isoformat(timespec="seconds"),
        "wall_time_s": round(wall, 1),
        "cpu_time_s": round(cpu, 1),
        "mean_load_1min": round(sum(callback.loads) / max(len(callback.loads), 1), 2),
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "versions": versions(),
    }
    (args.out / "run.json").write_text(json.dumps(run, indent=2) + "\n")
    print(json.dumps(run, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

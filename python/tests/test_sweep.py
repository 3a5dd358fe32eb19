"""`python -m navbridge.sweep` on a local Ray cluster: killed and resumed
without redoing finished batches, and each point exactly `navbridge eval`."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ARGS = ["--controller", "reactive", "--envs", "I,IV", "--episodes", "8", "--seed", "3",
        "--density", "1,2", "--batch", "2"]


def sweep(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "navbridge.sweep", "--out", str(out), *ARGS, *extra]


def test_killed_sweep_resumes_and_matches_eval(tmp_path, cli_eval) -> None:
    out = tmp_path / "sweep"
    batches = out / "batches"
    total = 2 * (2 * 8) // 2
    first = subprocess.Popen(sweep(out, "--num-cpus", "1"), start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and first.poll() is None:
            if batches.is_dir() and any(batches.glob("point*.json")):
                break
            time.sleep(0.02)
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait()
    kept = {p.name: p.stat().st_mtime_ns for p in batches.glob("point*.json")}
    assert 1 <= len(kept) < total, f"the kill must land mid-sweep ({len(kept)} of {total} done)"
    second = subprocess.run(sweep(out, "--num-cpus", "2"), capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr
    assert f"{len(kept)} of {total} batches already done" in second.stdout
    for name, mtime in kept.items():
        assert (batches / name).stat().st_mtime_ns == mtime, f"{name} was redone"
    assert len(list(batches.glob("point*.json"))) == total
    doc = json.loads((out / "sweep.json").read_text())
    assert [(p["density"], p["scale"]) for p in doc["points"]] == [(1.0, 1.0), (2.0, 1.0)]
    for p in doc["points"]:
        cli = cli_eval("--controller", "reactive", "--envs", "I,IV", "--episodes", "8",
                       "--seed", "3", "--density", str(p["density"]))
        assert p["report"] == cli
    assert (out / "fig10-density.png").stat().st_size > 1000
    assert not (out / "fig11-scale.png").exists()


def test_sweep_refuses_another_sweeps_directory(tmp_path) -> None:
    out = tmp_path / "s"
    out.mkdir()
    (out / "sweep-plan.json").write_text("{}")
    r = subprocess.run(sweep(out), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "other arguments" in r.stderr
    r = subprocess.run(sweep(tmp_path / "t", "--density", "1,x"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--density" in r.stderr

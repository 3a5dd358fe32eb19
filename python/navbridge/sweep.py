"""``python -m navbridge.sweep``: an evaluation, or a density x scale sweep
of one, as Ray tasks. Each task evaluates one batch of episodes in the Rust
core (``navbridge eval``'s episodes: the same seeds, the same records); the
driver writes each finished batch to ``OUT/batches/`` at once, so a killed
sweep run again with the same arguments skips what is done; the reports are
summarised by the core from the batches, so each point of the sweep is
exactly what ``navbridge eval --density D --scale S`` reports. Writes
``OUT/sweep.json`` and, where the sweep varies a knob, the paper's Fig. 10
(rates vs density) and Fig. 11 (rates vs scale) as PNGs.

docs/scale.md says how to run it on a multi-node Ray cluster.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from . import _navbridge
from .evaluate import controller_spec, setup

PLAN = "sweep-plan.json"


class SweepError(Exception):
    """Bad arguments or an output directory that holds another sweep."""


def parse_knobs(text: str, what: str) -> list[float]:
    """``1,2,4`` -> [1.0, 2.0, 4.0] (the core checks the range)."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as e:
        raise SweepError(f"invalid --{what}: {text!r}: {e}") from None
    if not values or len(set(values)) != len(values):
        raise SweepError(f"invalid --{what}: {text!r}: expected distinct comma-separated numbers")
    return values


def build_plan(a: argparse.Namespace) -> dict[str, Any]:
    """Everything that decides the sweep's numbers (not how it is run)."""
    if a.batch < 1:
        raise SweepError(f"invalid --batch: {a.batch} is not a positive integer")
    if a.task_threads < 1:
        raise SweepError(f"invalid --task-threads: {a.task_threads} is not a positive integer")
    spec = controller_spec(a.controller)
    if spec is None:
        raise SweepError(f"invalid --controller: {a.controller!r}")
    base = setup(
        envs=a.envs,
        episodes=a.episodes,
        seed=a.seed,
        realism=a.realism,
        scenario=a.scenario or None,
        config=a.config,
        execution=a.execution,
        threads=a.task_threads,
    )
    points = []
    for d in parse_knobs(a.density, "density"):
        for s in parse_knobs(a.scale, "scale"):
            point = dict(base, density=d, scale=s)
            # Checks every value in the core before any task starts.
            jobs = _navbridge.eval_jobs(json.dumps(point))
            batches = [jobs[i : i + a.batch] for i in range(0, len(jobs), a.batch)]
            points.append({"density": d, "scale": s, "setup": point, "batches": batches})
    # As it reads back from the plan file (tuples become lists).
    return json.loads(json.dumps({"controller": spec, "batch": a.batch, "points": points}))


def evaluate_batch(controller: str, setup_json: str, jobs: list[list[int]]) -> str:
    """One Ray task: a batch of episodes evaluated by the Rust core, their
    records as JSON."""
    return _navbridge.evaluate_batch(controller, setup_json, [(r, i) for r, i in jobs])


def batch_path(out: Path, p: int, b: int) -> Path:
    return out / "batches" / f"point{p:03d}-batch{b:05d}.json"


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def open_out(out: Path, plan: dict[str, Any]) -> None:
    """Creates OUT, or checks that it holds this very sweep (resuming)."""
    (out / "batches").mkdir(parents=True, exist_ok=True)
    plan_file = out / PLAN
    if plan_file.exists():
        old = json.loads(plan_file.read_text())
        if old != plan:
            raise SweepError(
                f"{out} holds a sweep with other arguments ({plan_file}); "
                "use another --out or the same arguments to resume it"
            )
    else:
        write_atomic(plan_file, json.dumps(plan, indent=1))


def run_batches(out: Path, plan: dict[str, Any], ray_args: dict[str, Any]) -> dict[str, Any]:
    """Runs the batches not on disk yet as Ray tasks; returns throughput."""
    todo = [
        (p, b)
        for p, point in enumerate(plan["points"])
        for b in range(len(point["batches"]))
        if not batch_path(out, p, b).exists()
    ]
    total = sum(len(pt["batches"]) for pt in plan["points"])
    print(f"sweep: {total - len(todo)} of {total} batches already done, {len(todo)} to run", flush=True)
    if not todo:
        return {"episodes": 0, "wall_s": 0.0, "workers": 0}
    import ray

    ray.init(**ray_args)
    threads = plan["points"][0]["setup"]["threads"] or 1
    task = ray.remote(num_cpus=threads)(evaluate_batch)
    spec = json.dumps(plan["controller"])
    t0 = time.perf_counter()
    pending = {}
    for p, b in todo:
        point = plan["points"][p]
        ref = task.remote(spec, json.dumps(point["setup"]), point["batches"][b])
        pending[ref] = (p, b)
    episodes = 0
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            p, b = pending.pop(ref)
            records = json.loads(ray.get(ref))
            episodes += len(records)
            write_atomic(batch_path(out, p, b), json.dumps({"jobs": plan["points"][p]["batches"][b], "records": records}))
    wall = time.perf_counter() - t0
    workers = int(ray.cluster_resources().get("CPU", 0)) // threads
    ray.shutdown()
    return {"episodes": episodes, "wall_s": wall, "workers": workers, "episodes_per_s": episodes / wall}


def gather(out: Path, plan: dict[str, Any]) -> list[dict[str, Any]]:
    """The report of each point, summarised by the core from its batches."""
    spec = json.dumps(plan["controller"])
    results = []
    for p, point in enumerate(plan["points"]):
        records: list[Any] = []
        for b in range(len(point["batches"])):
            records.extend(json.loads(batch_path(out, p, b).read_text())["records"])
        report = json.loads(_navbridge.summarize(spec, json.dumps(point["setup"]), json.dumps(records)))
        results.append({"density": point["density"], "scale": point["scale"], "report": report})
    return results


def draw(out: Path, results: list[dict[str, Any]]) -> list[Path]:
    """Fig. 10 (rates vs density, one set of lines per scale) and Fig. 11
    (rates vs scale, per density), where the sweep varies that knob."""
    pictures = []
    for knob, other, fig, label in (
        ("density", "scale", "fig10-density.png", "obstacle density multiplier"),
        ("scale", "density", "fig11-scale.png", "area multiplier"),
    ):
        values = sorted({r[knob] for r in results})
        if len(values) < 2:
            continue
        series = []
        for o in sorted({r[other] for r in results}):
            rows = sorted((r for r in results if r[other] == o), key=lambda r: r[knob])
            for rate in ("success_rate", "collision_rate", "trapped_rate"):
                pts = [(r[knob], r["report"]["average"][rate]) for r in rows]
                series.append((f"{rate.split('_')[0]} ({other} {o:g})", pts))
        path = out / fig
        algo = results[0]["report"]["algo"]
        _navbridge.render_rate_chart(str(path), f"{algo}: rates vs {knob}", label, series)
        pictures.append(path)
    return pictures


def arguments(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m navbridge.sweep", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="output directory (resumed if it holds this sweep)")
    ap.add_argument("--controller", default="bundled", help="bundled (default), reactive, bug, or a policy file")
    ap.add_argument("--envs", default="I,II,III,IV", help="environments, comma separated")
    ap.add_argument("--scenario", action="append", default=[], help="scenario file instead of --envs (repeatable)")
    ap.add_argument("--episodes", type=int, default=100, help="episodes per environment and point")
    ap.add_argument("--seed", type=int, default=0, help="evaluation seed")
    ap.add_argument("--density", default="1", help="density multipliers, comma separated (Fig. 10)")
    ap.add_argument("--scale", default="1", help="area multipliers, comma separated (Fig. 11)")
    ap.add_argument("--realism", default=None, help="realism preset: ideal, px4-like or harsh")
    ap.add_argument("--config", default=None, help="environment constants (TOML), as --env-config")
    ap.add_argument("--execution", default="mean", help="mean or sample (a policy's)")
    ap.add_argument("--batch", type=int, default=25, help="episodes per Ray task")
    ap.add_argument("--task-threads", type=int, default=1, help="CPUs (rayon threads) per task")
    ap.add_argument("--address", default=None, help="Ray cluster address (e.g. auto); default: a local cluster")
    ap.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local cluster (default: all)")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    a = arguments(argv)
    try:
        plan = build_plan(a)
        open_out(a.out, plan)
    except (SweepError, ValueError, TypeError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ray_args: dict[str, Any] = {"include_dashboard": False, "logging_level": "warning"}
    if a.address:
        ray_args["address"] = a.address
    else:
        ray_args["num_cpus"] = a.num_cpus
    speed = run_batches(a.out, plan, ray_args)
    results = gather(a.out, plan)
    doc = {"controller": plan["controller"], "points": results, "throughput": speed}
    write_atomic(a.out / "sweep.json", json.dumps(doc, indent=1))
    for r in results:
        avg = r["report"]["average"]
        print(
            f"density {r['density']:g} scale {r['scale']:g}: success {100 * avg['success_rate']:.2f} % "
            f"collision {100 * avg['collision_rate']:.2f} % trapped {100 * avg['trapped_rate']:.2f} % "
            f"({avg['episodes']} episodes)"
        )
    for p in draw(a.out, results):
        print(f"wrote {p}")
    if speed["episodes"]:
        print(f"throughput: {speed['episodes']} episodes in {speed['wall_s']:.2f} s on {speed['workers']} workers")
    print(f"wrote {a.out / 'sweep.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The harness against the wire: fly the episodes of one `navbridge eval`
run again through `navbridge sitl` + `navbridge fly` (two processes, MAVLink
over loopback UDP) and compare the outcomes episode by episode.

    python3 scripts/wire_vs_harness.py --episodes 50 --env IV --json results/wire/env-iv.json

1. `eval --envs ENV --episodes N --seed S --records R` flies the episodes in
   the harness (1 s steps of eq. 7) and lists each one's episode seed.
2. For each episode: `sitl --episode-seed SEED` draws exactly that world,
   start, goal and heading (an episode whose take-off column is blocked
   cannot be flown from the ground: it is listed, not flown), and `fly`
   flies it with the same controller at `--time-scale` = the SITL's
   `--speed`, with the harness's time limit (`--max-time`, the env's
   300 s) and, by default, without its own no-progress rule (set to the
   time limit, so "trapped" means the same on both sides; `--fly-defaults`
   keeps fly's 60 s rule).
3. Scores each wire flight by the SITL's truth: a `fly` success the SITL
   did not see (its estimate within the goal radius, the vehicle not) is
   `short` (`truth_scored`; fly's word stays in `wire_fly_outcome`).
4. Prints the agreement table (outcomes, path lengths, success rates with
   Wilson 95 % intervals, the success gap with its paired 95 % interval,
   Newcombe's method 10) and writes everything as JSON.

`wire_vs_harness.py --gap-of REPORT.json ...` prints the gap and its paired
interval of reports already written (those from before the interval),
truth-scored where the report recorded the SITL's word.
`wire_vs_harness.py --pooled-gap-of A.json B.json ...` pools the missions of
reports of one setup flown on different evaluation seeds (disjoint
missions) into one gap and interval; reports of different setups, or of one
seed twice, are refused (exit 2).

Standard library only. The realism preset (`--realism`) is passed to both
sides when the binary has the flag; without it only `ideal` can be run.
`--link "--latency-ms 50 --loss 0.02"` adds the SITL's link faults (vehicle
time, each direction) on the wire side only: the harness has no link, so
those are what the wire adds on top of the same vehicle and sensors.
"""

from __future__ import annotations

import argparse
import shlex
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from results_ci import paired_gap95, wilson95

ROOT = Path(__file__).resolve().parent.parent
OUTCOMES = ("success", "collision", "trapped")


def has_flag(binary: str, sub: str, flag: str) -> bool:
    """Whether `navbridge SUB --help` lists FLAG."""
    out = subprocess.run([binary, sub, "--help"], capture_output=True, text=True, check=True)
    return flag in out.stdout


def world(a, env_flag: str) -> list[str]:
    """The world flags of both sides: a scenario file, else a built-in."""
    return ["--scenario", str(a.scenario)] if a.scenario else [env_flag, a.env]


def wrong_map(a) -> list[str]:
    """The map's error flags, which eval and sitl take alike."""
    return ["--prior-offset", str(a.prior_offset), "--prior-missing", str(a.prior_missing)]


def run_eval(a, tmp: Path, realism: list[str]) -> list[dict]:
    """The harness's records for the run."""
    records = tmp / "records.json"
    cmd = [a.bin, "eval", *world(a, "--envs"), "--episodes", str(a.episodes),
           "--seed", str(a.eval_seed), "--json", str(tmp / "eval.json"),
           "--records", str(records), *a.controller, *realism,
           *(["--known-buildings", *wrong_map(a)] if a.known_buildings else [])]
    print("harness:", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads(records.read_text())


class Lines:
    """A process's stdout, read by a thread, lines kept."""

    def __init__(self, proc: subprocess.Popen):
        self.lines: list[str] = []
        self.cond = threading.Condition()
        self.thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self.thread.start()

    def _read(self, proc):
        for line in proc.stdout:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()
        with self.cond:
            self.lines.append(None)
            self.cond.notify_all()

    def wait_for(self, pattern: str, timeout: float):
        """The first match of PATTERN, or None when the stream ended or timed out."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        with self.cond:
            while True:
                for line in self.lines[seen:]:
                    if line is None:
                        return None
                    m = rx.search(line)
                    if m:
                        return m
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)

    def text(self) -> str:
        with self.cond:
            return "\n".join(x for x in self.lines if x is not None)


def fly_episode(a, rec: dict, tmp: Path, realism: list[str]) -> dict:
    """Flies one eval episode over the wire; returns what both sides said."""
    seed = rec["seed"]
    out = {"index": rec["index"], "seed": seed, "harness": rec["outcome"],
           "harness_path_m": rec["path_length_m"], "harness_steps": rec["steps"]}
    # With --known-buildings the SITL writes its mission's buildings and
    # fly reads them, as eval shows them to the controller.
    ext = "geojson" if a.geojson else "json"
    prior = ["--prior-map", str(tmp / f"prior-{rec['index']}.{ext}")] if a.known_buildings else []
    sitl_cmd = [a.bin, "sitl", *world(a, "--env"), "--episode-seed", str(seed),
                "--speed", str(a.speed), "--mavlink", "udpin:127.0.0.1:0", *realism,
                *shlex.split(a.link), *prior, *(wrong_map(a) if a.known_buildings else [])]
    sitl = subprocess.Popen(sitl_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = Lines(sitl)
    try:
        # Everything sitl prints for fly: the goal, the take-off altitude and,
        # in a world with an operating band, its top as fly's geofence
        # (which layout 3's headroom is measured to). Runs before 2026-12-23
        # passed the first two only (fly's geofence then stayed at 120 m).
        goal = lines.wait_for(r"fly with: (--goal \S+ --takeoff-alt \S+(?: --fence-max-alt \S+)?)", 60)
        port = lines.wait_for(r"SITL \(system 1, component 1\) on [\d.]+:(\d+)", 60)
        if goal is None or port is None:
            sitl.wait(timeout=30)
            err = sitl.stderr.read().strip()
            out.update(wire="not_flown", why=err.splitlines()[-1] if err else "no mission")
            return out
        report = tmp / f"fly-{rec['index']}.json"
        limit = a.max_time
        fly_cmd = [a.bin, "fly", "--connect", f"udpout:127.0.0.1:{port.group(1)}",
                   *goal.group(1).split(), "--time-scale", str(a.speed),
                   "--max-time", str(limit), "--json", str(report),
                   "--stale-ranges-ms", str(a.stale_ranges_ms),
                   "--heartbeat-timeout", str(a.heartbeat_timeout), *a.controller, *prior]
        if not a.fly_defaults:
            fly_cmd += ["--no-progress-after", str(limit + 1)]
        started = time.monotonic()
        fly = subprocess.run(fly_cmd, capture_output=True, text=True, timeout=a.guard_s)
        wall = time.monotonic() - started
        if not report.exists():
            out.update(wire="fly_failed", why=(fly.stderr or fly.stdout).strip()[-300:])
            return out
        r = json.loads(report.read_text())
        # fly's geofence (the band's top, which sitl passes, or its 0.3 m
        # floor) ends a flight where the harness records a fence or ground
        # collision: the same failure, so it is scored as one (fly's own
        # word stays in wire_fly_outcome).
        wire = "collision" if r["outcome"] == "geofence" else r["outcome"]
        out["steps"]=r.get("controller_steps"); out.update(wire=wire, wire_fly_outcome=r["outcome"], wire_path_m=r["path_length_m"],
                   wire_duration_s=r["duration_s"], wire_message=r["message"],
                   braked=sum("braking" in e for e in r["events"]), fly_exit=fly.returncode,
                   fly_wall_s=round(wall, 1))
    finally:
        if sitl.poll() is None:
            sitl.send_signal(signal.SIGINT)
            try:
                sitl.wait(timeout=30)
            except subprocess.TimeoutExpired:
                sitl.kill()
        lines.thread.join(timeout=5)
    m = re.search(r"stopped after ([\d.]+) s simulated: ([\d.]+) m flown, goal (reached|not reached), (.*)$",
                  lines.text(), re.M)
    if m:
        out.update(sitl_sim_s=float(m.group(1)), sitl_path_m=float(m.group(2)),
                   sitl_goal=m.group(3) == "reached",
                   sitl_collision=m.group(4) != "no collision")
    return truth_scored(out)


def truth_scored(e: dict) -> dict:
    """The episode with the wire's outcome as the SITL's truth has it. fly
    judges its arrival on the position estimate, the harness on the true
    position. Under realism's position noise and drift, fly can hold "1.9 m
    from the goal" while the vehicle is outside the goal radius, so a
    success the SITL's truth did not see is "short". fly's own word stays
    in wire_fly_outcome. Reports from before sitl_goal was recorded are
    left as they are."""
    if e.get("wire") == "success" and e.get("sitl_goal") is False:
        return {**e, "wire": "short"}
    return e


def explain(e: dict) -> str:
    """The class of a disagreement, from what each side said."""
    h, w = e["harness"], e.get("wire")
    if w in ("not_flown", "fly_failed"):
        return w
    if e.get("braked"):
        return "the bridge braked (stale inputs)"
    return f"{h} in the harness, {w} over the wire"


def flown_of(eps: list[dict]) -> list[dict]:
    """The episodes that flew to an end over the wire (not the ones that
    could not take off or whose fly failed)."""
    return [e for e in eps if e.get("wire") in OUTCOMES or e.get("wire") in ("no_progress", "released", "link_lost", "geofence", "short")]


def gap_line(report: dict) -> str:
    """A committed report's success gap with its paired interval."""
    flown = flown_of([truth_scored(e) for e in report["episodes_detail"]])
    both, wire, harness, neither = paired_successes(flown)
    lo, hi = paired_gap95(both, wire, harness, neither)
    return (f"{100 * (wire - harness) / len(flown):+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}] over {len(flown)} "
            f"missions (success over the wire alone {wire}, in the harness alone {harness})")


POOLED_SETUP = ("env", "scenario", "realism", "link", "controller", "max_time_s", "fly_defaults",
                "known_buildings", "prior_offset", "prior_missing", "geojson")


def pooled(reports: list[dict]) -> dict:
    """One report of the missions of several: the same setup (what flies,
    where, under what), different evaluation seeds, so no mission twice."""
    if len(reports) < 2:
        raise ValueError("--pooled-gap-of needs two reports or more")
    first = reports[0]["setup"]
    for i, r in enumerate(reports[1:], start=2):
        for k in POOLED_SETUP:
            if r["setup"].get(k) != first.get(k):
                raise ValueError(f"report {i}: setup.{k} is {r['setup'].get(k)!r}, report 1's {first.get(k)!r}")
    seeds = [r["setup"]["eval_seed"] for r in reports]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"eval seeds {seeds}: a seed twice flies the same missions twice")
    return {"setup": first, "episodes_detail": [e for r in reports for e in r["episodes_detail"]]}


def map_setup(a) -> dict:
    """The map of the buildings both sides were shown, when they were
    (absent otherwise, as in reports from before the flag)."""
    if not a.known_buildings:
        return {}
    return {"known_buildings": True, "prior_offset": a.prior_offset, "prior_missing": a.prior_missing,
            "geojson": a.geojson}


def summarise(a, eps: list[dict]) -> dict:
    flown = flown_of(eps)
    n = len(flown)
    rows = {}
    for side in ("harness", "wire"):
        k = sum(e[side] == "success" for e in flown)
        lo, hi = wilson95(k, n)
        rows[side] = {"episodes": n, "success": k, "success_rate": k / n if n else 0.0,
                      "wilson95": [lo, hi],
                      "outcomes": {o: sum(e[side] == o for e in flown) for o in sorted({e[side] for e in flown})}}
    agree = [e for e in flown if e["harness"] == e["wire"]]
    both = [e for e in agree if e["harness"] == "success"]
    # The SITL's path is the truth's; fly's is summed over the position
    # estimate, which under realism noise jitters (tens of percent longer).
    ratio = [e.get("sitl_path_m", e["wire_path_m"]) / e["harness_path_m"]
             for e in both if e["harness_path_m"] > 0]
    classes: dict[str, list[int]] = {}
    for e in eps:
        if e.get("wire") != e["harness"]:
            classes.setdefault(explain(e), []).append(e["index"])
    return {
        "setup": {"env": a.env, "scenario": str(a.scenario) if a.scenario else None, "episodes": a.episodes, "eval_seed": a.eval_seed, "speed": a.speed,
                  "max_time_s": a.max_time, "fly_defaults": a.fly_defaults, "realism": a.realism, "link": a.link,
                  "controller": a.controller or ["bundled frsvg0"], **map_setup(a)},
        "flown": n, "not_flown": len(eps) - n,
        "harness": rows["harness"], "wire": rows["wire"],
        "agreement": {"episodes": len(agree), "rate": len(agree) / n if n else 0.0},
        "success_gap_points": 100 * (rows["wire"]["success_rate"] - rows["harness"]["success_rate"]),
        "success_gap95_points": [100 * x for x in paired_gap95(*paired_successes(flown))],
        "path_ratio_wire_over_harness": {
            "episodes": len(ratio),
            "mean": sum(ratio) / len(ratio) if ratio else None,
            "min": min(ratio) if ratio else None, "max": max(ratio) if ratio else None},
        "disagreements": classes,
        "episodes_detail": eps,
    }


def paired_successes(flown: list[dict]) -> tuple[int, int, int, int]:
    """Missions that succeeded on both sides, over the wire alone, in the
    harness alone, on neither."""
    pairs = [(e["wire"] == "success", e["harness"] == "success") for e in flown]
    return tuple(sum(p == q for p in pairs) for q in ((True, True), (True, False), (False, True), (False, False)))


def table(s: dict) -> str:
    h, w = s["harness"], s["wire"]
    pct = lambda x: f"{100 * x:5.1f} %"
    lines = [
        f"{'side':<8} {'episodes':>8} {'success':>9} {'Wilson 95 %':>17}  outcomes",
        f"{'harness':<8} {h['episodes']:>8} {pct(h['success_rate']):>9} [{pct(h['wilson95'][0])}, {pct(h['wilson95'][1])}]  {h['outcomes']}",
        f"{'wire':<8} {w['episodes']:>8} {pct(w['success_rate']):>9} [{pct(w['wilson95'][0])}, {pct(w['wilson95'][1])}]  {w['outcomes']}",
        f"agreement: {s['agreement']['episodes']}/{s['flown']} episodes ({pct(s['agreement']['rate'])}); "
        f"success gap {s['success_gap_points']:+.1f} points "
        f"[{s['success_gap95_points'][0]:+.1f}, {s['success_gap95_points'][1]:+.1f}] (paired 95 %); not flown: {s['not_flown']}",
    ]
    p = s["path_ratio_wire_over_harness"]
    if p["episodes"]:
        lines.append(f"path length wire (the SITL's, true)/harness over {p['episodes']} common successes: mean {p['mean']:.3f} "
                     f"(min {p['min']:.3f}, max {p['max']:.3f})")
    for why, idx in s["disagreements"].items():
        lines.append(f"  {why}: episodes {idx}")
    return "\n".join(lines)


def main() -> int:
    if sys.argv[1:2] == ["--gap-of"]:
        for path in sys.argv[2:]:
            print(f"{path}: {gap_line(json.loads(Path(path).read_text()))}")
        return 0
    if sys.argv[1:2] == ["--pooled-gap-of"]:
        try:
            report = pooled([json.loads(Path(p).read_text()) for p in sys.argv[2:]])
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"pooled {len(sys.argv) - 2} reports: {gap_line(report)}")
        return 0
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bin", default=os.environ.get("NAVBRIDGE_BIN", str(ROOT / "target/release/navbridge")))
    p.add_argument("--env", default="IV")
    p.add_argument("--scenario", type=Path, help="a scenario file instead of --env (e.g. sitl/sparse/env-iv.toml)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--eval-seed", type=int, default=0)
    p.add_argument("--speed", type=float, default=5.0, help="SITL --speed = fly --time-scale")
    p.add_argument("--max-time", type=float, default=300.0, help="the harness's time limit, vehicle s")
    p.add_argument("--realism", default="ideal")
    p.add_argument("--link", default="", help="SITL link fault flags for the wire side, e.g. \"--latency-ms 50 --loss 0.02\"")
    p.add_argument("--fly-defaults", action="store_true", help="keep fly's 60 s no-progress rule")
    p.add_argument("--stale-ranges-ms", type=int, default=2000,
                   help="fly's brake margin (vehicle time; the default, 500, trips on a loaded machine)")
    p.add_argument("--heartbeat-timeout", type=float, default=8.0)
    p.add_argument("--jobs", type=int, default=1, help="missions flown at once")
    p.add_argument("--only", default="",
                   help="fly only these episode indices of the --episodes run (e.g. \"9,14,16\"), "
                        "to look at a disagreement again")
    p.add_argument("--known-buildings", action="store_true",
                   help="eval --known-buildings against sitl/fly --prior-map (docs/prior-map.md)")
    p.add_argument("--prior-offset", type=float, default=0.0,
                   help="with --known-buildings: the map this many metres off, in eval and sitl alike")
    p.add_argument("--prior-missing", type=float, default=0.0,
                   help="with --known-buildings: each building missing with this chance")
    p.add_argument("--geojson", action="store_true",
                   help="with --known-buildings: the map as GeoJSON in longitude and latitude, "
                        "placed by fly about HOME_POSITION")
    p.add_argument("--guard-s", type=float, default=600.0, help="wall-clock hang guard per mission")
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("controller", nargs="*", help="controller flags for both sides, after --")
    a = p.parse_args()
    if a.episodes < 1 or a.jobs < 1 or not 0.1 <= a.speed <= 50:
        p.error("--episodes and --jobs must be positive, --speed within [0.1, 50]")
    try:
        only = {int(i) for i in a.only.split(",") if i.strip()}
    except ValueError:
        p.error(f"--only: {a.only!r} is not a comma-separated list of episode indices")
    if any(not 0 <= i < a.episodes for i in only):
        p.error(f"--only: indices must lie in [0, {a.episodes})")
    realism: list[str] = []
    if has_flag(a.bin, "sitl", "--realism") and has_flag(a.bin, "eval", "--realism"):
        realism = ["--realism", a.realism]
    elif a.realism != "ideal":
        p.error(f"{a.bin} has no --realism: only the ideal vehicle can be flown")
    with tempfile.TemporaryDirectory(prefix="wire-") as d:
        tmp = Path(d)
        records = run_eval(a, tmp, realism)
        if only:
            records = [r for r in records if r["index"] in only]
        done = 0

        partial: list[dict] = []
        lock = threading.Lock()

        def one(rec):
            nonlocal done
            e = fly_episode(a, rec, tmp, realism)
            with lock:
                done += 1
                partial.append(e)
                # What is done so far, in case the run is cut short.
                a.json.parent.mkdir(parents=True, exist_ok=True)
                a.json.write_text(json.dumps({"partial": True, **summarise(a, partial)}, indent=2) + "\n")
            print(f"[{done}/{len(records)}] episode {e['index']} seed {e['seed']}: harness {e['harness']}, "
                  f"wire {e.get('wire')} {e.get('wire_message', e.get('why', ''))}", flush=True)
            return e

        with ThreadPoolExecutor(max_workers=a.jobs) as pool:
            eps = list(pool.map(one, records))
    s = summarise(a, eps)
    s["command"] = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])
    print(table(s))
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(s, indent=2) + "\n")
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

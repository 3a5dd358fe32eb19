#!/usr/bin/env bash
# Success against action latency (docs/results.md, "Realism"): the bundled
# FRSVG(0) on ENV-IV under px4-like realism with only the latency changed.
# The committed results are on the sparse ENV-IV (sitl/sparse/env-iv.toml,
# the built-in of their time); SCENARIO=FILE picks another world, e.g.
# SCENARIO=sitl/env-iv.toml for the recalibrated one (write to another OUT).
# One `eval --env-config` per point; writes results/latency/latency-<ms>.json,
# their table (results/latency/table.md) with Wilson 95 % intervals, and
# results/latency/latency.png with the crate's plot module (plot::RateChart,
# reached through the Python package: drawn when `import navbridge` works in
# .venv, or in $PYTHON).
#
#   bash scripts/latency_curve.sh [EPISODES] [LATENCIES_MS...]
#   (defaults: 100 episodes; 0 50 100 200 300 500)
# PROFILE=dev uses the dev build instead of --release (the numbers are the
# same: no fast-math, the same seeds; only the speed differs);
# NAVBRIDGE_BIN=PATH uses a binary built already.
set -euo pipefail
cd "$(dirname "$0")/.."
episodes=${1:-100}
shift || true
latencies=("$@")
[[ ${#latencies[@]} -gt 0 ]] || latencies=(0 50 100 200 300 500)
out=${OUT:-results/latency}
scenario=${SCENARIO:-sitl/sparse/env-iv.toml}
mkdir -p "$out"
if [[ -n ${NAVBRIDGE_BIN:-} ]]; then
  bin=$NAVBRIDGE_BIN # a binary built already
elif [[ ${PROFILE:-release} == dev ]]; then
  cargo build --quiet --bin navbridge
  bin=target/debug/navbridge
else
  cargo build --release --quiet --bin navbridge
  bin=target/release/navbridge
fi
for ms in "${latencies[@]}"; do
  cfg="$out/latency-$ms.toml"
  printf '[realism]\npreset = "px4-like"\nlatency_ms = %s\n' "$ms" >"$cfg"
  "$bin" eval --scenario "$scenario" --episodes "$episodes" --env-config "$cfg" \
    --json "$out/latency-$ms.json" >/dev/null
done
python3 - "$out" "${latencies[@]}" <<'PY' | tee "$out/table.md"
import json, math, sys
out, lat = sys.argv[1], sys.argv[2:]
def wilson(p, n, z=1.96):
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100 * (c - h), 100 * (c + h)
print("| latency (ms) | episodes | success % [Wilson 95 %] | collision % [Wilson 95 %] | trapped % |")
print("|---|---|---|---|---|")
for ms in lat:
    r = json.load(open(f"{out}/latency-{ms}.json"))["envs"][0]
    n = r["episodes"]
    s, c = r["success_rate"], r["collision_rate"]
    sl, sh = wilson(s, n)
    cl, ch = wilson(c, n)
    print(f"| {ms} | {n} | {100*s:.1f} [{sl:.1f}, {sh:.1f}] | {100*c:.1f} [{cl:.1f}, {ch:.1f}] | {100*r['trapped_rate']:.1f} |")
PY
py=${PYTHON:-.venv/bin/python}
if [[ -x $py ]] && "$py" -c "import navbridge._navbridge" 2>/dev/null; then
  "$py" - "$out" "${latencies[@]}" <<'PY'
import json, sys
from navbridge import _navbridge
out, lat = sys.argv[1], sys.argv[2:]
rows = [(float(ms), json.load(open(f"{out}/latency-{ms}.json"))["envs"][0]) for ms in lat]
series = [(k, [(x, r[f"{k}_rate"]) for x, r in rows]) for k in ("success", "collision", "trapped")]
_navbridge.render_rate_chart(f"{out}/latency.png", "FRSVG(0), ENV-IV, px4-like: rates vs action latency", "action latency (ms)", series)
print(f"wrote {out}/latency.png")
PY
else
  echo "no navbridge Python package in $py: no PNG (the table is complete)"
fi

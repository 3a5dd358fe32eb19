#!/usr/bin/env bash
# The scaling table of docs/benchmarks.md ("Scaling"), every cell measured:
# world generation time and resident memory, env step time
# (examples/scaling.rs) and eval throughput on 2 threads (`navbridge eval`,
# the bundled FRSVG(0), timed whole) for ENV-II and ENV-IV at 1, 4, 16 and
# 100 km² and densities 0.5-4; then eval episodes/s against threads (1, 2).
#
#   bash scripts/scaling.sh [OUT_DIR]      (default target/scaling)
#
# Builds the release binary and example first. Prints the markdown tables
# and keeps one JSON line per cell in OUT_DIR/cells.jsonl. Takes about
# 15 minutes on 2 cores. Environment: SCALES, DENSITIES, ENVS override the
# grid (space separated), EVAL_EPISODES the episodes per eval at 1 km²
# (fewer at larger areas, see `episodes_for`).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/scaling}
mkdir -p "$out"
envs=${ENVS:-"II IV"}
scales=${SCALES:-"1 4 16 100"}
densities=${DENSITIES:-"0.5 1 2 4"}
base_episodes=${EVAL_EPISODES:-40}

cargo build --release --quiet --bin navbridge --example scaling
bin=target/release/navbridge
cell=target/release/examples/scaling

# Episodes per eval: longer missions and per-episode world generation make
# large worlds slow, so fewer episodes there (at least 4 per thread pair).
episodes_for() {
  case "$1" in
    1) echo "$base_episodes" ;;
    4) echo $((base_episodes / 2)) ;;
    16) echo $((base_episodes / 4)) ;;
    *) echo $((base_episodes / 8 > 4 ? base_episodes / 8 : 4)) ;;
  esac
}

# Seconds (wall) that `eval` takes on env $1, scale $2, density $3,
# $4 episodes, $5 threads.
eval_seconds() {
  local t0 t1
  t0=$(date +%s.%N)
  "$bin" eval --envs "$1" --scale "$2" --density "$3" --episodes "$4" \
    --threads "$5" --json "$out/eval.json" >/dev/null 2>"$out/eval.log"
  t1=$(date +%s.%N)
  python3 -c "print($t1 - $t0)"
}

: >"$out/cells.jsonl"
for env in $envs; do
  for scale in $scales; do
    for density in $densities; do
      line=$("$cell" --env "$env" --scale "$scale" --density "$density")
      n=$(episodes_for "$scale")
      secs=$(eval_seconds "$env" "$scale" "$density" "$n" 2)
      python3 -c "import json,sys; c=json.loads(sys.argv[1]); c.update(eval_episodes=int(sys.argv[2]), eval_s_2threads=float(sys.argv[3])); print(json.dumps(c))" \
        "$line" "$n" "$secs" | tee -a "$out/cells.jsonl" >&2
    done
  done
done

: >"$out/threads.jsonl"
for env in $envs; do
  for scale in 1 16; do
    n=$(episodes_for "$scale")
    for threads in 1 2; do
      secs=$(eval_seconds "$env" "$scale" 1 "$n" "$threads")
      echo "{\"env\": \"ENV-$env\", \"scale\": $scale, \"threads\": $threads, \"episodes\": $n, \"eval_s\": $secs}" |
        tee -a "$out/threads.jsonl" >&2
    done
  done
done

python3 - "$out" <<'EOF'
import json, sys
out = sys.argv[1]
cells = [json.loads(l) for l in open(f"{out}/cells.jsonl")]
print("| env | area km² | density | obstacles | generate | world RSS | peak RSS | step | eval, 2 threads |")
print("|---|---|---|---|---|---|---|---|---|")
for c in cells:
    print(f"| {c['env']} | {c['area_km2']:.0f} | {c['density']:g} | {c['obstacles']} | "
          f"{c['generate_s'] * 1e3:.0f} ms | {c['world_mib']:.0f} MiB | {c['peak_mib']:.0f} MiB | "
          f"{c['step_us']:.2f} µs | {c['eval_episodes'] / c['eval_s_2threads']:.2f} ep/s |")
print()
print("| env | area km² | episodes | 1 thread | 2 threads | speed-up |")
print("|---|---|---|---|---|---|")
rows = [json.loads(l) for l in open(f"{out}/threads.jsonl")]
for env in sorted({r['env'] for r in rows}):
    for scale in sorted({r['scale'] for r in rows}):
        by = {r['threads']: r for r in rows if r['env'] == env and r['scale'] == scale}
        if 1 in by and 2 in by:
            one = by[1]['episodes'] / by[1]['eval_s']
            two = by[2]['episodes'] / by[2]['eval_s']
            print(f"| {env} | {scale} | {by[1]['episodes']} | {one:.2f} ep/s | {two:.2f} ep/s | {two / one:.2f} × |")
EOF

#!/usr/bin/env bash
# Behaviour-unchanged check for a refactor: runs the same evaluations,
# world pictures and 40-episode trainings with two navbridge binaries and
# compares the outputs byte for byte (metrics.csv without its wall_s column).
#   bash scripts/compare-binaries.sh OLD_BIN NEW_BIN [OUT_DIR]
# Build OLD_BIN from the old commit (git worktree + cargo build --release).
# Exit 0 when every file is the same. Run from anywhere; reads policies/ here.
set -euo pipefail
old=$(realpath "$1"); new=$(realpath "$2"); out=${3:-$(mktemp -d)}
cd "$(dirname "$0")/.."
cfg=scripts/compare-train40.toml
outputs() {
  local bin=$1 o=$2; mkdir -p "$o"
  "$bin" eval --controller reactive --episodes 25 --json "$o/eval-reactive.json" >/dev/null 2>&1
  "$bin" eval --controller reactive --envs IV --density 2 --episodes 20 --json "$o/eval-reactive-d2.json" >/dev/null 2>&1
  "$bin" eval --policy policies/frsvg0.safetensors --episodes 10 --json "$o/eval-frsvg0.json" >/dev/null 2>&1
  "$bin" eval --policy policies/frsvg0.safetensors --episodes 5 --execution sample --json "$o/eval-frsvg0-sample.json" >/dev/null 2>&1
  "$bin" eval --policy policies/ddpg.safetensors --envs II --episodes 8 --json "$o/eval-ddpg.json" >/dev/null 2>&1
  "$bin" eval --controller reactive --envs I --episodes 6 --plot-dir "$o/plots" --json "$o/eval-plots.json" >/dev/null 2>&1
  "$bin" world --env IV --seed 3 --png "$o/world-iv.png" >/dev/null 2>&1
  "$bin" world --env II --seed 1 --png "$o/world-ii.png" >/dev/null 2>&1
  for a in frsvg0 rsvg0 ddpg; do
    rm -rf "$o/train-$a"
    "$bin" train --algo "$a" --config "$cfg" --episodes 40 --seed 3 --quiet --out "$o/train-$a" >/dev/null 2>&1
    cut -d, -f1-3,5- "$o/train-$a/metrics.csv" > "$o/train-$a.csv"
    cp "$o/train-$a/$a.safetensors" "$o/train-$a.safetensors"
  done
}
outputs "$old" "$out/old"
outputs "$new" "$out/new"
rc=0
for f in $(cd "$out/old" && ls *.json *.png *.csv *.safetensors plots/*); do
  if cmp -s "$out/old/$f" "$out/new/$f"; then echo "same  $f"; else echo "DIFF  $f"; rc=1; fi
done
echo "outputs in $out"
exit $rc

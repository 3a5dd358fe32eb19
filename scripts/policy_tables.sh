#!/usr/bin/env bash
# Issue 8 item 4's tables for one controller on the recalibrated ENV-I..IV,
# evaluation seed 0 (the test set: odd seeds, never used in training or
# selection): ideal, px4-like and harsh at 500 episodes per world, then
# px4-like at density x2 and scale x4 (the paper's Fig. 10 and 11) at
# EPISODES_SWEEP per world (default 250). Writes results/dense/NAME-*.json
# and .txt (OUT=DIR writes there instead).
#   scripts/policy_tables.sh NAME [eval flags...]
#   scripts/policy_tables.sh finetune-frsvg0 --policy policies/frsvg0-dense.safetensors
#   scripts/policy_tables.sh reactive --controller reactive
set -euo pipefail
cd "$(dirname "$0")/.."
name=$1
shift
bin=${NAVBRIDGE:-target/release/navbridge}
sweep=${EPISODES_SWEEP:-250}
out=${OUT:-results/dense}
mkdir -p "$out"
run() {
  local tag=$1
  shift
  "$bin" eval "$@" --seed 0 --no-efficiency --json "$out/$name-$tag.json" >"$out/$name-$tag.txt"
  cat "$out/$name-$tag.txt"
}
for r in ideal px4-like harsh; do
  run "$r" "$@" --episodes 500 --realism "$r"
done
run px4-like-density2 "$@" --episodes "$sweep" --realism px4-like --density 2
run px4-like-scale4 "$@" --episodes "$sweep" --realism px4-like --scale 4

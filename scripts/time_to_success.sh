#!/usr/bin/env bash
# Issue 9's criterion: the wall time of a from-scratch training to the first
# validation candidate whose average success reaches TARGET (default 0.95).
# Trains configs/speed-ENGINE.toml into runs/speed-ENGINE and stops it there
# (or lets it end), then copies its validation.json to results/speed/.
#   scripts/time_to_success.sh candle|native
#   SEED=1 scripts/time_to_success.sh native    # another training seed
# Run one engine after the other on an otherwise idle machine (each uses
# both cores); docs/benchmarks.md has the numbers.
set -euo pipefail
K=${1:?usage: time_to_success.sh candle|native}
BIN=${NAVBRIDGE_BIN:-target/release/navbridge}
TARGET=${TARGET:-0.95}
SEED=${SEED:-0}
TAG=$K$([ "$SEED" = 0 ] || echo "-s$SEED")
OUT=runs/speed-$TAG
rm -rf "$OUT"
mkdir -p runs results/speed
"$BIN" train --algo frsvg0 --config "configs/speed-$K.toml" --seed "$SEED" --out "$OUT" --quiet \
  > "$OUT.log" 2>&1 &
PID=$!
reached() {
  python3 - "$OUT/validation.json" "$TARGET" <<'PY'
import json, sys
try:
    cands = json.load(open(sys.argv[1]))["candidates"]
except (OSError, ValueError, KeyError):
    sys.exit(1)
for c in cands:
    s = c["average"]["success_rate"]
    print(f"episode {c['episode']}: {s:.4f} at {c['wall_s']:.0f} s", file=sys.stderr)
    if s >= float(sys.argv[2]):
        print(f"reached {s:.4f} at episode {c['episode']}, {c['wall_s']:.1f} s "
              f"({c['wall_s'] / 60:.1f} min), {c['updates']} updates, {c['env_steps']} env steps")
        sys.exit(0)
sys.exit(1)
PY
}
while kill -0 "$PID" 2>/dev/null; do
  sleep 15
  if reached 2>/dev/null > "$OUT.reached"; then
    kill "$PID"
    break
  fi
done
wait "$PID" || true
cp "$OUT/validation.json" "results/speed/$TAG-validation.json"
reached || echo "$K: never reached $TARGET"

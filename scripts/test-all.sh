#!/usr/bin/env bash
# Runs every test of navbridge. This is the README's test command and the
# one .ci/run calls. Whatever a test needs beyond the Rust toolchain is
# installed here; a missing peer fails the run, it is never skipped.
#
# Order, so that CI's 2 cores are never idle waiting on the network or on
# one long test binary:
#   1. the Python peers install into .venv in the background (network)
#      while `cargo test --no-run` compiles everything once;
#   2. the learning smoke test (tests/train_smoke.rs, one core, the
#      longest) starts as its own process;
#   3. meanwhile maturin builds the Python package's wheel from that same
#      target dir (dev profile, the same features, so no dependency is
#      compiled again);
#   4. then the MAVLink peers, pytest (the wheel) and the other Rust tests
#      run, beside the smoke test if it is still running. All must pass.
#      Every test is written to pass on a loaded machine (simulated time,
#      no wall-clock thresholds) and picks free ports, so running them
#      together changes no outcome.
set -euo pipefail
cd "$(dirname "$0")/.."
logs=target/test-logs
started=$SECONDS
phase() { echo "=== $1 done at $((SECONDS - started)) s"; }
mkdir -p "$logs"
# A leg left running when the script stops early is stopped with it.
trap 'jobs -pr | xargs -r kill 2>/dev/null || true' EXIT

# Real peers: pymavlink and MAVSDK (tests/peers), gymnasium, ray and pytest
# (python/tests), maturin to build the wheel.
(
  if [[ ! -x .venv/bin/python ]]; then python3 -m venv .venv; fi
  .venv/bin/python -m pip install --quiet --disable-pip-version-check \
    pymavlink mavsdk pytest ray gymnasium numpy 'maturin>=1.9,<2'
) >"$logs/pip.log" 2>&1 &
pip_pid=$!

# One build, one feature set: `cargo test` builds the binary the
# integration tests and the Python peers run (target/debug/navbridge).
cargo test --all-targets --no-run
phase "building the tests"

# The smoke test's executable, and every other test target of the
# package for the `cargo test` below (listed from cargo metadata, so a new
# one is never left out).
smoke=$(cargo test --test train_smoke --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "train_smoke":
        print(m["executable"])')
others=$(cargo metadata --no-deps --format-version 1 |
  python3 -c 'import json, sys
pkg = next(p for p in json.load(sys.stdin)["packages"] if p["name"] == "navbridge")
print(" ".join("--test " + t["name"] for t in pkg["targets"] if "test" in t["kind"] and t["name"] != "train_smoke"))')
"$smoke" >"$logs/train_smoke.log" 2>&1 &
smoke_pid=$!

if ! wait "$pip_pid"; then
  cat "$logs/pip.log"
  echo "installing the Python peers FAILED"
  exit 1
fi
rm -rf target/wheels
.venv/bin/maturin build --quiet --manifest-path python/Cargo.toml --out target/wheels
.venv/bin/python -m pip install --quiet --disable-pip-version-check \
  --force-reinstall --no-deps target/wheels/navbridge-*.whl
phase "building the Python wheel"

# Real MAVLink peers (pymavlink ground station and scripted PX4, MAVSDK),
# against the binary `cargo test` built; they start after the wheel, not
# beside its compile: a peer's SITL runs in real time, and with the wheel's
# rustc on both cores beside the smoke test it was starved once
# (mavsdk_peer.py: "moved 4 m north in offboard not within 30 s").
NAVBRIDGE_BIN=target/debug/navbridge bash tests/peers/run.sh >"$logs/peers.log" 2>&1 &
peers_pid=$!
# The Python package against the same binary.
NAVBRIDGE_BIN=target/debug/navbridge .venv/bin/python -m pytest -q -p no:cacheprovider \
  python/tests >"$logs/pytest.log" 2>&1 &
pytest_pid=$!

rust=0
# shellcheck disable=SC2086 # $others is a list of flags
cargo test --lib --bins $others --benches --examples --no-fail-fast || rust=$?
phase "the Rust tests"

# Waits for a background leg, prints its log and records a failure.
failed=()
finish() {
  local name=$1 pid=$2 log=$3
  local rc=0
  wait "$pid" || rc=$?
  phase "$name"
  echo "=== $name: $log"
  cat "$log"
  if [[ $rc -ne 0 ]]; then failed+=("$name"); fi
}
finish "tests/train_smoke.rs" "$smoke_pid" "$logs/train_smoke.log"
finish "the MAVLink peers" "$peers_pid" "$logs/peers.log"
finish "pytest" "$pytest_pid" "$logs/pytest.log"
if [[ $rust -ne 0 ]]; then failed+=("the Rust tests"); fi
if [[ ${#failed[@]} -ne 0 ]]; then
  printf '%s FAILED\n' "${failed[@]}"
  exit 1
fi
echo "all tests passed"

#!/usr/bin/env bash
# Runs every test of navbridge. This is the README's test command and the
# one .ci/run calls. Whatever a test needs beyond the Rust toolchain is
# installed here; a missing peer fails the run, it is never skipped.
#
# Order, so that CI's 2 cores are never idle waiting on the network or on
# one long test binary:
#   1. the Python peers install into .venv in the background (network)
#      while `cargo test --no-run` compiles everything once;
#   2. maturin builds the Python package's wheel from that same target dir
#      (dev profile, the same features, so no dependency is compiled again);
#   3. the Rust tests and the Python leg (MAVLink peers, then pytest) run
#      side by side; both must pass. Every test is written to pass on a
#      loaded machine (simulated time, no wall-clock thresholds) and picks
#      free ports, so running the two legs together changes no outcome.
set -euo pipefail
cd "$(dirname "$0")/.."
logs=target/test-logs
mkdir -p "$logs"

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

if ! wait "$pip_pid"; then
  cat "$logs/pip.log"
  echo "installing the Python peers FAILED"
  exit 1
fi
rm -rf target/wheels
.venv/bin/maturin build --quiet --manifest-path python/Cargo.toml --out target/wheels
.venv/bin/python -m pip install --quiet --disable-pip-version-check \
  --force-reinstall --no-deps target/wheels/navbridge-*.whl

(
  # Real MAVLink peers (pymavlink ground station and scripted PX4, MAVSDK).
  NAVBRIDGE_BIN=target/debug/navbridge bash tests/peers/run.sh
  # The Python package against the same binary.
  NAVBRIDGE_BIN=target/debug/navbridge .venv/bin/python -m pytest -q -p no:cacheprovider python/tests
) >"$logs/python.log" 2>&1 &
python_pid=$!

rust=0
cargo test --all-targets --no-fail-fast || rust=$?
python=0
wait "$python_pid" || python=$?
echo "=== Python leg (MAVLink peers, pytest): $logs/python.log"
cat "$logs/python.log"
if [[ $rust -ne 0 ]]; then echo "Rust tests FAILED"; fi
if [[ $python -ne 0 ]]; then echo "Python leg FAILED"; fi
if [[ $rust -ne 0 || $python -ne 0 ]]; then exit 1; fi
echo "all tests passed"

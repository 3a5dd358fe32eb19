#!/usr/bin/env bash
# Runs every test of navbridge. This is the README's test command and the
# one .ci/run calls. Whatever a test needs beyond the Rust toolchain is
# installed here; a missing peer fails the run, it is never skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
# One build, one feature set: `cargo test` builds the binary the
# integration tests and the Python peers run (target/debug/navbridge).
cargo test --all-targets
# Real MAVLink peers (pymavlink ground station and scripted PX4, MAVSDK):
# installs them into .venv; a missing peer fails.
NAVBRIDGE_BIN=target/debug/navbridge bash tests/peers/run.sh
# The Python package (python/): maturin builds it into the same .venv from
# the target dir `cargo test` just filled (dev profile, the same features,
# so no dependency is compiled again), then pytest runs its tests against
# target/debug/navbridge; gymnasium, ray and pytest are real peers: a
# missing one fails.
if [[ ! -x .venv/bin/python ]]; then python3 -m venv .venv; fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check ./python pytest ray
NAVBRIDGE_BIN=target/debug/navbridge .venv/bin/python -m pytest -q -p no:cacheprovider python/tests

#!/usr/bin/env bash
# Real-peer tests: pymavlink as a ground station against `navbridge sitl`
# (PX4 and ArduPilot flavours), a scripted PX4-like autopilot that
# `navbridge fly` must fly, MAVSDK against `navbridge sitl`, and pymavlink's
# MAVLink 2 signing against `navbridge sitl --signing-key`.
# Creates .venv, installs pymavlink and mavsdk, and fails if any peer is
# missing or any check fails. Uses $NAVBRIDGE_BIN (e.g. target/release/navbridge),
# else builds and uses the debug binary.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
bin="${NAVBRIDGE_BIN:-}"
if [[ -z "$bin" ]]; then
  cargo build --bin navbridge
  bin=target/debug/navbridge
fi
bin="$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")"
echo "navbridge binary: $bin"
if [[ ! -x .venv/bin/python ]]; then python3 -m venv .venv; fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check pymavlink mavsdk
# A missing peer is a failure, not a skip.
.venv/bin/python -c "import pymavlink, mavsdk; print('pymavlink', pymavlink.__version__ if hasattr(pymavlink, '__version__') else '?', 'mavsdk', mavsdk.__version__)"
cd tests/peers
py="$root/.venv/bin/python"
status=0
for t in "gcs.py --autopilot px4" "gcs.py --autopilot ardupilot" "fake_px4.py" "mavsdk_peer.py" "signing_peer.py" "mission_pymavlink.py" "mission_mavsdk.py"; do
  echo "=== $t"
  # shellcheck disable=SC2086
  if ! timeout 300 "$py" $t --bin "$bin"; then echo "FAILED: $t"; status=1; fi
done
if [[ $status -ne 0 ]]; then echo "peer tests FAILED"; exit 1; fi
echo "all peer tests passed"

#!/usr/bin/env bash
# The Stable-Baselines3 venv (.venv-sb3, git-ignored): torch (PyPI's default
# wheel), stable-baselines3, sb3-contrib, gymnasium and the navbridge wheel
# built from this repository (pip install ./python). Too heavy for CI (torch
# and its CUDA libraries are a few GB); nothing in CI runs it.
#
#   bash scripts/sb3/setup.sh            # the package's own profile (dev: deps at opt-level 3)
#   NAVBRIDGE_PROFILE=release bash scripts/sb3/setup.sh   # a release build of the wheel
#
# PYTHON picks the interpreter (default python3, 3.11 or newer).
set -euo pipefail
cd "$(dirname "$0")/../.."

venv=.venv-sb3
python=${PYTHON:-python3}
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --upgrade pip
# The trainers: versions the results in docs/results.md were made with are in
# results/sb3/*.json ("sb3.run.versions").
"$venv/bin/pip" install --quiet "torch>=2.3" "stable-baselines3>=2.3" "sb3-contrib>=2.3" "gymnasium>=1.0,<2" \
  "maturin>=1.9,<2" pandas scipy pytest
# The navbridge wheel (maturin is the build backend; it shares target/ with cargo).
if [ -n "${NAVBRIDGE_PROFILE:-}" ]; then
  export MATURIN_PEP517_ARGS="--profile ${NAVBRIDGE_PROFILE}"
fi
"$venv/bin/pip" install --quiet --force-reinstall --no-deps ./python
"$venv/bin/python" - <<'EOF'
import gymnasium, navbridge, sb3_contrib, stable_baselines3, torch
env = gymnasium.make("navbridge/ENV-IV-v0")
obs, info = env.reset(seed=2)
assert obs.shape == (38,), obs.shape
print("sb3 venv ready: torch", torch.__version__, "sb3", stable_baselines3.__version__,
      "sb3-contrib", sb3_contrib.__version__, "navbridge", navbridge.__file__)
EOF

#!/usr/bin/env bash
# The paper's Fig. 10 (obstacle density, ENV-IV) and Fig. 11 (area, ENV-I..IV)
# for the reactive baseline and each shipped policy, on evaluation seed 0.
# Writes results/sweeps/CONTROLLER-{density,scale}-X.json and prints one
# markdown table per sweep (docs/results.md quotes them).
#
#   bash scripts/sweeps.sh            # 250 episodes per point
#   EPISODES=50 bash scripts/sweeps.sh
#   CONTROLLERS="reactive frsvg0" bash scripts/sweeps.sh   # run only these (the table reads all)
set -euo pipefail
cd "$(dirname "$0")/.."
episodes=${EPISODES:-250}
out=results/sweeps
mkdir -p "$out"
cargo build --release --quiet
bin=target/release/navbridge

controllers=(reactive)
for p in frsvg0 rsvg0 ddpg; do
    [ -f "policies/$p.safetensors" ] && controllers+=("$p")
done
run_only=(${CONTROLLERS:-${controllers[@]}})

run() { # controller kind value extra-args...
    local c=$1 kind=$2 x=$3
    shift 3
    local who=(--controller reactive)
    [ "$c" != reactive ] && who=(--policy "policies/$c.safetensors")
    "$bin" eval "${who[@]}" --episodes "$episodes" --seed 0 --threads "${THREADS:-2}" "$@" \
        --json "$out/$c-$kind-$x.json" >/dev/null
}

for c in "${run_only[@]}"; do
    for d in 0.5 1 1.5 2; do run "$c" density "$d" --envs IV --density "$d"; done
    for s in 1 2 4; do run "$c" scale "$s" --scale "$s"; done
done

python3 - "$out" "$episodes" "${controllers[@]}" <<'EOF'
import json, sys
out, episodes, controllers = sys.argv[1], sys.argv[2], sys.argv[3:]
def cell(c, kind, x):
    try:
        a = json.load(open(f"{out}/{c}-{kind}-{x}.json"))["average"]
    except FileNotFoundError:
        return "not run"
    return (f"{100*a['success_rate']:.1f} / {100*a['collision_rate']:.1f} / "
            f"{100*a['trapped_rate']:.1f} · {a['mean_path_length_m']:.0f} m")
for kind, xs, where in [("density", ["0.5", "1", "1.5", "2"], "ENV-IV"),
                        ("scale", ["1", "2", "4"], "ENV-I..IV")]:
    print(f"\n{kind} ({where}, {episodes} episodes per environment and point, seed 0): "
          "success / collision / trapped % · mean path\n")
    print(f"| {kind} | " + " | ".join(controllers) + " |")
    print("|---|" + "---|" * len(controllers))
    for x in xs:
        print(f"| {x} | " + " | ".join(cell(c, kind, x) for c in controllers) + " |")
EOF

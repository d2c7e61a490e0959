#!/usr/bin/env bash
# Runs every shipped TCMA config on every trial of data/tcma (or $TCMA) it applies to, then tabulates the
# RMSDs (docs/results.md is written from this output). Usage: scripts/tcma_results.sh [OUT_DIR]
# Extra `kinefuse estimate` arguments for every run in ESTIMATE_ARGS, e.g. ESTIMATE_ARGS="--jacobian numeric".
set -euo pipefail
cd "$(dirname "$0")/.."
TCMA=${TCMA:-data/tcma}
OUT=${1:-out/tcma}
cargo build --release -q -p kinefuse-cli
K=target/release/kinefuse
run() { # name config trial extra-args...
  local name=$1 cfg=$2 trial=$3; shift 3
  # shellcheck disable=SC2086
  "$K" estimate -q --config "$cfg" --out "$OUT/$name/$trial" "$@" ${ESTIMATE_ARGS:-}
}
for t in 1 2 3; do
  d=$TCMA/trials/pendulum_T$t
  truth=(--truth "$d/ik.mot" --truth "$d/id.sto")
  run pendulum-imu config/tcma/pendulum-imu.toml "T$t" --imu "$d/imu.csv" "${truth[@]}"
  run pendulum-imu-markers config/tcma/pendulum-imu-markers.toml "T$t" --imu "$d/imu.csv" --markers "$d/markers.trc" "${truth[@]}"
  run pendulum-imu-markers-0t config/tcma/pendulum-imu-markers-0t.toml "T$t" --imu "$d/imu.csv" --markers "$d/markers.trc" "${truth[@]}"
done
# KUKA T1 (the script's 1999 steps), T2, T3 with the IMU-only config; T1 with markers.
run kuka-imu config/tcma/kuka-imu.toml T1 --imu "$TCMA/trials/kuka_T1/imu.csv" --truth "$TCMA/trials/kuka_T1/encoders.csv" --end 19.985
for t in 2 3; do
  run kuka-imu config/tcma/kuka-imu.toml "T$t" --imu "$TCMA/trials/kuka_T$t/imu.csv" --truth "$TCMA/trials/kuka_T$t/encoders.csv"
done
run kuka-imu-markers config/tcma/kuka-imu-markers.toml T1
"$K" report "$OUT"/*/*/summary.json

#!/usr/bin/env bash
# Issue #7 ablations on the TCMA recordings: each beyond-the-paper feature switched on alone and together,
# and the no-truth configs of issue #18. Usage: scripts/beyond_paper.sh [OUT_DIR] [--write]
# Prints every run's scores (`kinefuse report`) and writes OUT_DIR/tables.md, the tables of docs/results.md
# ("No ground truth anywhere", "Beyond the paper"; scripts/beyond_paper_tables.py); with --write it also
# replaces those tables in docs/results.md. TCMA=<folder> runs on another copy of the dataset (default: the
# bundled data/tcma).
set -euo pipefail
cd "$(dirname "$0")/.."
TCMA=${TCMA:-data/tcma}
OUT=${1:-out/beyond}
WRITE=${2:-}
TCMA_ABS=$(cd "$TCMA" && pwd)
cargo build --release -q -p kinefuse-cli
K=target/release/kinefuse
mkdir -p "$OUT/configs"
# variant NAME BASE EXTRA-TOML: BASE with EXTRA appended, data paths made absolute (into $TCMA).
variant() {
  sed "s#\"../../data/tcma/#\"$TCMA_ABS/#g" "config/tcma/$2.toml" > "$OUT/configs/$1.toml"
  printf '\n%b\n' "$3" >> "$OUT/configs/$1.toml"
}
# without NAME BASE SECTION: BASE with its last section SECTION (to the end of the file) removed.
without() {
  sed "s#\"../../data/tcma/#\"$TCMA_ABS/#g; /^\[$3\]/,\$d" "config/tcma/$2.toml" > "$OUT/configs/$1.toml"
}
variant pendulum-imu-adaptive pendulum-imu '[adaptive-noise]'
variant pendulum-imu-registration pendulum-imu '[registration]\nestimate = true\nsigma0-deg = 5'
variant kuka-imu-adaptive kuka-imu '[adaptive-noise]'
variant kuka-imu-gyro-bias kuka-imu-registration '[gyro-bias]\nsigma0-degps = 1.0'
variant kuka-imu-registration-tilt kuka-imu-registration '[base-tilt]\nsigma0-deg = 2'
without kuka-imu-selfcal-level kuka-imu-selfcal base-tilt
run() { # name config trial extra-args...
  local name=$1 cfg=$2 trial=$3; shift 3
  "$K" estimate -q --config "$cfg" --out "$OUT/$name/$trial" "$@"
}
# The pendulum registration calibrated once on T2 (the reference only prints a score) and loaded for every trial.
"$K" calibrate --config "$OUT/configs/pendulum-imu-registration.toml" --imu "$TCMA/trials/pendulum_T2/imu.csv" \
  --truth "$TCMA/trials/pendulum_T2/ik.mot" --truth "$TCMA/trials/pendulum_T2/id.sto" \
  --out "$OUT/configs/pendulum-registration-T2.toml" > /dev/null
variant pendulum-imu-registration-from-T2 pendulum-imu "[registration]\nfile = \"pendulum-registration-T2.toml\""
for t in 1 2 3; do
  d=$TCMA/trials/pendulum_T$t
  a=(--imu "$d/imu.csv" --truth "$d/ik.mot" --truth "$d/id.sto")
  run pendulum-imu config/tcma/pendulum-imu.toml "T$t" "${a[@]}"
  run pendulum-imu+smooth config/tcma/pendulum-imu.toml "T$t" "${a[@]}" --smooth
  run pendulum-imu-selfcal+smooth config/tcma/pendulum-imu-selfcal.toml "T$t" "${a[@]}" --smooth
  run pendulum-imu+adaptive "$OUT/configs/pendulum-imu-adaptive.toml" "T$t" "${a[@]}"
  run pendulum-imu+registration "$OUT/configs/pendulum-imu-registration.toml" "T$t" "${a[@]}"
  run pendulum-imu+registration+smooth "$OUT/configs/pendulum-imu-registration.toml" "T$t" "${a[@]}" --smooth
  run pendulum-imu+registration-from-T2 "$OUT/configs/pendulum-imu-registration-from-T2.toml" "T$t" "${a[@]}"
  run pendulum-imu+registration-from-T2+smooth "$OUT/configs/pendulum-imu-registration-from-T2.toml" "T$t" "${a[@]}" --smooth
  run pendulum-imu-markers config/tcma/pendulum-imu-markers.toml "T$t" "${a[@]}" --markers "$d/markers.trc"
  run pendulum-imu-markers+smooth config/tcma/pendulum-imu-markers.toml "T$t" "${a[@]}" --markers "$d/markers.trc" --smooth
  # The IMU-mocap clock offset of this trial, estimated by calibrate from IMU and markers alone; only its
  # [time-offset] is used (the configs' [truth] clock = "markers" moves the IK reference with the markers).
  "$K" calibrate --config config/tcma/pendulum-imu-markers.toml "${a[@]}" --markers "$d/markers.trc" \
    --passes 1 --out "$OUT/configs/pendulum-time-offset-T$t.toml" > "$OUT/configs/pendulum-time-offset-T$t.log"
  off=$(sed -n 's/^markers-s = //p' "$OUT/configs/pendulum-time-offset-T$t.toml")
  variant "pendulum-imu-markers-aligned-T$t" pendulum-imu-markers "[time-offset]\nmarkers-s = $off"
  variant "pendulum-imu-aligned-T$t" pendulum-imu "[time-offset]\nmarkers-s = $off"
  run pendulum-imu-markers+time-offset "$OUT/configs/pendulum-imu-markers-aligned-T$t.toml" "T$t" "${a[@]}" --markers "$d/markers.trc"
  run pendulum-imu-markers+time-offset+smooth "$OUT/configs/pendulum-imu-markers-aligned-T$t.toml" "T$t" "${a[@]}" --markers "$d/markers.trc" --smooth
  run pendulum-imu+aligned-scoring "$OUT/configs/pendulum-imu-aligned-T$t.toml" "T$t" "${a[@]}"
  # With markers on every segment the IMU rotation about the joint axis is observable: estimate it too.
  variant "pendulum-imu-markers-aligned-registration-T$t" pendulum-imu-markers \
    "[time-offset]\nmarkers-s = $off\n[registration]\nestimate = true\nsigma0-deg = 5"
  run pendulum-imu-markers+time-offset+registration "$OUT/configs/pendulum-imu-markers-aligned-registration-T$t.toml" "T$t" "${a[@]}" --markers "$d/markers.trc"
  run pendulum-imu-markers+time-offset+registration+smooth "$OUT/configs/pendulum-imu-markers-aligned-registration-T$t.toml" "T$t" "${a[@]}" --markers "$d/markers.trc" --smooth
  variant "pendulum-imu-markers-aligned-registration-lever-T$t" pendulum-imu-markers \
    "[time-offset]\nmarkers-s = $off\n[registration]\nestimate = true\nsigma0-deg = 5\n[lever-arm]\nsigma0-m = 0.02"
  run pendulum-imu-markers+time-offset+registration+lever-arm "$OUT/configs/pendulum-imu-markers-aligned-registration-lever-T$t.toml" "T$t" "${a[@]}" --markers "$d/markers.trc"
  run pendulum-imu-markers+time-offset+registration+lever-arm+smooth "$OUT/configs/pendulum-imu-markers-aligned-registration-lever-T$t.toml" "T$t" "${a[@]}" --markers "$d/markers.trc" --smooth
done
k1=(--imu "$TCMA/trials/kuka_T1/imu.csv" --truth "$TCMA/trials/kuka_T1/encoders.csv" --end 19.985)
run kuka-imu config/tcma/kuka-imu.toml T1 "${k1[@]}"
run kuka-imu+smooth config/tcma/kuka-imu.toml T1 "${k1[@]}" --smooth
run kuka-imu+registration+smooth config/tcma/kuka-imu-registration.toml T1 "${k1[@]}" --smooth
run kuka-imu+registration+tilt+smooth "$OUT/configs/kuka-imu-registration-tilt.toml" T1 "${k1[@]}" --smooth
# No encoder information at all (issue #18): T1 moves from its first sample, so q0 comes from [initial.motion].
run kuka-imu-selfcal config/tcma/kuka-imu-selfcal.toml T1 "${k1[@]}"
run kuka-imu-selfcal+smooth config/tcma/kuka-imu-selfcal.toml T1 "${k1[@]}" --smooth
for t in 2 3; do
  k=(--imu "$TCMA/trials/kuka_T$t/imu.csv" --truth "$TCMA/trials/kuka_T$t/encoders.csv")
  run kuka-imu config/tcma/kuka-imu.toml "T$t" "${k[@]}"
  run kuka-imu+adaptive "$OUT/configs/kuka-imu-adaptive.toml" "T$t" "${k[@]}"
  run kuka-imu+registration config/tcma/kuka-imu-registration.toml "T$t" "${k[@]}"
  run kuka-imu+registration+gyro-bias "$OUT/configs/kuka-imu-gyro-bias.toml" "T$t" "${k[@]}"
  run kuka-imu+registration+smooth config/tcma/kuka-imu-registration.toml "T$t" "${k[@]}" --smooth
  run kuka-imu+registration+tilt "$OUT/configs/kuka-imu-registration-tilt.toml" "T$t" "${k[@]}"
  run kuka-imu+registration+tilt+smooth "$OUT/configs/kuka-imu-registration-tilt.toml" "T$t" "${k[@]}" --smooth
  run kuka-imu-selfcal-level "$OUT/configs/kuka-imu-selfcal-level.toml" "T$t" "${k[@]}"
  run kuka-imu-selfcal-level+smooth "$OUT/configs/kuka-imu-selfcal-level.toml" "T$t" "${k[@]}" --smooth
  run kuka-imu-selfcal config/tcma/kuka-imu-selfcal.toml "T$t" "${k[@]}"
  run kuka-imu-selfcal+smooth config/tcma/kuka-imu-selfcal.toml "T$t" "${k[@]}" --smooth
done
# Scoring on the encoder clock: the IMU-encoder offset of each trial (calibrate with the encoders, which only
# shifts the reference here: these configs read no encoder value) as [time-offset] joints-s; the configs'
# [truth] clock = "joints" moves the encoder reference by it.
for t in 1 2 3; do
  d=$TCMA/trials/kuka_T$t
  end=1000; base=kuka-imu-selfcal
  [ "$t" = 1 ] && end=19.985 && base=kuka-imu
  "$K" calibrate --config config/pipeline/kuka-encoders-estimator.toml --imu "$d/imu.csv" --encoders "$d/encoders.csv" \
    --truth "$d/encoders.csv" --passes 1 --end "$end" --out "$OUT/configs/kuka-time-offset-T$t.toml" \
    > "$OUT/configs/kuka-time-offset-T$t.log"
  off=$(sed -n 's/^joints-s = //p' "$OUT/configs/kuka-time-offset-T$t.toml")
  variant "$base-aligned-T$t" "$base" "[time-offset]\njoints-s = $off"
  k=(--imu "$d/imu.csv" --truth "$d/encoders.csv" --end "$end")
  run "$base+aligned-scoring" "$OUT/configs/$base-aligned-T$t.toml" "T$t" "${k[@]}"
  run "$base+aligned-scoring+smooth" "$OUT/configs/$base-aligned-T$t.toml" "T$t" "${k[@]}" --smooth
  if [ "$t" = 1 ]; then
    variant kuka-imu-aligned-lever-T1 kuka-imu "[time-offset]\njoints-s = $off\n[lever-arm]\nsigma0-m = 0.02"
    run kuka-imu+aligned-scoring+lever-arm "$OUT/configs/kuka-imu-aligned-lever-T1.toml" T1 "${k[@]}"
    run kuka-imu+aligned-scoring+lever-arm+smooth "$OUT/configs/kuka-imu-aligned-lever-T1.toml" T1 "${k[@]}" --smooth
  fi
done
"$K" report "$OUT"/*/*/summary.json
python3 scripts/beyond_paper_tables.py "$OUT" > "$OUT/tables.md"
echo "tables: $OUT/tables.md"
if [ "$WRITE" = --write ]; then
  python3 scripts/beyond_paper_tables.py "$OUT" --write docs/results.md
fi

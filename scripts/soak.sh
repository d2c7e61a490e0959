#!/usr/bin/env bash
# Soak test (issue #6.6, not run in CI): 17 IMUs at 1 kHz + 4 markers at 200 Hz through the full live
# pipeline (`kinefuse run`: imu-acquisition, mocap-ingest, estimator, recorder), lossless, real time, for
# --minutes N (default 30). Reports samples published vs recorded per topic, the RSS of every process
# (sampled every 10 s from /proc/<pid>/status VmRSS; slope after a warm-up) and latency percentiles per
# minute (kinefuse-soak-probe on <prefix>/estimate). docs/reliability.md, "Soak", is written from it.
#
#   scripts/soak.sh [--minutes N] [--out DIR] [--fuse K] [--warmup-s S] [--no-build]
#
# The input (crates/sim/examples/soak_trial.rs) is a 3-joint chain carrying the 17 IMUs; the estimator fuses
# K of them (default 3, one per link) and the markers, the others are published and recorded only.
set -euo pipefail
cd "$(dirname "$0")/.."
MINUTES=30 OUT=out/soak FUSE=3 WARMUP=60 BUILD=1
while [ $# -gt 0 ]; do
  case $1 in
    --minutes) MINUTES=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --fuse) FUSE=$2; shift 2 ;;
    --warmup-s) WARMUP=$2; shift 2 ;;
    --no-build) BUILD=0; shift ;;
    *) echo "usage: $0 [--minutes N] [--out DIR] [--fuse K] [--warmup-s S] [--no-build]" >&2; exit 2 ;;
  esac
done
if [ "$BUILD" = 1 ]; then
  cargo build --release -q -p kinefuse-cli
  cargo build --release -q -p kinefuse-imu-acquisition --bin kinefuse-soak-probe
  cargo build --release -q -p kinefuse-sim --example soak_trial
fi
K=$PWD/target/release/kinefuse
IN=$OUT/input RUN=$OUT/run
mkdir -p "$OUT" "$OUT/no-service-binaries"
OUT=$(cd "$OUT" && pwd) IN=$OUT/input RUN=$OUT/run
if [ "$(cat "$IN/.stamp" 2>/dev/null)" != "$MINUTES $FUSE" ]; then
  rm -rf "$IN"
  target/release/examples/soak_trial --minutes "$MINUTES" --fuse "$FUSE" --out "$IN"
  echo "$MINUTES $FUSE" > "$IN/.stamp"
fi
rm -rf "$RUN"
ls -l "$IN"

# Every service as `kinefuse service <name>` of the binary just built (no stale service binaries).
export KINEFUSE_BIN_DIR=$OUT/no-service-binaries
target/release/kinefuse-soak-probe --pipeline "$IN/pipeline.toml" --out "$OUT/latency.csv" 2> "$OUT/probe.log" &
PROBE=$!
START=$(date +%s)
"$K" run "$IN/pipeline.toml" --out "$RUN" > "$OUT/run.log" 2>&1 &
LAUNCHER=$!
echo "soak: $MINUTES min, launcher pid $LAUNCHER, probe pid $PROBE, logs in $OUT"
echo "elapsed_s,process,pid,vmrss_kib" > "$OUT/rss.csv"
sample() { # name pid
  local kb
  kb=$(awk '/^VmRSS:/ {print $2}' "/proc/$2/status" 2>/dev/null) || return 0
  [ -n "$kb" ] && echo "$(( $(date +%s) - START )),$1,$2,$kb" >> "$OUT/rss.csv"
  return 0
}
while kill -0 "$LAUNCHER" 2>/dev/null; do
  sample launcher "$LAUNCHER"
  sample probe "$PROBE"
  for c in $(pgrep -P "$LAUNCHER" || true); do
    name=$(tr '\0' ' ' < "/proc/$c/cmdline" 2>/dev/null | sed -E 's/.*service ([a-z-]+).*/\1/; s/.*kinefuse-([a-z-]+).*/\1/')
    sample "$name" "$c"
  done
  for _ in $(seq 10); do kill -0 "$LAUNCHER" 2>/dev/null && sleep 1; done
done
RC=0; wait "$LAUNCHER" || RC=$?
wait "$PROBE" || true
echo "soak: kinefuse run exited $RC after $(( $(date +%s) - START )) s"
tail -n 8 "$OUT/run.log"

python3 - "$OUT" "$WARMUP" <<'EOF' | tee "$OUT/summary.txt"
import csv, json, sys, collections
out, warmup = sys.argv[1], float(sys.argv[2])
rec = json.load(open(f"{out}/run/recorder.json"))
print("## samples published (END_OF_STREAM count) vs recorded")
print("| topic | published | recorded | sequence gaps (missing) |")
print("|---|---|---|---|")
for name, t in rec.get("topics", {}).items():
    eos = (t.get("end_of_stream") or {}).get("count")
    gaps = t.get("gaps", {})
    print(f"| {name} | {eos if eos is not None else '–'} | {t.get('count')} | {gaps.get('jumps', 0)} ({gaps.get('missing', 0)}) |")
print(f"\nended_by = {rec.get('ended_by')}, warnings = {rec.get('warnings', [])[:3]}")
sys.path.insert(0, "scripts")
import rss_table
rss_table.main(f"{out}/rss.csv", warmup, "process", ", sampled every 10 s")
print("\n## latency per minute (µs): total = estimate received by the probe − newest input published")
lat = list(csv.DictReader(open(f"{out}/latency.csv")))
print("| minute | estimates | total p50 | p99 | p99.9 | max | estimator p50 | p99 | compute p50 | p99 | gaps | fault status |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for r in lat:
    print(f"| {r['minute']} | {r['estimates']} | {r['total_p50_us']} | {r['total_p99_us']} | {r['total_p999_us']} | {r['total_max_us']} "
          f"| {r['publish_p50_us']} | {r['publish_p99_us']} | {r['compute_p50_us']} | {r['compute_p99_us']} | {r['sequence_gaps']} | {r['fault_status']} |")
EOF
exit "$RC"

#!/usr/bin/env bash
# Live soak with faults (issue #16.5, not run in CI): the 38-coordinate OpenSim human with its 17 IMUs all
# fused (config/human/human38-imu.toml, exact Jacobians) through the full pipeline in **live** mode at real
# time for --minutes N (the 12 s trial of data/human_opensim repeated end to end, times continued), with
# every service restarted on failure and one `kill -9` of each service during the run (imu-acquisition at
# 20 %, the estimator at 40 %, the recorder at 60 % of the run). Reports what was published, recorded and
# lost (and when: losses must fall where a process was down), the estimates' flags and compute/latency
# percentiles (recorder.json), and the RSS of every service over the run (sampled every 5 s by service
# name, so a restarted process continues its row; slope after the warm-up). docs/reliability.md, "Soak in
# live mode with faults", is written from it.
#
#   scripts/soak_live.sh [--minutes N] [--out DIR] [--warmup-s S] [--no-build]
set -euo pipefail
cd "$(dirname "$0")/.."
MINUTES=5 OUT=out/soak-live WARMUP=30 BUILD=1
while [ $# -gt 0 ]; do
  case $1 in
    --minutes) MINUTES=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --warmup-s) WARMUP=$2; shift 2 ;;
    --no-build) BUILD=0; shift ;;
    *) echo "usage: $0 [--minutes N] [--out DIR] [--warmup-s S] [--no-build]" >&2; exit 2 ;;
  esac
done
[ "$BUILD" = 1 ] && cargo build --release -q -p kinefuse-cli
K=$PWD/target/release/kinefuse
mkdir -p "$OUT/no-service-binaries"
OUT=$(cd "$OUT" && pwd)
RUN=$OUT/run
rm -rf "$RUN"
# The input: the trial repeated for MINUTES (each copy's time continued by the trial's span + one period).
python3 - "$PWD/data/human_opensim/imu.csv" "$OUT/imu.csv" "$MINUTES" <<'PY'
import sys
src, dst, minutes = sys.argv[1], sys.argv[2], float(sys.argv[3])
lines = open(src).read().splitlines()
head, rows = lines[0], [l.split(",", 1) for l in lines[1:] if l.strip()]
t = [float(r[0]) for r in rows]
span = t[-1] - t[0] + (t[1] - t[0])
copies = max(1, int(minutes * 60 / span + 0.999))
with open(dst, "w") as f:
    f.write(head + "\n")
    for c in range(copies):
        for ti, (_, rest) in zip(t, rows):
            f.write(f"{ti + c * span:.6f},{rest}\n")
print(f"soak input: {copies} copies of {span:.2f} s = {copies * span:.0f} s, {copies * len(rows)} rows of 17 IMUs")
PY
cat > "$OUT/pipeline.toml" <<TOML
prefix = "kinefuse/soak-live-$$"
mode = "live"
[imu]
source = "replay"
file = "$OUT/imu.csv"
timing = { speed = 1.0 }
wait-for-subscribers = 2
[estimator]
config = "$PWD/config/human/human38-imu.toml"
truth = ["$PWD/data/human_opensim/truth.csv"]
[recorder]
out = "$RUN"
flush-interval-s = 1.0
[services.imu-acquisition]
restart = "on-failure"
[services.estimator]
restart = "on-failure"
[services.recorder]
restart = "on-failure"
TOML
export KINEFUSE_BIN_DIR=$OUT/no-service-binaries
START=$(date +%s)
"$K" run "$OUT/pipeline.toml" --out "$RUN" > "$OUT/run.log" 2>&1 &
LAUNCHER=$!
TOTAL=$(( MINUTES * 60 ))
echo "soak-live: $MINUTES min, launcher pid $LAUNCHER, logs in $OUT"
echo "elapsed_s,process,pid,vmrss_kib" > "$OUT/rss.csv"
echo "elapsed_s,killed,pid" > "$OUT/kills.csv"
service_pid() { # name -> the newest child of the launcher running it
  local c
  for c in $(pgrep -P "$LAUNCHER" || true); do
    if tr '\0' ' ' < "/proc/$c/cmdline" 2>/dev/null | grep -q "service $1 "; then echo "$c"; fi
  done | tail -n 1
}
KILLED=""
while kill -0 "$LAUNCHER" 2>/dev/null; do
  now=$(( $(date +%s) - START ))
  for s in imu-acquisition estimator recorder; do
    p=$(service_pid "$s")
    [ -n "$p" ] || continue
    kb=$(awk '/^VmRSS:/ {print $2}' "/proc/$p/status" 2>/dev/null || true)
    [ -n "$kb" ] && echo "$now,$s,$p,$kb" >> "$OUT/rss.csv"
  done
  for plan in "imu-acquisition:20" "estimator:40" "recorder:60"; do
    s=${plan%%:*} pct=${plan##*:}
    if [ $now -ge $(( TOTAL * pct / 100 )) ] && ! echo "$KILLED" | grep -qw "$s"; then
      p=$(service_pid "$s")
      if [ -n "$p" ]; then kill -9 "$p"; echo "$now,$s,$p" >> "$OUT/kills.csv"; KILLED="$KILLED $s"; echo "soak-live: kill -9 $s (pid $p) at $now s"; fi
    fi
  done
  sleep 5
done
RC=0; wait "$LAUNCHER" || RC=$?
echo "soak-live: kinefuse run exited $RC after $(( $(date +%s) - START )) s"
grep -E "restarted|exited|resumed" "$OUT/run.log" | head -n 20

python3 - "$OUT" "$WARMUP" <<'PY' | tee "$OUT/summary.txt"
import csv, json, sys, collections, glob
out, warmup = sys.argv[1], float(sys.argv[2])
rec = json.load(open(f"{out}/run/recorder.json"))
rows = sum(1 for _ in open(f"{out}/imu.csv")) - 1
print(f"## input: {rows} rows × 17 IMUs = {rows * 17} samples, {rows} epochs")
print("\n## kills\n| at s | service |\n|---|---|")
for r in csv.DictReader(open(f"{out}/kills.csv")):
    print(f"| {r['elapsed_s']} | {r['killed']} |")
print("\n## the last recorder's topics (a restarted recorder starts new files; earlier parts: pipeline.part<n>.mcap)")
print("| topic | recorded | sequence jumps (missing) |\n|---|---|---|")
for name, t in rec.get("topics", {}).items():
    g = t.get("gaps", {})
    print(f"| {name} | {t.get('count')} | {g.get('jumps', 0)} ({g.get('missing', 0)}) |")
est = rec.get("estimates") or {}
print(f"\n## estimates in the last recorder: {est.get('count')}, flags {est.get('flags')}")
for k in ("compute", "latency"):
    v = est.get(k) or {}
    print(f"{k}: p50 {v.get('p50_us', 0):.0f} µs, p99 {v.get('p99_us', 0):.0f} µs, p99.9 {v.get('p999_us', 0):.0f} µs, max {v.get('max_us', 0):.0f} µs")
parts = sorted(glob.glob(f"{out}/run/states*.csv"))
times = []
for p in parts:
    with open(p) as f:
        next(f, None)
        times += [float(l.split(",", 1)[0]) for l in f if l.strip()]
times.sort()
holes = [(a, b - a) for a, b in zip(times, times[1:]) if b - a > 0.015]
dup = sum(1 for a, b in zip(times, times[1:]) if b <= a)
print(f"\n## estimates over all states*.csv parts: {len(times)} of {rows} epochs; repeated {dup}; holes > 15 ms: "
      + ", ".join(f"{d:.2f} s at t = {t:.1f} s" for t, d in holes[:10]))
sys.path.insert(0, "scripts")
import rss_table
rss_table.main(f"{out}/rss.csv", warmup, "service", " by service, every 5 s")
PY
exit "$RC"

#!/usr/bin/env bash
# Runs every cargo-fuzz target of fuzz/ for N seconds (default 8). Exits non-zero when a target crashes.
# When cargo-fuzz cannot be installed (no registry access), says so and exits 0: the proptest
# "never panics" tests of kinefuse-protocols still run in `cargo test`. Longer runs: docs/sensors.md.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET=${1:-8}
if ! command -v cargo-fuzz >/dev/null 2>&1; then
  if ! cargo install cargo-fuzz --locked -q; then
    echo "fuzz smoke: cargo-fuzz could not be installed; skipped (proptest coverage only)" >&2
    exit 0
  fi
fi
export RUSTC_BOOTSTRAP=1
cd fuzz
for target in $(cargo fuzz list); do
  echo "fuzz smoke: $target for ${SECONDS_PER_TARGET}s"
  cargo fuzz run "$target" -- -max_total_time="$SECONDS_PER_TARGET" -rss_limit_mb=2048 2>&1 | tail -20
  test "${PIPESTATUS[0]}" -eq 0
done
echo "fuzz smoke: no crash"

#!/usr/bin/env bash
# Runs every TCMA config and trial of scripts/tcma_results.sh twice, with `--jacobian numeric` (central
# differences, the reference path) and `--jacobian exact` (analytic derivatives), and prints per run the
# largest RMSD difference exact − numeric over the joints (°, N m) and the two mean step times.
# Usage: scripts/jacobian_compare.sh [OUT_DIR]   (default out/jacobian)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/jacobian}
ESTIMATE_ARGS="--jacobian numeric" scripts/tcma_results.sh "$OUT/numeric" > /dev/null
ESTIMATE_ARGS="--jacobian exact" scripts/tcma_results.sh "$OUT/exact" > /dev/null
python3 - "$OUT" <<'PY'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
worst_q = worst_t = 0.0
print(f"{'run':38} {'max dq (deg)':>13} {'max dtau (N m)':>15} {'numeric us':>11} {'exact us':>9}")
for s_num in sorted((out / "numeric").glob("*/*/summary.json")):
    rel = s_num.relative_to(out / "numeric")
    a = json.loads(s_num.read_text()); b = json.loads((out / "exact" / rel).read_text())
    dq = max(y["q_deg"] - x["q_deg"] for x, y in zip(a["rmsd"], b["rmsd"]))
    dt = max(y["tau_nm"] - x["tau_nm"] for x, y in zip(a["rmsd"], b["rmsd"]))
    worst_q, worst_t = max(worst_q, dq), max(worst_t, dt)
    print(f"{str(rel.parent):38} {dq:13.2e} {dt:15.2e} {a['mean_step_us']:11.1f} {b['mean_step_us']:9.1f}")
print(f"worst: exact is at most {worst_q:.2e} deg and {worst_t:.2e} N m above numeric (bound 0.02 deg / 0.01 N m)")
PY

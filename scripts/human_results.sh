#!/usr/bin/env bash
# Runs both shipped human configs (config/human/*.toml on data/human_opensim) with --smooth and prints the
# per-coordinate RMSD table of docs/results.md's human section (filter and smoother, IMU only and IMU +
# markers), then each run's largest rotation, joint torque and residual force (the quantities issue #13
# bounds).
# Usage: scripts/human_results.sh [OUT_DIR]   (default out/human; about 30 s on a lab PC)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/human}
cargo build --release -q -p kinefuse-cli
K=target/release/kinefuse
for c in human38-imu human38-imu-markers; do
  "$K" estimate -q --config "config/human/$c.toml" --smooth --out "$OUT/$c"
done
python3 - "$OUT" <<'PY'
import json, sys
out = sys.argv[1]
runs = {c: json.load(open(f"{out}/{c}/summary.json")) for c in ("human38-imu", "human38-imu-markers")}
def table(s, key):
    return {r["joint"]: r for r in s[key]}
cols = [(c, k) for c in runs for k in ("filter_rmsd", "rmsd")]
t = {ck: table(runs[ck[0]], ck[1]) for ck in cols}
def q(r):
    u = r["q_unit"]
    if u == "m":
        v = r["q_deg"]
        if v < 0.001:
            return f"{v * 1000:.2f} mm"
        return f"{v * 1000:.1f} mm" if v < 0.1 else f"{v:.2f} m"
    return f"{r['q_deg']:.2f}°"
def tau(r):
    return f"{r['tau_nm']:.2f} N" if r["tau_unit"] == "N" else f"{r['tau_nm']:.3f}"
print("| coordinate | IMU: filter | IMU: smoothed | IMU+M: filter | IMU+M: smoothed "
      "| IMU: filter τ | IMU: smoothed τ | IMU+M: filter τ | IMU+M: smoothed τ |")
print("|---|---|---|---|---|---|---|---|---|")
for j in t[cols[0]]:
    print(f"| `{j}` | " + " | ".join(q(t[ck][j]) for ck in cols) + " | " + " | ".join(tau(t[ck][j]) for ck in cols) + " |")
print()
for ck in cols:
    rows = list(t[ck].values())
    rot = [r for r in rows if r["q_unit"] == "deg" and r["joint"] != "pelvis_rotation"]
    worst = max(rot, key=lambda r: r["q_deg"])
    tj = max((r for r in rows if not r["joint"].startswith("pelvis")), key=lambda r: r["tau_nm"])
    res = max((r for r in rows if r["tau_unit"] == "N"), key=lambda r: r["tau_nm"])
    print(f"{ck[0]:20} {'filter' if ck[1] == 'filter_rmsd' else 'smoothed':8} rotation max {worst['q_deg']:.3f}° "
          f"({worst['joint']}), joint torque max {tj['tau_nm']:.3f} N m ({tj['joint']}), residual force max "
          f"{res['tau_nm']:.2f} N ({res['joint']})")
for c, s in runs.items():
    print(f"{c}: mean_step_us {s['mean_step_us']:.0f} (history kept for --smooth)")
PY

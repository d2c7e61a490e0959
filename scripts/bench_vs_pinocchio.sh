#!/usr/bin/env bash
# kinefuse's rigid-body benchmarks (crates/model/benches/dynamics.rs, criterion) beside Pinocchio 4.1 timed in
# the same run on the same URDF (Pinocchio, kinefuse, Pinocchio again), and the ratios kinefuse / Pinocchio.
# Machines here differ in speed by up to 2x and are shared: only the ratios of one run mean something.
# Pinocchio is not part of kinefuse: set PINOCCHIO_BENCH to a script that builds and times it and prints
# "name  N ns" rows (e.g. the steering repo's shared/tools/pinocchio_bench/build_and_run.sh; it installs the
# PyPI wheel `pin` in a venv the first time, 3-10 min). Without it only kinefuse's numbers are printed.
# Usage: scripts/bench_vs_pinocchio.sh
set -euo pipefail
cd "$(dirname "$0")/.."
URDF=data/reference/kuka_iiwa_model.urdf
PB=${PINOCCHIO_BENCH:-../shared/tools/pinocchio_bench/build_and_run.sh}
OUT=$(mktemp -d)
have_pin=0
if [ -x "$PB" ] || [ -f "$PB" ]; then
  have_pin=1
  bash "$PB" "$URDF" > "$OUT/pin1.txt"
fi
cargo bench -q -p kinefuse-model --bench dynamics -- --warm-up-time 1 --measurement-time 3 2>/dev/null |
  grep -E "time:" -B1 | grep -v -- "^--" > "$OUT/kf.txt"
[ "$have_pin" = 1 ] && bash "$PB" "$URDF" > "$OUT/pin2.txt"
python3 - "$OUT" "$have_pin" <<'PY'
import re, sys, pathlib
out, have_pin = pathlib.Path(sys.argv[1]), sys.argv[2] == "1"
unit = {"ns": 1e-3, "µs": 1.0, "us": 1.0, "ms": 1e3}
kf, name = {}, None
for line in (out / "kf.txt").read_text().splitlines():
    m = re.search(r"(iiwa/\S+)", line)
    if m:
        name = m.group(1)
    t = re.search(r"time:\s+\[\S+ \S+ (\S+) (\S+)", line)
    if t and name:
        kf[name] = float(t.group(1)) * unit[t.group(2)]
pin = {}
if have_pin:
    for f in ("pin1.txt", "pin2.txt"):
        for line in (out / f).read_text().splitlines():
            m = re.match(r"(.+?)\s+([0-9.]+) ns$", line)
            if m:
                pin.setdefault(m.group(1).strip(), []).append(float(m.group(2)) * 1e-3)
pairs = [("iiwa/fk_q", "forwardKinematics(q)"), ("iiwa/fk_q_v_a", "forwardKinematics(q,v,a)"), ("iiwa/rnea", "rnea"),
         ("iiwa/crba", "crba (LOCAL conv, default)"), ("iiwa/aba", "aba (WORLD conv)"),
         ("iiwa/rnea_derivatives", "computeRNEADerivatives"), ("iiwa/aba_derivatives", "computeABADerivatives")]
aba = kf.get("iiwa/aba")
print(f"{'kinefuse':24} {'µs':>8} {'in kinefuse ABA':>16} {'Pinocchio µs':>13} {'ratio':>6}")
for k, p in pairs:
    if k not in kf:
        continue
    pv = min(pin[p]) if p in pin else None
    ratio = f"{kf[k] / pv:6.2f}" if pv else "     -"
    pvs = f"{pv:13.3f}" if pv else "            -"
    print(f"{k:24} {kf[k]:8.3f} {kf[k] / aba:16.2f} {pvs} {ratio}")
PY

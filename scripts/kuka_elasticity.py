#!/usr/bin/env python3
"""Joint elasticity in the KUKA's reference (issue #18): is the IMU estimate's angle error against the
encoders linear in the joint torque?

Usage: python3 scripts/kuka_elasticity.py RUN_DIR_T2 RUN_DIR_T3 [--data data/tcma]

RUN_DIR_T2/T3 are `kinefuse estimate --out` folders of KUKA trials 2 and 3 (states.csv; e.g. from
`scripts/beyond_paper.sh`, rows kuka-imu-selfcal+smooth). For each joint, the error e = q_estimate − q_encoder
(degrees, after the first 2 s) is regressed on the encoder file's joint torque τ (N m): slope, R², and the
RMSD left after subtracting slope·τ, where the slope is fitted on the *other* trial (so nothing is fitted on
the trial it is applied to). A harmonic-drive joint with a torque sensor deflects by τ/k between its motor
and its link: the IMUs see the link, so a slope that is the same on both recordings, with a high R², is that
deflection (stiffness k = 1/slope), not filter error. Standard library only.
"""

import bisect
import csv
import math
import sys
from pathlib import Path

SKIP_S = 2.0


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], [[float(x) for x in r] for r in rows[1:] if r]


def interpolator(times, values):
    def at(t):
        k = min(max(bisect.bisect_left(times, t), 1), len(times) - 1)
        t0, t1, v0, v1 = times[k - 1], times[k], values[k - 1], values[k]
        return v0 if t1 <= t0 else v0 + (v1 - v0) * (t - t0) / (t1 - t0)

    return at


def pairs(run_dir, encoders, joint):
    """(τ, error in degrees) of `joint` (1-based) after SKIP_S."""
    head, rows = read_csv(Path(run_dir) / "states.csv")
    ehead, erows = read_csv(encoders)
    times = [r[0] for r in erows]
    q_ref = interpolator(times, [r[ehead.index(f"q{joint}")] for r in erows])
    tau = interpolator(times, [r[ehead.index(f"tau{joint}")] for r in erows])
    col = [c for c in head if c.startswith("q_") and not c.startswith("qd_")][joint - 1]
    j = head.index(col)
    return [(tau(r[0]), math.degrees(r[j] - q_ref(r[0]))) for r in rows if r[0] >= SKIP_S]


def fit(xy):
    n = len(xy)
    mx = sum(x for x, _ in xy) / n
    my = sum(y for _, y in xy) / n
    sxx = sum((x - mx) ** 2 for x, _ in xy)
    sxy = sum((x - mx) * (y - my) for x, y in xy)
    syy = sum((y - my) ** 2 for _, y in xy)
    return sxy / sxx, (sxy * sxy / (sxx * syy) if syy > 0 else 0.0)


def rms(v):
    return math.sqrt(sum(x * x for x in v) / len(v))


def main(argv):
    args = [a for a in argv if not a.startswith("--")]
    data = Path(argv[argv.index("--data") + 1]) if "--data" in argv else Path("data/tcma")
    if "--data" in argv:
        args.remove(str(data))
    if len(args) != 2:
        sys.exit(__doc__)
    runs = {"T2": args[0], "T3": args[1]}
    enc = {t: data / "trials" / f"kuka_{t}" / "encoders.csv" for t in runs}
    print("| joint | trial | RMSD | slope (mdeg/N m) | R² | stiffness 1/slope (N m/rad) | RMSD − τ·slope of the other trial |")
    print("|---|---|---|---|---|---|---|")
    for joint in range(1, 7):
        xy = {t: pairs(runs[t], enc[t], joint) for t in runs}
        slope = {t: fit(xy[t]) for t in runs}
        for t, other in (("T2", "T3"), ("T3", "T2")):
            s, r2 = slope[t]
            left = rms([y - slope[other][0] * x for x, y in xy[t]])
            k = 1.0 / math.radians(s) if s != 0 else float("inf")
            print(f"| q{joint} | {t} | {rms([y for _, y in xy[t]]):.2f}° | {s * 1000:.1f} | {r2:.2f} | {k:.0f} | {left:.2f}° |")


if __name__ == "__main__":
    main(sys.argv[1:])

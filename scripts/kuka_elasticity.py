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

import argparse
import bisect
import csv
import math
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


def load_trial(run_dir, encoders):
    """The run's states and the encoder file's columns as interpolators, each file read once."""
    head, rows = read_csv(Path(run_dir) / "states.csv")
    ehead, erows = read_csv(encoders)
    times = [r[0] for r in erows]
    column = {name: interpolator(times, [r[k] for r in erows]) for k, name in enumerate(ehead)}
    q_cols = [k for k, c in enumerate(head) if c.startswith("q_")]
    return rows, q_cols, column


def pairs(trial, joint):
    """(τ, error in degrees) of `joint` (1-based) after SKIP_S."""
    rows, q_cols, column = trial
    j, q_ref, tau = q_cols[joint - 1], column[f"q{joint}"], column[f"tau{joint}"]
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


def main():
    ap = argparse.ArgumentParser(description="Joint elasticity in the KUKA's encoder reference (issue #18).")
    ap.add_argument("run_t2", help="kinefuse estimate --out folder of KUKA trial 2")
    ap.add_argument("run_t3", help="kinefuse estimate --out folder of KUKA trial 3")
    ap.add_argument("--data", default="data/tcma", help="the TCMA dataset (default data/tcma)")
    a = ap.parse_args()
    trials = {
        t: load_trial(run, Path(a.data) / "trials" / f"kuka_{t}" / "encoders.csv")
        for t, run in (("T2", a.run_t2), ("T3", a.run_t3))
    }
    print("| joint | trial | RMSD | slope (mdeg/N m) | R² | stiffness 1/slope (N m/rad) | RMSD − τ·slope of the other trial |")
    print("|---|---|---|---|---|---|---|")
    for joint in range(1, 7):
        xy = {t: pairs(trial, joint) for t, trial in trials.items()}
        slope = {t: fit(v) for t, v in xy.items()}
        for t, other in (("T2", "T3"), ("T3", "T2")):
            s, r2 = slope[t]
            left = rms([y - slope[other][0] * x for x, y in xy[t]])
            k = 1.0 / math.radians(s) if s != 0 else float("inf")
            print(f"| q{joint} | {t} | {rms([y for _, y in xy[t]]):.2f}° | {s * 1000:.1f} | {r2:.2f} | {k:.0f} | {left:.2f}° |")


if __name__ == "__main__":
    main()

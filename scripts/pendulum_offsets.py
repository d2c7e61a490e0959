#!/usr/bin/env python3
"""Mean and RMS of the joint-angle error (estimate − IK reference, degrees) over time windows, for one or
more runs of the same pendulum trial: tells a constant offset (mean ≈ RMS) from tracking error.

Usage: python3 scripts/pendulum_offsets.py IK_MOT RUN_DIR [RUN_DIR ...] [--windows 0,3,3.5,4,5,6,8]

RUN_DIR holds the states.csv of `kinefuse estimate` (columns time_s, q_<joint>, … in radians); IK_MOT is the
trial's ik.mot (degrees). Used for the pendulum T3 q3 analysis in docs/results.md.
"""
import argparse
import bisect
import csv
import math
from pathlib import Path


def read_mot(path):
    lines = Path(path).read_text().splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    cols = [c.strip() for c in lines[end + 1].split("\t")]
    rows = [[float(x) for x in line.split("\t")] for line in lines[end + 2 :] if line.strip()]
    return cols, rows


def interp(ts, ys, t):
    k = bisect.bisect_left(ts, t)
    if k <= 0:
        return ys[0]
    if k >= len(ts):
        return ys[-1]
    w = (t - ts[k - 1]) / (ts[k] - ts[k - 1])
    return ys[k - 1] + w * (ys[k] - ys[k - 1])


def errors(cols, ik, states, joint):
    c = cols.index(joint)
    ts, ys = [r[0] for r in ik], [r[c] for r in ik]
    with open(Path(states) / "states.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [(float(r["time_s"]), math.degrees(float(r[f"q_{joint}"])) - interp(ts, ys, float(r["time_s"]))) for r in rows]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ik")
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--windows", default="0,3,3.5,4,5,6,8")
    a = ap.parse_args()
    edges = [float(x) for x in a.windows.split(",")]
    cols, ik = read_mot(a.ik)
    joints = [c for c in cols if c.startswith("q")]
    print("run | joint | " + " | ".join(f"{lo:g}–{hi:g} s mean / RMS" for lo, hi in zip(edges, edges[1:])))
    for run in a.runs:
        for joint in joints:
            e = errors(cols, ik, run, joint)
            cells = []
            for lo, hi in zip(edges, edges[1:]):
                w = [x for t, x in e if lo <= t < hi]
                cells.append(f"{sum(w) / len(w):+.2f} / {math.sqrt(sum(x * x for x in w) / len(w)):.2f}" if w else "–")
            print(f"{run} | {joint} | " + " | ".join(cells))


if __name__ == "__main__":
    main()

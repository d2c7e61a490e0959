#!/usr/bin/env python3
"""The tables of docs/results.md, "No ground truth anywhere" and "Beyond the paper", from the runs of
scripts/beyond_paper.sh (OUT/<run>/<trial>/summary.json) and the paper's values (data/tcma/PAPER_TABLES.md).

Rows without any reference value read (self-calibrating configs) come first in every trial. **Bold** = at
or below the paper's IMU-only value at the printed two decimals.

    python3 scripts/beyond_paper_tables.py OUT                      # print every table
    python3 scripts/beyond_paper_tables.py OUT --write docs/results.md

With --write, each block between `<!-- beyond_paper:NAME -->` and `<!-- /beyond_paper -->` in the file is
replaced by the table NAME; a block whose run is missing is an error, nothing is written then.
"""
import json
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "data/tcma/PAPER_TABLES.md"

# (label, run name); rows of no-truth configs first.
KUKA_ROWS = {
    "T1": [
        ("self-cal (no encoders at all)", "kuka-imu-selfcal"),
        ("self-cal + smooth", "kuka-imu-selfcal+smooth"),
        ("kinefuse plain", "kuka-imu"),
        ("+ smooth", "kuka-imu+smooth"),
        ("+ registration + smooth", "kuka-imu+registration+smooth"),
        ("+ registration + tilt + smooth", "kuka-imu+registration+tilt+smooth"),
    ],
    "T2": [
        ("self-cal (no encoders at all)", "kuka-imu-selfcal"),
        ("self-cal + smooth", "kuka-imu-selfcal+smooth"),
        ("self-cal, level", "kuka-imu-selfcal-level"),
        ("self-cal, level + smooth", "kuka-imu-selfcal-level+smooth"),
        ("kinefuse plain (published registration)", "kuka-imu"),
        ("+ registration", "kuka-imu+registration"),
        ("+ registration + gyro bias", "kuka-imu+registration+gyro-bias"),
        ("+ registration + smooth", "kuka-imu+registration+smooth"),
        ("+ registration + tilt", "kuka-imu+registration+tilt"),
        ("+ registration + tilt + smooth", "kuka-imu+registration+tilt+smooth"),
    ],
}
KUKA_ROWS["T3"] = KUKA_ROWS["T2"]
KUKA_TORQUE_ROWS = {
    "T1": [("self-cal + smooth", "kuka-imu-selfcal+smooth"), ("+ smooth", "kuka-imu+smooth")],
    "T2": [("self-cal + smooth", "kuka-imu-selfcal+smooth"), ("self-cal, level + smooth", "kuka-imu-selfcal-level+smooth")],
}
KUKA_TORQUE_ROWS["T3"] = KUKA_TORQUE_ROWS["T2"]
PENDULUM_ROWS = [
    ("self-cal + smooth (no reference at all)", "pendulum-imu-selfcal+smooth"),
    ("kinefuse plain", "pendulum-imu"),
    ("+ smooth", "pendulum-imu+smooth"),
    ("+ registration + smooth", "pendulum-imu+registration+smooth"),
    ("+ registration calibrated on T2", "pendulum-imu+registration-from-T2"),
    ("+ registration calibrated on T2 + smooth", "pendulum-imu+registration-from-T2+smooth"),
]
PENDULUM_SELFCAL_ROWS = [
    ("self-cal + smooth", "pendulum-imu-selfcal+smooth"),
    ("plain (`pendulum-imu.toml`) + smooth", "pendulum-imu+smooth"),
]


def paper_values():
    """{("pendulum"|"kuka", "T<k>"): (q list, tau list)} of the IMU-only columns."""
    text = PAPER.read_text()
    out = {}
    t1 = re.findall(r"^\| (\d) \| (q|tau)(\d) \| ([\d.]+) \|", text, re.M)
    for trial, kind, joint, imu in t1:
        q, tau = out.setdefault(("pendulum", f"T{trial}"), ([None] * 3, [None] * 3))
        (q if kind == "q" else tau)[int(joint) - 1] = float(imu)
    t2 = text[text.index("## Table 2") : text.index("## Table 3")]
    t3 = text[text.index("## Table 3") :]
    for m in re.finditer(r"^\| q(\d) / tau\d \| ([\d.]+) / ([\d.]+) \|", t2, re.M):
        q, tau = out.setdefault(("kuka", "T1"), ([None] * 6, [None] * 6))
        q[int(m[1]) - 1], tau[int(m[1]) - 1] = float(m[2]), float(m[3])
    for m in re.finditer(r"^\| q(\d) / tau\d \| ([\d.]+) / ([\d.]+) \| ([\d.]+) / ([\d.]+) \|", t3, re.M):
        for trial, (a, b) in (("T2", (m[2], m[3])), ("T3", (m[4], m[5]))):
            q, tau = out.setdefault(("kuka", trial), ([None] * 6, [None] * 6))
            q[int(m[1]) - 1], tau[int(m[1]) - 1] = float(a), float(b)
    return out


class Runs:
    def __init__(self, root):
        self.root = Path(root)

    def rmsd(self, run, trial, centred_joints=()):
        """(q RMSDs, τ RMSDs); the joints in `centred_joints` (0-based) after removing the mean error."""
        path = self.root / run / trial / "summary.json"
        if not path.is_file():
            raise SystemExit(f"{path}: missing (run scripts/beyond_paper.sh {self.root} first)")
        rows = json.loads(path.read_text())["rmsd"]
        q = [r["q_offset_removed_deg" if j in centred_joints else "q_deg"] for j, r in enumerate(rows)]
        return q, [r["tau_nm"] for r in rows]


def cell(value, paper):
    text = f"{value:.2f}"
    return f"**{text}**" if paper is not None and float(text) <= paper else text


def table(header, lines):
    cols = len(header)
    return "\n".join(["| " + " | ".join(header) + " |", "|" + "---|" * cols] + lines)


def row(lead, values, paper=None, centred_q1=False):
    """A table row: the leading columns, then the values (bold against `paper` where given; `²` on the
    first when it is q1 scored after removing its mean error)."""
    cells = [cell(v, p) for v, p in zip(values, paper)] if paper else [f"{v:.2f}" for v in values]
    if centred_q1:
        cells[0] += "²"
    return "| " + " | ".join(list(lead) + cells) + " |"


def kuka_angles(runs, paper):
    lines = []
    for trial in ("T2", "T3", "T1"):
        pq, _ = paper[("kuka", trial)]
        lines.append(row((trial, "paper (IMU, q0 from encoders)"), pq))
        for label, run in KUKA_ROWS[trial]:
            # Self-cal rows read no encoder value: joint 1 (vertical) is a gauge, its motion is scored (²).
            selfcal = run.startswith("kuka-imu-selfcal")
            q = runs.rmsd(run, trial, centred_joints=(0,) if selfcal else ())[0]
            lines.append(row((trial, label), q, pq, centred_q1=selfcal))
    return table(["trial", "variant"] + [f"q{j}" for j in range(1, 7)], lines)


def kuka_torques(runs, paper):
    lines = []
    for trial in ("T2", "T3", "T1"):
        _, pt = paper[("kuka", trial)]
        for label, run in KUKA_TORQUE_ROWS[trial]:
            lines.append(row((trial, label), runs.rmsd(run, trial)[1], pt))
        lines.append(row((trial, "paper"), pt))
    return table(["trial", "variant"] + [f"τ{j}" for j in range(1, 7)], lines)


def pendulum(runs, paper, rows, paper_last=False):
    lines = []
    for trial in ("T1", "T2", "T3"):
        pq, pt = paper[("pendulum", trial)]
        paper_line = row((trial, "paper (IMU)"), pq + pt)
        if not paper_last:
            lines.append(paper_line)
        for label, run in rows:
            q, tau = runs.rmsd(run, trial)
            lines.append(row((trial, label), q + tau, pq + pt))
        if paper_last:
            lines.append(paper_line)
    return table(["trial", "variant", "q1", "q2", "q3", "τ1", "τ2", "τ3"], lines)


def kuka_selfcal(runs, paper):
    """`kuka-imu-selfcal --smooth`, angles and torques; q1 (vertical: its absolute angle is a gauge of
    IMU-only capture) after removing its mean error, marked ²."""
    lines = []
    for trial in ("T1", "T2", "T3"):
        pq, pt = paper[("kuka", trial)]
        q, tau = runs.rmsd("kuka-imu-selfcal+smooth", trial, centred_joints=(0,))
        lines.append(row((f"{trial} self-cal + smooth",), q + tau, pq + pt, centred_q1=True))
        lines.append(row((f"{trial} paper (q0 from encoders)",), pq + pt))
    header = ["trial"] + [f"q{j}" for j in range(1, 7)] + [f"τ{j}" for j in range(1, 7)]
    return table(header, lines)


def tables(runs):
    paper = paper_values()
    return {
        "kuka-selfcal": kuka_selfcal(runs, paper),
        "kuka-angles": kuka_angles(runs, paper),
        "kuka-torques": kuka_torques(runs, paper),
        "pendulum-imu": pendulum(runs, paper, PENDULUM_ROWS),
        "pendulum-selfcal": pendulum(runs, paper, PENDULUM_SELFCAL_ROWS, paper_last=True),
    }


def write(path, made):
    text = Path(path).read_text()
    pattern = re.compile(r"(<!-- beyond_paper:([\w-]+) -->\n).*?(\n<!-- /beyond_paper -->)", re.S)
    unknown = [m[2] for m in pattern.finditer(text) if m[2] not in made]
    if unknown:
        raise SystemExit(f"{path}: no table named {', '.join(unknown)} (have {', '.join(made)})")
    new, count = pattern.subn(lambda m: m[1] + made[m[2]] + m[3], text)
    Path(path).write_text(new)
    print(f"{path}: {count} tables written")


def main(argv):
    if len(argv) not in (2, 4) or (len(argv) == 4 and argv[2] != "--write"):
        raise SystemExit(__doc__)
    made = tables(Runs(argv[1]))
    if len(argv) == 4:
        write(argv[3], made)
    else:
        for name, text in made.items():
            print(f"<!-- beyond_paper:{name} -->\n{text}\n<!-- /beyond_paper -->\n")


if __name__ == "__main__":
    main(sys.argv)

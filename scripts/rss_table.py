"""RSS table of a soak run (scripts/soak.sh, scripts/soak_live.sh): rss.csv rows (elapsed_s, process, pid,
vmrss_kib) → a Markdown table per process: samples, RSS at the warm-up end, max, last, and the least-squares
slope over t >= warm-up in MiB/min.

    python3 scripts/rss_table.py <rss.csv> <warmup_s> <label> <interval text>
"""
import collections
import csv
import sys


def main(path, warmup, label, interval):
    rows = collections.defaultdict(list)
    for r in csv.DictReader(open(path)):
        rows[r["process"]].append((float(r["elapsed_s"]), float(r["vmrss_kib"]) / 1024))
    print(f"\n## RSS (MiB){interval}; slope = least squares over t >= {warmup:.0f} s")
    print(f"| {label} | samples | at warm-up end | max | last | slope MiB/min |")
    print("|---|---|---|---|---|---|")
    for p, v in rows.items():
        w = [x for x in v if x[0] >= warmup] or v
        n = len(w)
        mt = sum(t for t, _ in w) / n
        mr = sum(r for _, r in w) / n
        den = sum((t - mt) ** 2 for t, _ in w)
        slope = 60 * sum((t - mt) * (r - mr) for t, r in w) / den if den > 0 else float("nan")
        print(f"| {p} | {len(v)} | {w[0][1]:.1f} | {max(r for _, r in v):.1f} | {v[-1][1]:.1f} | {slope:+.3f} |")


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4])

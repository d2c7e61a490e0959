#!/usr/bin/env python3
"""Compares a two-host recording with the single-host one (scripts/two_hosts.sh).

two_hosts_compare.py [--killed] SINGLE_DIR TWO_DIR

Loss is counted from the two-host recorder.json (samples the producers' end-of-stream events announce that
the recorder did not receive: sequence gaps, missing at the start and at the end). Without --killed the
estimates must be byte-identical when nothing was lost; with a loss, the RMSD of q to the single-host run is
printed. With --killed (tunnels were killed mid-run) every input stream must reach the recorder up to the
end of the trial (the streams resumed) and a loss must be flagged (INPUT_GAP or BRIDGED); whether the filter
bridged the gap is reported, not required. The first line is the summary the shell script repeats.
"""

import csv
import json
import math
import sys
from pathlib import Path


def fail(msg):
    print(f"FAILED: {msg}")
    sys.exit(1)


def lost(topic):
    eos = topic.get("end_of_stream")
    if eos is None:
        return None
    return max(eos["count"] - topic["count"], 0)


def read_states(d):
    with open(d / "states.csv", newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def rmsd_q_deg(header, a, b):
    """RMSD of the q columns over the times both runs have, degrees."""
    cols = [i for i, h in enumerate(header) if h.startswith("q_")]
    tb = {r[0]: r for r in b}
    sq, n = 0.0, 0
    for r in a:
        s = tb.get(r[0])
        if s is None:
            continue
        for i in cols:
            sq += (float(r[i]) - float(s[i])) ** 2
            n += 1
    return math.degrees(math.sqrt(sq / n)) if n else float("nan")


def main(argv):
    killed = "--killed" in argv
    args = [a for a in argv if a != "--killed"]
    if len(args) != 2:
        fail(__doc__)
    single, two = Path(args[0]), Path(args[1])
    rec = json.loads((two / "recorder.json").read_text())
    topics = rec["topics"]
    losses = {t: lost(topics[t]) for t in ("imu", "mocap") if t in topics}
    if any(v is None for v in losses.values()):
        fail(f"no end-of-stream from {[t for t, v in losses.items() if v is None]} (the streams did not finish)")
    sent = {t: topics[t]["end_of_stream"]["count"] for t in losses}
    total_lost = sum(losses.values())
    lat = rec["estimates"].get("latency") or {}
    flags = rec["estimates"].get("flags", {})
    header, a = read_states(single)
    _, b = read_states(two)
    loss_txt = ", ".join(f"{t} {losses[t]}/{sent[t]}" for t in losses)
    lat_txt = f"estimate latency p50 {lat.get('p50_us', float('nan')):.0f} us, p99 {lat.get('p99_us', float('nan')):.0f} us"
    flag_txt = ", ".join(f"{k} {v}" for k, v in sorted(flags.items())) or "none"
    same = (single / "states.csv").read_bytes() == (two / "states.csv").read_bytes()
    if killed:
        end_a = float(a[-1][0])
        end_b = float(b[-1][0]) if b else float("nan")
        resumed = {t: topics[t]["last_time_s"] or -1.0 for t in losses}
        print(f"killed tunnels: lost {loss_txt}; inputs received up to "
              + ", ".join(f"{t} {v:.3f} s" for t, v in resumed.items())
              + f"; {len(b)} of {len(a)} estimates, last at {end_b:.3f} s; flags {flag_txt}")
        late = [t for t, v in resumed.items() if v < end_a - 0.05]
        if late:
            fail(f"{late} stop before the trial's end ({end_a:.3f} s): the streams did not resume")
        if total_lost > 0 and not any(k in flags for k in ("INPUT_GAP", "BRIDGED")):
            fail("samples were lost but no estimate is flagged INPUT_GAP/BRIDGED")
        if end_b < end_a - 0.05:
            print(f"note: the filter did not survive the gap (estimates end at {end_b:.3f} s): the estimator's "
                  "coasting, not the link")
        return
    if same:
        print(f"bit for bit: {len(b)} estimates identical to the single-host run, lost {loss_txt}; {lat_txt}")
        return
    if total_lost == 0:
        for k, (ra, rb) in enumerate(zip(a, b)):
            if ra != rb:
                fail(f"nothing lost but estimate {k} (t = {ra[0]}) differs from the single-host run; flags {flag_txt}")
        fail(f"nothing lost but {len(b)} estimates instead of {len(a)}")
    print(f"lost {loss_txt}; RMSD q to the single-host run {rmsd_q_deg(header, a, b):.4f} deg over "
          f"{len(b)} estimates; {lat_txt}; flags {flag_txt}")


if __name__ == "__main__":
    main(sys.argv[1:])

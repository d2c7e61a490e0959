#!/usr/bin/env python3
"""The workspace's crate graph as an SVG picture (docs/img/crates.svg), from `cargo metadata`.

Usage:
    python3 scripts/crate_graph.py            # writes docs/img/crates.svg
    python3 scripts/crate_graph.py --check    # exits 1 when the picture is not the current graph
    python3 scripts/crate_graph.py --out F    # writes F instead

Nodes are the workspace's packages (normal dependencies only: dev-dependencies such as the test-support
crate are left out, they are not part of what ships). An arrow A -> B means "A depends on B"; arrows
implied by others (A -> B -> C makes A -> C redundant) are left out so that the picture stays readable.
Layers: a crate sits one row above the highest of its dependencies, so every arrow points down; within a
row the crates are ordered to keep arrows short (barycentre sweeps). Colours: libraries under crates/,
services (one process each) under services/, the rest. Standard library only; deterministic output.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "docs" / "img" / "crates.svg"

ROW_H = 86
BOX_H = 34
GAP_X = 18
CHAR_W = 7.4
MARGIN = 20
FILL = {"crates": "#e8f0fb", "services": "#fdf0dc", "other": "#eeeeee"}
STROKE = {"crates": "#3d6aa8", "services": "#b4781c", "other": "#777777"}


def workspace_graph():
    """(nodes, edges): nodes name -> (folder kind, relative path, description); edges name -> set of deps."""
    out = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps", "--offline"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    meta = json.loads(out)
    names = {p["name"] for p in meta["packages"]}
    nodes, edges = {}, {}
    for p in meta["packages"]:
        rel = str(Path(p["manifest_path"]).parent.relative_to(ROOT))
        kind = rel.split("/")[0] if rel.split("/")[0] in ("crates", "services") else "other"
        nodes[p["name"]] = (kind, rel, (p.get("description") or "").strip())
        edges[p["name"]] = {d["name"] for d in p["dependencies"] if d["name"] in names and d["kind"] is None}
    return nodes, edges


def reachable(edges, start):
    seen, stack = set(), list(edges[start])
    while stack:
        n = stack.pop()
        if n not in seen:
            seen.add(n)
            stack.extend(edges[n])
    return seen


def transitive_reduction(edges):
    reduced = {}
    for a, deps in edges.items():
        via = set()
        for b in deps:
            via |= reachable(edges, b)
        reduced[a] = {b for b in deps if b not in via}
    return reduced


def layers_of(edges):
    """Row of each crate: 0 for crates with no workspace dependency, else 1 + the highest dependency's."""
    row = {}

    def depth(n):
        if n not in row:
            row[n] = 0 if not edges[n] else 1 + max(depth(d) for d in edges[n])
        return row[n]

    for n in sorted(edges):
        depth(n)
    return row


def order_rows(row, edges, sweeps=8):
    """Crates per row, ordered by the mean position of their neighbours (dependencies and dependents)."""
    rows = {}
    for n in sorted(row):
        rows.setdefault(row[n], []).append(n)
    dependents = {n: {a for a, ds in edges.items() if n in ds} for n in edges}
    for _ in range(sweeps):
        pos = {n: i / max(1, len(r) - 1) for r in rows.values() for i, n in enumerate(r)}
        for k in sorted(rows):
            def key(n):
                nb = edges[n] | dependents[n]
                return (sum(pos[m] for m in nb) / len(nb) if nb else pos[n], n)

            rows[k].sort(key=key)
    return rows


def box_width(name):
    return max(110, int(len(name) * CHAR_W) + 24)


def place(rows):
    """Centre x, centre y of each box; the picture's width and height."""
    widths = {k: sum(box_width(n) for n in r) + GAP_X * (len(r) - 1) for k, r in rows.items()}
    width = max(widths.values()) + 2 * MARGIN
    top = max(rows)
    xy = {}
    for k, r in rows.items():
        x = (width - widths[k]) / 2
        y = MARGIN + (top - k) * ROW_H + BOX_H / 2
        for n in r:
            w = box_width(n)
            xy[n] = (x + w / 2, y)
            x += w + GAP_X
    return xy, width, MARGIN * 2 + top * ROW_H + BOX_H + 40


def spread(dx, w):
    """Offset of an arrow's end from its box's centre, towards the other end: a quarter of the horizontal
    distance, within the box."""
    return max(-(w / 2 - 10), min(w / 2 - 10, 0.25 * dx))


def esc(s):
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def svg(nodes, edges, rows):
    xy, width, height = place(rows)
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" height="{height:.0f}" '
        f'viewBox="0 0 {width:.0f} {height:.0f}" font-family="DejaVu Sans, Arial, sans-serif" font-size="12">',
        "<title>kinefuse: the workspace's crates (an arrow: depends on), generated by scripts/crate_graph.py"
        "</title>",
        '<defs><marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" '
        'orient="auto-start-reverse"><path d="M 0 0 L 10 5 L 0 10 z" fill="#555"/></marker></defs>',
        f'<rect width="{width:.0f}" height="{height:.0f}" fill="white"/>',
    ]
    for a in sorted(edges):
        for b in sorted(edges[a]):
            (x1, y1), (x2, y2) = xy[a], xy[b]
            # Ends spread along the box edges towards the other box, so arrows do not meet in one point.
            x1, x2 = x1 + spread(x2 - x1, box_width(a)), x2 + spread(x1 - x2, box_width(b))
            out.append(
                f'<line x1="{x1:.1f}" y1="{y1 + BOX_H / 2:.1f}" x2="{x2:.1f}" y2="{y2 - BOX_H / 2:.1f}" '
                'stroke="#555" stroke-width="1.1" marker-end="url(#arrow)"/>'
            )
    for n in sorted(xy):
        kind, rel, desc = nodes[n]
        x, y = xy[n]
        w = box_width(n)
        out.append(f"<g><title>{esc(rel)}: {esc(desc)}</title>")
        out.append(
            f'<rect x="{x - w / 2:.1f}" y="{y - BOX_H / 2:.1f}" width="{w}" height="{BOX_H}" rx="6" '
            f'fill="{FILL[kind]}" stroke="{STROKE[kind]}" stroke-width="1.4"/>'
        )
        out.append(f'<text x="{x:.1f}" y="{y + 4:.1f}" text-anchor="middle">{esc(n)}</text></g>')
    legend_y = height - 18
    x = MARGIN
    for kind, label in (("crates", "library (crates/)"), ("services", "service, one process (services/)")):
        out.append(
            f'<rect x="{x}" y="{legend_y - 10}" width="14" height="14" rx="3" fill="{FILL[kind]}" '
            f'stroke="{STROKE[kind]}"/>'
        )
        out.append(f'<text x="{x + 20}" y="{legend_y + 1}">{esc(label)}</text>')
        x += 40 + int(len(label) * CHAR_W)
    out.append(f'<text x="{x}" y="{legend_y + 1}" fill="#555">arrow: depends on (implied arrows left out)</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--check", action="store_true", help="exit 1 when --out is not the current graph")
    args = ap.parse_args()
    nodes, edges = workspace_graph()
    reduced = transitive_reduction(edges)
    picture = svg(nodes, reduced, order_rows(layers_of(edges), reduced))
    if args.check:
        current = args.out.read_text() if args.out.exists() else ""
        if current != picture:
            print(f"{args.out}: not the current crate graph; run python3 scripts/crate_graph.py", file=sys.stderr)
            return 1
        print(f"{args.out}: current ({len(nodes)} crates)")
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(picture)
    print(f"wrote {args.out} ({len(nodes)} crates, {sum(len(d) for d in reduced.values())} arrows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

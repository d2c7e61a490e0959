#!/usr/bin/env bash
# Browser checks: what kinefuse writes for people, opened in headless Chromium as a person would.
#
#   scripts/browser_check.sh            # every check; exits non-zero when one fails
#
# One function per check (check_report_*); main() runs them in order. Each check prints one `ok …` or
# `FAIL …` line and the summary line counts them. Needs root for the one-time `apt-get install chromium`
# (and python3 for the PNG test, installed the same way when missing). Uses the debug binary
# (`target/debug/kinefuse`, from `cargo test --workspace --no-run`), which CI builds for its tests anyway. Output: $BROWSER_CHECK_OUT
# (default: a temporary folder, removed at the end unless BROWSER_CHECK_KEEP=1).
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=target/debug/kinefuse
OUT=${BROWSER_CHECK_OUT:-$(mktemp -d -t kinefuse-browser-XXXXXX)}
mkdir -p "$OUT"
PASSED=0
FAILED=0

pass() { echo "ok   $*"; PASSED=$((PASSED + 1)); }
fail() { echo "FAIL $*"; FAILED=$((FAILED + 1)); }

# Debian packages this script needs, installed when missing.
ensure_tools() {
    local missing=()
    command -v chromium > /dev/null || missing+=(chromium)
    command -v python3 > /dev/null || missing+=(python3)
    if ((${#missing[@]})); then
        echo "installing ${missing[*]} (apt-get)"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" > /dev/null
    fi
}

# The binary `cargo test --workspace` builds (a no-op after CI's test step). `cargo build -p kinefuse-cli`
# would resolve features for that package alone and rebuild the Zenoh stack with another feature set.
build_kinefuse() {
    cargo test -q --workspace --no-run
}

# Headless Chromium on a local file; stderr (D-Bus noise of a machine without a session bus) dropped.
chromium_headless() {
    timeout 180 chromium --headless --no-sandbox --disable-gpu --hide-scrollbars \
        --run-all-compositor-stages-before-draw --virtual-time-budget=10000 "$@" 2> /dev/null
}

# png_stats FILE: prints "<width> <height> <distinct colours> <non-white fraction>" of an 8-bit RGB(A)
# PNG (Python standard library only: zlib and the five PNG row filters).
png_stats() {
    python3 - "$1" << 'EOF'
import struct, sys, zlib
data = open(sys.argv[1], "rb").read()
if data[:8] != b"\x89PNG\r\n\x1a\n":
    sys.exit("not a PNG")
pos, idat, head = 8, b"", None
while pos < len(data):
    (length,) = struct.unpack(">I", data[pos:pos + 4])
    kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
    if kind == b"IHDR":
        head = struct.unpack(">IIBBBBB", body)
    elif kind == b"IDAT":
        idat += body
    pos += 12 + length
w, h, depth, ctype, _, _, interlace = head
if depth != 8 or ctype not in (2, 6) or interlace:
    sys.exit(f"unsupported PNG (depth {depth}, colour type {ctype}, interlace {interlace})")
bpp = 3 if ctype == 2 else 4
raw, stride = zlib.decompress(idat), w * bpp
prev, colours, ink = bytearray(stride), set(), 0
for y in range(h):
    f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
    for i in range(stride):
        a = line[i - bpp] if i >= bpp else 0
        b = prev[i]
        c = prev[i - bpp] if i >= bpp else 0
        if f == 1:
            line[i] = (line[i] + a) & 255
        elif f == 2:
            line[i] = (line[i] + b) & 255
        elif f == 3:
            line[i] = (line[i] + (a + b) // 2) & 255
        elif f == 4:
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
    for x in range(0, stride, bpp * 2):  # every second pixel is plenty
        px = bytes(line[x:x + 3])
        colours.add(px)
        ink += px != b"\xff\xff\xff"
    prev = line
print(w, h, len(colours), f"{ink / (h * ((w + 1) // 2)):.4f}")
EOF
}

# expected_panels RUN_DIR: 3 per joint (q, q̇, τ), the step NIS, the status lanes, an innovation and a
# NIS panel per sensor of innovations.csv other than markers and zero-torque rows, one NIS panel per
# such group — counted from the run's own files (states.csv header, summary.json sensor kinds).
expected_panels() {
    python3 - "$1" << 'EOF'
import json, os, sys
run = sys.argv[1]
header = open(os.path.join(run, "states.csv")).readline().strip().split(",")
joints = sum(1 for c in header if c.startswith("sd_tau_"))
n = 3 * joints + 2
if os.path.exists(os.path.join(run, "innovations.csv")):
    kinds = [s["kind"] for s in json.load(open(os.path.join(run, "summary.json")))["sensors"]]
    n += 2 * sum(1 for k in kinds if k not in ("marker", "zero-torque"))
    n += ("marker" in kinds) + ("zero-torque" in kinds)
print(n)
EOF
}

# check_report NAME CONFIG: `estimate --report` on CONFIG, then the page in Chromium: a screenshot that is
# not blank, every plot panel in the DOM Chromium built, and a printable PDF of more than one page.
check_report() {
    local name=$1 config=$2 dir="$OUT/$1"
    local t0=$SECONDS
    if ! "$BIN" estimate --config "$config" --out "$dir" --report -q; then
        fail "$name: kinefuse estimate --report failed"
        return
    fi
    local page="$dir/report.html"
    [[ -s $page ]] || { fail "$name: no $page"; return; }
    local url="file://$(realpath "$page")"

    # Half the device pixels of a 1400 × 2200 CSS px window (the same layout, a quarter of the PNG to test).
    chromium_headless --window-size=1400,2200 --force-device-scale-factor=0.5 --screenshot="$dir/screenshot.png" \
        "$url" > /dev/null || true
    if [[ ! -s $dir/screenshot.png ]]; then
        fail "$name: no screenshot"
    else
        local w=0 h=0 colours=0 ink=0
        read -r w h colours ink < <(png_stats "$dir/screenshot.png") || true
        if ((colours >= 50)) && python3 -c "import sys; sys.exit(not $ink >= 0.02)"; then
            pass "$name: screenshot ${w}x${h}, $colours colours, ${ink} of the pixels not white"
        else
            fail "$name: screenshot looks blank ($colours colours, ${ink} of the pixels not white)"
        fi
    fi

    chromium_headless --dump-dom "$url" > "$dir/dom.html" || true
    local want got
    want=$(expected_panels "$dir") || want="(unknown)"
    got=$(grep -o '<svg[^>]*class="plot"' "$dir/dom.html" | wc -l) || true
    if [[ $got == "$want" ]] && grep -q '</html>' "$dir/dom.html"; then
        pass "$name: $got plot panels in the DOM"
    else
        fail "$name: $got plot panels in the DOM, expected $want"
    fi

    chromium_headless --print-to-pdf="$dir/report.pdf" --no-pdf-header-footer "$url" > /dev/null || true
    local pages
    pages=$(grep -ac '/Type /Page\b' "$dir/report.pdf" 2> /dev/null || true)
    if [[ $(head -c 4 "$dir/report.pdf" 2> /dev/null) == "%PDF" ]] && ((pages > 1)); then
        pass "$name: printed to $pages PDF pages"
    else
        fail "$name: printing gave no PDF of several pages"
    fi
    echo "     $name: $((SECONDS - t0)) s"
}

check_report_kuka() {
    check_report kuka config/tcma/kuka-imu.toml
}

check_report_pendulum() {
    check_report pendulum config/tcma/pendulum-imu.toml
}

# png_region_diff A B X Y W H SCALE: prints how many pixels differ between two 8-bit RGB(A) PNGs inside the
# rectangle X Y W H (CSS px; SCALE device px per CSS px), and how many were compared (Python standard
# library only; rows below the rectangle are not decoded).
png_region_diff() {
    python3 - "$@" << 'EOF'
import struct, sys, zlib
def rows(path, upto):
    data = open(path, "rb").read()
    pos, idat, head = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        head = struct.unpack(">IIBBBBB", body) if kind == b"IHDR" else head
        idat += body if kind == b"IDAT" else b""
        pos += 12 + length
    w, h, depth, ctype, _, _, interlace = head
    if data[:8] != b"\x89PNG\r\n\x1a\n" or depth != 8 or ctype not in (2, 6) or interlace:
        sys.exit(f"unsupported PNG {path}")
    bpp = 3 if ctype == 2 else 4
    raw, stride, prev, out = zlib.decompress(idat), w * bpp, bytearray(w * bpp), []
    for y in range(min(h, upto)):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a, b = line[i - bpp] if i >= bpp else 0, prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            p = a + b - c
            pred = (0, a, b, (a + b) // 2, a if abs(p - a) <= abs(p - b) and abs(p - a) <= abs(p - c) else b if abs(p - b) <= abs(p - c) else c)[f]
            line[i] = (line[i] + pred) & 255
        out.append([bytes(line[x:x + 3]) for x in range(0, stride, bpp)])
        prev = line
    return out
scale = float(sys.argv[7])
x0, y0, w, h = (round(int(v) * scale) for v in sys.argv[3:7])
a, b = rows(sys.argv[1], y0 + h), rows(sys.argv[2], y0 + h)
ys = range(max(y0, 0), min(y0 + h, len(a), len(b)))
xs = range(max(x0, 0), min(x0 + w, len(a[0]), len(b[0])))
print(sum(a[y][x] != b[y][x] for y in ys for x in xs), len(ys) * len(xs))
EOF
}

# dom_attr FILE ID ATTR: the attribute ATTR of the element with id ID in a --dump-dom file ("" if none).
dom_attr() {
    python3 - "$@" << 'EOF'
import html.parser, sys
class P(html.parser.HTMLParser):
    found = ""
    def handle_starttag(self, tag, attrs):
        d = dict(attrs)
        if d.get("id") == sys.argv[2] or (sys.argv[2] == "body" and tag == "body"):
            P.found = d.get(sys.argv[3]) or ""
P().feed(open(sys.argv[1], encoding="utf-8").read())
print(P.found)
EOF
}

# check_live_view: `kinefuse view` beside a paced live replay of the pendulum trial (pendulum-replay.toml in
# live mode at real time, the debug binary). Two headless Chromium captures (screenshot and DOM) started 1 s
# apart while it runs: each page is not blank and shows estimates, and the stick figure moved between them —
# its projected points (the page writes them into the canvas's data-figure attribute) differ, and so do the
# canvas's pixels. Screenshots at half the device pixels of a 1280 × 720 window (the PNG tests run in pure
# Python). The replay and the viewer are stopped afterwards (SIGTERM).
check_live_view() {
    local name=live-view dir="$OUT/live-view" t0=$SECONDS repo
    repo=$(pwd)
    mkdir -p "$dir/no-service-binaries"
    cat > "$dir/pipeline.toml" << EOF
prefix = "kinefuse/browser-check-$$"
mode = "live"
[imu]
source = "replay"
file = "$repo/data/tcma/trials/pendulum_T1/imu.csv"
timing = { speed = 1.0 }
wait-for-subscribers = 2
[mocap]
source = "replay"
file = "$repo/data/tcma/trials/pendulum_T1/markers.trc"
timing = { speed = 1.0 }
wait-for-subscribers = 2
[estimator]
config = "$repo/config/pipeline/pendulum-estimator.toml"
[recorder]
out = "$dir/rec"
EOF
    "$BIN" view --pipeline "$dir/pipeline.toml" --port 0 > "$dir/view.log" 2>&1 &
    local view_pid=$! url="" k
    for k in $(seq 100); do
        url=$(grep -o 'http://127\.0\.0\.1:[0-9]*/?token=[0-9a-f]*' "$dir/view.log" || true)
        [[ -n $url ]] && break
        sleep 0.1
    done
    KINEFUSE_BIN_DIR="$dir/no-service-binaries" "$BIN" run -q "$dir/pipeline.toml" > "$dir/run.log" 2>&1 &
    local run_pid=$!
    # Until the viewer has an estimate (at most 30 s).
    # The URL carries the viewer's access token (`/?token=…`): the same token on /state.
    [[ -n $url ]] && python3 - "${url%%\?*}state?token=${url##*token=}" << 'EOF' || true
import json, sys, time, urllib.request
end = time.time() + 30
while time.time() < end:
    try:
        if json.load(urllib.request.urlopen(sys.argv[1], timeout=2)).get("estimate"):
            break
    except OSError:
        pass
    time.sleep(0.1)
EOF
    if [[ -n $url ]]; then
        local captures=()
        for k in 1 2; do
            chromium_headless --window-size=1280,720 --force-device-scale-factor=0.5 --virtual-time-budget=1500 \
                --screenshot="$dir/view-$k.png" --dump-dom "$url" > "$dir/dom-$k.html" &
            captures+=($!)
            ((k == 2)) || sleep 1
        done
        wait "${captures[@]}" || true
    fi
    # SIGTERM (the launcher stops its services cleanly), SIGKILL after 15 s.
    kill -TERM "$run_pid" "$view_pid" 2> /dev/null || true
    for k in $(seq 150); do
        kill -0 "$run_pid" 2> /dev/null || kill -0 "$view_pid" 2> /dev/null || break
        sleep 0.1
    done
    kill -KILL "$run_pid" "$view_pid" 2> /dev/null || true
    wait "$run_pid" "$view_pid" 2> /dev/null || true
    [[ -n $url ]] || { fail "$name: kinefuse view printed no URL: $(head -c 400 "$dir/view.log")"; return; }
    pass "$name: kinefuse view served $url"
    live_view_verdict "$dir"
    echo "     $name: $((SECONDS - t0)) s"
}

# live_view_verdict DIR: the checks on the two captures of check_live_view.
live_view_verdict() {
    local dir=$1 name=live-view k w h colours ink
    for k in 1 2; do
        w=0 h=0 colours=0 ink=0
        read -r w h colours ink < <(png_stats "$dir/view-$k.png" 2> /dev/null) || true
        if ((colours >= 50)) && python3 -c "import sys; sys.exit(not $ink >= 0.02)"; then
            pass "$name: screenshot $k ${w}x${h}, $colours colours, ${ink} of the pixels not white"
        else
            fail "$name: screenshot $k looks blank or is missing ($colours colours, ${ink} not white)"
        fi
    done
    local seq1 seq2 fig1 fig2 rect
    seq1=$(dom_attr "$dir/dom-1.html" figure data-seq 2> /dev/null || true)
    seq2=$(dom_attr "$dir/dom-2.html" figure data-seq 2> /dev/null || true)
    fig1=$(dom_attr "$dir/dom-1.html" figure data-figure 2> /dev/null || true)
    fig2=$(dom_attr "$dir/dom-2.html" figure data-figure 2> /dev/null || true)
    rect=$(dom_attr "$dir/dom-2.html" figure data-rect 2> /dev/null || true)
    if [[ -n $seq1 && -n $seq2 && -n $fig1 && $seq2 -gt $seq1 && $fig1 != "$fig2" ]]; then
        pass "$name: the stick figure moved between estimates $seq1 and $seq2 ($fig1 → $fig2)"
    else
        fail "$name: the stick figure did not move (estimates '$seq1' → '$seq2', points '$fig1' → '$fig2')"
    fi
    local changed=0 total=0
    [[ $rect =~ ^[0-9]+,[0-9]+,[0-9]+,[0-9]+$ ]] &&
        read -r changed total < <(png_region_diff "$dir/view-1.png" "$dir/view-2.png" ${rect//,/ } 0.5 2> /dev/null)
    if ((changed > 0)); then
        pass "$name: $changed of $total canvas pixels changed between the screenshots"
    else
        fail "$name: the canvas pixels did not change between the screenshots (canvas '$rect')"
    fi
}

main() {
    local t0=$SECONDS
    ensure_tools
    build_kinefuse
    check_report_kuka
    check_report_pendulum
    check_live_view
    [[ ${BROWSER_CHECK_KEEP:-0} == 1 ]] && echo "pages and screenshots in $OUT" || rm -rf "$OUT"
    echo "browser checks took $((SECONDS - t0)) s"
    echo "browser-check: $PASSED passed, $FAILED failed"
    ((FAILED == 0))
}

main "$@"

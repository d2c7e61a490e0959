#!/usr/bin/env bash
# Browser checks: what kinefuse writes for people, opened in headless Chromium as a person would.
#
#   scripts/browser_check.sh            # every check; exits non-zero when one fails
#
# One function per check (check_report_*); main() runs them in order. Each check prints one `ok …` or
# `FAIL …` line and the summary line counts them. Needs root for the one-time `apt-get install chromium`
# (and python3 for the PNG test, installed the same way when missing). Uses the debug binary
# (`cargo build -p kinefuse-cli`), which CI builds for its tests anyway. Output: $BROWSER_CHECK_OUT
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

build_kinefuse() {
    cargo build -q -p kinefuse-cli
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

main() {
    local t0=$SECONDS
    ensure_tools
    build_kinefuse
    check_report_kuka
    check_report_pendulum
    [[ ${BROWSER_CHECK_KEEP:-0} == 1 ]] && echo "pages and screenshots in $OUT" || rm -rf "$OUT"
    echo "browser checks took $((SECONDS - t0)) s"
    echo "browser-check: $PASSED passed, $FAILED failed"
    ((FAILED == 0))
}

main "$@"

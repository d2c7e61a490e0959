#!/usr/bin/env bash
# A pipeline split across two hosts (issue #17), on one machine: two network namespaces joined by a veth
# pair (192.168.77.1 "rig", 192.168.77.2 "desk"), each process tree in its own mount namespace with private
# /dev/shm and /tmp/iceoryx2, so the hosts share no iceoryx2 state and talk only through the Zenoh tunnel.
# Without network namespaces (no root, no `ip netns`) the hosts are two private iceoryx2 roots on loopback.
#
#  1. single host: config/pipeline/kuka-two-hosts.toml without --host (the reference);
#  2. two hosts: acquisition + mocap replay on rig, estimator + recorder on desk; the recorded estimates
#     must equal the single-host ones bit for bit when nothing was lost (else: loss counted, RMSD printed);
#  3. the transport's one-way latency at 100 Hz and 1 kHz, same host and across the link (link-probe);
#  4. two hosts again, the desk tunnel then the rig tunnel killed with SIGKILL: each is restarted by its
#     supervisor, nothing else restarts, the estimates run to the end, the gap is flagged.
# Exits non-zero on any failure; the last line carries the loss and latency figures.
# KINEFUSE_BIN: the kinefuse binary (default target/debug/kinefuse, built if missing); KEEP=1 keeps the run
# folder; TWO_HOSTS_LOOPBACK=1 forces the loopback fallback.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
BIN=${KINEFUSE_BIN:-$ROOT/target/debug/kinefuse}
[[ -x $BIN ]] || cargo build -q -p kinefuse-cli
WORK=$(mktemp -d /tmp/kinefuse-two-hosts.XXXXXX)
ID=$$
NS_RIG=kf-rig-$ID NS_DESK=kf-desk-$ID
PIDS=()

cleanup() {
    for p in "${PIDS[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
    sleep 0.5
    for p in "${PIDS[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
    ip netns del "$NS_RIG" 2>/dev/null || true
    ip netns del "$NS_DESK" 2>/dev/null || true
    if [[ ${KEEP:-0} == 0 && ${OK:-0} == 1 ]]; then rm -rf "$WORK"; else echo "two_hosts: kept $WORK" >&2; fi
}
trap cleanup EXIT
fail() { echo "two_hosts: FAILED: $*" >&2; exit 1; }

# --- the hosts --------------------------------------------------------------------------------------
RIG_ADDR=192.168.77.1 DESK_ADDR=192.168.77.2
# TWO_HOSTS_LOOPBACK=1 takes the fallback even where namespaces work.
if [[ ${TWO_HOSTS_LOOPBACK:-0} != 1 ]] && ip netns add "$NS_RIG" 2>/dev/null && ip netns add "$NS_DESK"; then
    ip link add "kfr$ID" type veth peer name "kfd$ID"
    ip link set "kfr$ID" netns "$NS_RIG"
    ip link set "kfd$ID" netns "$NS_DESK"
    ip -n "$NS_RIG" addr add "$RIG_ADDR/24" dev "kfr$ID"
    ip -n "$NS_DESK" addr add "$DESK_ADDR/24" dev "kfd$ID"
    for ns in "$NS_RIG" "$NS_DESK"; do
        ip -n "$ns" link set lo up
        ip -n "$ns" link set "$([[ $ns == "$NS_RIG" ]] && echo "kfr$ID" || echo "kfd$ID")" up
    done
    ISOLATION="network namespaces + veth"
    in_ns() { local ns=$1; shift; ip netns exec "$ns" "$@"; }
else
    RIG_ADDR=127.0.0.1
    ISOLATION="loopback (no network namespaces here)"
    in_ns() { shift; "$@"; }
fi
# A host: its own /dev/shm and iceoryx2 root (a private mount namespace; as another user than root, inside
# a user namespace).
UNSHARE=(unshare -m --propagation private)
[[ $(id -u) == 0 ]] || UNSHARE=(unshare -r -m --propagation private)
host() {
    local ns=$1; shift
    in_ns "$ns" "${UNSHARE[@]}" sh -c \
        'mount -t tmpfs kf-shm /dev/shm && mkdir -p /tmp/iceoryx2 && mount -t tmpfs kf-iox /tmp/iceoryx2 && exec "$@"' \
        host "$@"
}

# The shipped config with absolute paths and this run's addresses.
CFG=$WORK/kuka-two-hosts.toml
sed -e "s#\"\.\./\.\./#\"$ROOT/#g" -e "s#config = \"kuka-estimator.toml\"#config = \"$ROOT/config/pipeline/kuka-estimator.toml\"#" \
    -e "s#192\.168\.77\.1:7447#$RIG_ADDR:7447#g" config/pipeline/kuka-two-hosts.toml > "$CFG"
# The kill test replays at the recorded pace: a tunnel restart (about a second) is then a one-second gap the
# filter bridges by prediction, where at 4x it would be four seconds of motion.
KILL_CFG=$WORK/kuka-two-hosts-kill.toml
sed -e 's#speed = 4.0#speed = 1.0#' "$CFG" > "$KILL_CFG"
PROBE=$WORK/probe.toml
cat > "$PROBE" <<EOF
prefix = "kinefuse/probe"
mode = "live"
[hosts.rig]
listen = ["tcp/$RIG_ADDR:7448"]
[hosts.desk]
connect = ["tcp/$RIG_ADDR:7448"]
EOF

# Two-host run: desk first (its consumers announce READY), then rig. $1: output folder, then an optional
# command run while the pipeline is up.
two_hosts() {
    local cfg=$1 out=$2; shift 2
    host "$NS_DESK" "$BIN" run "$cfg" --host desk --out "$out" > "$out.desk.log" 2>&1 & local desk=$!
    PIDS+=("$desk")
    sleep 0.5
    host "$NS_RIG" "$BIN" run "$cfg" --host rig > "$out.rig.log" 2>&1 & local rig=$!
    PIDS+=("$rig")
    if [[ $# -gt 0 ]]; then "$@"; fi
    local rc=0
    wait "$rig" || rc=$?
    [[ $rc == 0 ]] || { tail -n 30 "$out.rig.log" >&2; fail "rig exited with status $rc"; }
    wait "$desk" || rc=$?
    [[ $rc == 0 ]] || { tail -n 30 "$out.desk.log" >&2; fail "desk exited with status $rc"; }
}

# --- 1. single host ---------------------------------------------------------------------------------
t0=$(date +%s.%N)
host "$NS_DESK" "$BIN" run "$CFG" --out "$WORK/single" > "$WORK/single.log" 2>&1 \
    || { tail -n 30 "$WORK/single.log" >&2; fail "single-host run"; }

# --- 2. two hosts -----------------------------------------------------------------------------------
two_hosts "$CFG" "$WORK/two"
python3 scripts/two_hosts_compare.py "$WORK/single" "$WORK/two" > "$WORK/compare.txt" \
    || { cat "$WORK/compare.txt" >&2; fail "two-host estimates"; }
cat "$WORK/compare.txt"
grep -h "clock of" "$WORK/two.desk.log" "$WORK/two.rig.log" | head -n 2
# What the tunnels' receive buffers dropped (their last line: "stopped; N frame(s) dropped by ...").
drops() { { grep -ho "[0-9]* frame(s) dropped by the receive buffers" "$1" || true; } | tail -n 1 | cut -d' ' -f1; }
DROP_RIG=$(drops "$WORK/two.rig.log") DROP_DESK=$(drops "$WORK/two.desk.log")

# --- 3. latency -------------------------------------------------------------------------------------
# Stamped with CLOCK_REALTIME, the clock of separate hosts (clock = "realtime"): the tunnels' clock check
# runs on it too.
export KINEFUSE_CLOCK=realtime
declare -A LAT
probe() { # $1 label, $2 rate, $3 count; sender on rig, receiver on desk (or both on desk: same host)
    local label=$1 rate=$2 count=$3 rx
    if [[ $label == same* ]]; then
        host "$NS_DESK" sh -c "\"$BIN\" link-probe receive --pipeline \"$PROBE\" --count $count > \"$WORK/$label.txt\" & \
            sleep 0.3; \"$BIN\" link-probe send --pipeline \"$PROBE\" --rate $rate --count $count; wait"
    else
        host "$NS_DESK" sh -c "\"$BIN\" service tunnel --pipeline \"$PROBE\" --host desk 2>/dev/null & t=\$!; \
            \"$BIN\" link-probe receive --pipeline \"$PROBE\" --count $count --timeout-s 15 > \"$WORK/$label.txt\"; \
            kill -TERM \$t; wait \$t" & rx=$!
        PIDS+=("$rx")
        host "$NS_RIG" sh -c "\"$BIN\" service tunnel --pipeline \"$PROBE\" --host rig 2>/dev/null & t=\$!; sleep 1; \
            \"$BIN\" link-probe send --pipeline \"$PROBE\" --rate $rate --count $count; sleep 1; kill -TERM \$t; wait \$t" \
            || fail "probe sender ($label)"
        wait "$rx" || fail "probe receiver ($label)"
    fi
    LAT[$label]=$(cat "$WORK/$label.txt")
    echo "$label: ${LAT[$label]}"
}
probe same-100Hz 100 500
probe same-1kHz 1000 3000
probe link-100Hz 100 500
probe link-1kHz 1000 3000

unset KINEFUSE_CLOCK

# --- 4. killing the tunnels -------------------------------------------------------------------------
kill_tunnels() {
    local pid
    sleep 5
    pid=$(pgrep -f "service tunnel --pipeline $KILL_CFG --host desk" | head -n 1) || fail "no desk tunnel to kill"
    kill -KILL "$pid"
    sleep 6
    pid=$(pgrep -f "service tunnel --pipeline $KILL_CFG --host rig" | head -n 1) || fail "no rig tunnel to kill"
    kill -KILL "$pid"
}
two_hosts "$KILL_CFG" "$WORK/kill" kill_tunnels
for side in desk rig; do
    grep -q "restarted kinefuse-tunnel" "$WORK/kill.$side.log" || fail "the $side tunnel was not restarted"
    n=$(grep -c "restarted kinefuse-" "$WORK/kill.$side.log" || true)
    [[ $n == 1 ]] || fail "$side: $n restarts, only the tunnel's expected"
done
python3 scripts/two_hosts_compare.py --killed "$WORK/single" "$WORK/kill" > "$WORK/kill.txt" \
    || { cat "$WORK/kill.txt" >&2; fail "after killing the tunnels"; }
cat "$WORK/kill.txt"
grep -h "link down\|is back" "$WORK/kill.desk.log" "$WORK/kill.rig.log" | head -n 4 || true

OK=1
elapsed=$(echo "$(date +%s.%N) - $t0" | bc)
echo "two_hosts ($ISOLATION, ${elapsed%.*} s): $(head -n 1 "$WORK/compare.txt"); latency same host 100 Hz ${LAT[same-100Hz]#*latency }, 1 kHz ${LAT[same-1kHz]#*latency }; across the link 100 Hz ${LAT[link-100Hz]#*latency } (${LAT[link-100Hz]%%,*}), 1 kHz ${LAT[link-1kHz]#*latency } (${LAT[link-1kHz]%%,*}); receive buffers dropped rig ${DROP_RIG:-?}, desk ${DROP_DESK:-?}"

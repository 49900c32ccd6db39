#!/usr/bin/env bash
# The paper trajectory on real PX4 SITL over a serial MAVLink instance (issue 22.2), with the
# cable unplugged and plugged back in mid-track:
#   scripts/px4_sitl_serial.sh [OUTDIR]
# Inside the kit's namespace: two socat pty pairs with scripts/serial_relay.py between them,
# holding the line to $BAUD's byte rate (921600) with a 4 KB driver buffer each way; PX4 opens
# its end as a Linux flight board opens TELEM2 (`$PX4_SHELL mavlink start -d PTY -b BAUD -m
# onboard`); the bridge flies `serial:PTY:BAUD` with --reconnect. $UNPLUG_AT s after OFFBOARD
# (15; 0 = never) the bridge's socat is killed (its pty vanishes: reads fail, as an unplugged
# USB adapter's) and started again on the same path $UNPLUG_S later (0.5): the bridge reopens
# the port, rides the gap through (HOLD, or PX4's own offboard-loss failsafe) and resumes.
# Checks (scripts/flight_checks.py and the summary): the flight completes, lands and disarms
# within the PX4 bounds of scripts/sitl_flight.sh (RMS ≤ $MAX_RMS m, 0.30; max ≤ $MAX_ERR,
# 0.6; no limit cycle; no DENIED/UNSUPPORTED); with an unplug: the link re-established and
# exactly one telemetry gap, resumed. Needs root (fly.sh), socat, a built adp-bridge
# ($ADP_BRIDGE, default target/debug/adp-bridge).
set -euo pipefail
cd "$(dirname "$0")/.."
baud=${BAUD:-921600}
unplug_at=${UNPLUG_AT:-15}
unplug_s=${UNPLUG_S:-0.5}
if [ "${1:-}" = --inner ]; then
    # In the kit's namespace, PX4 up: the line, PX4's serial instance, the bridge, the unplug.
    out=$2 d=$3
    pids=()
    trap 'for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done; wait 2>/dev/null || true' EXIT
    socat pty,raw,echo=0,link="$d/ap" pty,raw,echo=0,link="$d/ap.relay" 2>"$out/socat-ap.log" & pids+=($!)
    bridge_side() { exec socat pty,raw,echo=0,link="$d/br.relay" pty,raw,echo=0,link="$d/br" 2>>"$out/socat-br.log"; }
    bridge_side & br=$!; pids+=("$br")
    for _ in $(seq 50); do [ -e "$d/ap" ] && [ -e "$d/br" ] && break; sleep 0.1; done
    [ -e "$d/ap" ] && [ -e "$d/br" ] || { echo "px4_sitl_serial: socat made no ptys" >&2; exit 2; }
    python3 scripts/serial_relay.py --a "$d/ap.relay" --b "$d/br.relay" --baud "$baud" \
        --stats "$out/relay.json" 2>"$out/relay.log" & relay=$!
    pids+=("$relay")
    "$PX4_SHELL" mavlink start -d "$(readlink -f "$d/ap")" -b "$baud" -m onboard > "$out/px4-mavlink.txt" 2>&1
    "$ADP_BRIDGE" fly --connect "serial:$d/br:$baud" --reconnect \
        --trajectory paper --duration "${DURATION:-40}" --log "$out/flight.csv" \
        > "$out/summary.txt" 2> "$out/bridge.log" & bridge=$!
    if [ "$unplug_at" != 0 ]; then
        # Wait for OFFBOARD (the bridge's log), then pull the cable.
        for _ in $(seq 1200); do
            grep -q "OFFBOARD confirmed\|in OFFBOARD" "$out/bridge.log" 2>/dev/null && break
            kill -0 "$bridge" 2>/dev/null || break
            sleep 0.1
        done
        sleep "$unplug_at"
        if kill -0 "$bridge" 2>/dev/null; then
            kill -TERM "$br"; wait "$br" 2>/dev/null || true
            echo "unplugged at $(date +%s.%N)" >> "$out/unplug.txt"
            sleep "$unplug_s"
            bridge_side & br=$!; pids+=("$br")
            echo "plugged in at $(date +%s.%N)" >> "$out/unplug.txt"
        fi
    fi
    set +e
    wait "$bridge"; echo "$?" > "$out/bridge.rc"
    "$PX4_SHELL" mavlink status > "$out/px4-mavlink-status.txt" 2>&1
    exit 0
fi
out=${1:-out/px4-serial}
bin=${ADP_BRIDGE:-target/debug/adp-bridge}
kit=../shared/px4-sih
command -v socat >/dev/null || { echo "px4_sitl_serial: socat not found (apt-get install socat)" >&2; exit 2; }
[ -x "$kit/fly.sh" ] || { echo "px4_sitl_serial: $kit/fly.sh not found" >&2; exit 2; }
[ -x "$bin" ] || { echo "px4_sitl_serial: $bin not built" >&2; exit 2; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
rm -f "$out/unplug.txt" "$out/bridge.rc" "$out/socat-br.log"
d=$(mktemp -d)
trap 'rm -rf "$d"' EXIT
ADP_BRIDGE=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin") \
    "$kit/fly.sh" -o "$out" -t 300 -- "$0" --inner "$out" "$d"
cat "$out/summary.txt"
echo "relay: $(cat "$out/relay.json" 2>/dev/null)"
[ -f "$out/unplug.txt" ] && cat "$out/unplug.txt"
rc=$(cat "$out/bridge.rc" 2>/dev/null || echo missing)
if [ "$rc" != 0 ]; then
    echo "px4_sitl_serial: the flight failed (exit $rc); last lines of $out/bridge.log:" >&2
    tail -n 20 "$out/bridge.log" >&2
    exit 1
fi
"$bin" report "$out/flight.csv" --out "$out/report" --json "$out/report.json" | grep -v '\.png$'
python3 scripts/flight_checks.py "$out" --max-rms "${MAX_RMS:-0.30}" --max-err "${MAX_ERR:-0.6}" \
    --no-limit-cycle --no-refusals
if [ "$unplug_at" != 0 ]; then
    fail=0
    grep -q "link re-established" "$out/bridge.log" \
        && echo "ok   the serial port reopened after the unplug" \
        || { echo "FAIL the serial port was not reopened (no 'link re-established')" >&2; fail=1; }
    gaps=$(grep -c "^telemetry gap" "$out/summary.txt" || true)
    resumed=$(grep "^telemetry gap" "$out/summary.txt" | grep -c "; Resumed$" || true)
    [ "$gaps" = 1 ] && [ "$resumed" = 1 ] \
        && echo "ok   one telemetry gap, ridden through and resumed" \
        || { echo "FAIL $gaps telemetry gaps, $resumed resumed (want 1 and 1)" >&2; fail=1; }
    exit $fail
fi

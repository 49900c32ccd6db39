#!/usr/bin/env bash
# The paper trajectory on real ArduPilot Copter SITL over a serial line (issue 22): SERIAL2 on a
# pseudo-terminal (`fly.sh -a --serial2=uart:PTY:BAUD`, SERIAL2_PROTOCOL = 2), two socat pty
# pairs and scripts/serial_relay.py between them holding the line to BAUD's byte rate with a
# 4 KB driver buffer each way (bytes that do not fit are dropped, as a UART drops them); the
# bridge on `serial:PTY:BAUD`, its link budget choosing the rates:
#   scripts/ardupilot_sitl_serial.sh BAUD [OUTDIR]        (BAUD: 57600, 115200 or 921600)
# Checks (scripts/flight_checks.py and the summary): the flight completes, lands and disarms;
# RMS ≤ $MAX_RMS m (0.15, the TCP flight's bound), max ≤ $MAX_ERR (0.3), no limit cycle, no
# DENIED/UNSUPPORTED answer; no telemetry gap; the budget's line printed. The relay's figures
# (bytes each way, dropped) are in OUTDIR/relay.json. Needs root (fly.sh), socat, a built
# adp-bridge ($ADP_BRIDGE, default target/debug/adp-bridge).
set -euo pipefail
cd "$(dirname "$0")/.."
baud=${1:?usage: $0 BAUD [OUTDIR]}
out=${2:-out/ap-serial-$baud}
case $baud in
    57600) code=57 ;; 115200) code=115 ;; 921600) code=921 ;;  # SERIAL2_BAUD's codes
    *) echo "ardupilot_sitl_serial: BAUD must be 57600, 115200 or 921600" >&2; exit 2 ;;
esac
bin=${ADP_BRIDGE:-target/debug/adp-bridge}
kit=../shared/ardupilot-sitl
command -v socat >/dev/null || { echo "ardupilot_sitl_serial: socat not found (apt-get install socat)" >&2; exit 2; }
[ -x "$kit/fly.sh" ] || { echo "ardupilot_sitl_serial: $kit/fly.sh not found" >&2; exit 2; }
[ -x "$bin" ] || { echo "ardupilot_sitl_serial: $bin not built" >&2; exit 2; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
d=$(mktemp -d)
pids=()
cleanup() {
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
    for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
    rm -rf "$d"
}
trap cleanup EXIT
socat pty,raw,echo=0,link="$d/ap" pty,raw,echo=0,link="$d/ap.relay" 2>"$out/socat-ap.log" & pids+=($!)
socat pty,raw,echo=0,link="$d/br.relay" pty,raw,echo=0,link="$d/br" 2>"$out/socat-br.log" & pids+=($!)
for _ in $(seq 50); do [ -e "$d/ap" ] && [ -e "$d/br" ] && break; sleep 0.1; done
[ -e "$d/ap" ] && [ -e "$d/br" ] || { echo "ardupilot_sitl_serial: socat made no ptys" >&2; exit 2; }
python3 scripts/serial_relay.py --a "$d/ap.relay" --b "$d/br.relay" --baud "$baud" \
    --stats "$out/relay.json" 2>"$out/relay.log" & relay=$!
pids+=("$relay")
set +e
"$kit/fly.sh" -o "$out" -t 300 -a "--serial2=uart:$(readlink -f "$d/ap"):$baud" \
    -p SERIAL2_PROTOCOL=2 -p SERIAL2_BAUD=$code -- \
    "$bin" fly --connect "serial:$(readlink -f "$d/br"):$baud" --profile ardupilot --set-guid-options \
    --trajectory paper --duration 40 --log "$out/flight.csv" >"$out/summary.txt" 2>"$out/bridge.log"
rc=$?
set -e
kill -TERM "$relay" 2>/dev/null || true
wait "$relay" 2>/dev/null || true
cat "$out/summary.txt"
grep -m1 "link budget:" "$out/bridge.log" | sed 's/^.*INFO [^ ]* //' || true
echo "relay: $(cat "$out/relay.json" 2>/dev/null)"
if [ $rc -ne 0 ]; then
    echo "ardupilot_sitl_serial: the flight failed (exit $rc); last lines of $out/bridge.log:" >&2
    tail -n 20 "$out/bridge.log" >&2
    exit 1
fi
"$bin" report "$out/flight.csv" --out "$out/report" --json "$out/report.json" | grep -v '\.png$'
python3 scripts/flight_checks.py "$out" --max-rms "${MAX_RMS:-0.15}" --max-err "${MAX_ERR:-0.3}" \
    --no-limit-cycle --no-refusals
if grep -q "^telemetry gap" "$out/summary.txt"; then
    echo "FAIL telemetry gaps over the serial line:" >&2
    grep "^telemetry gap" "$out/summary.txt" >&2
    exit 1
fi
echo "ok   no telemetry gap over the serial line"

#!/usr/bin/env bash
# Kill real ArduPilot SITL (../shared/ardupilot-sitl) while the bridge waits for its EKF and
# check that the bridge names the dead link within 1 s (issue 14.4):
#   scripts/ardupilot_sitl_killed.sh [OUTDIR]
# Needs root (fly.sh makes a network namespace) and a built adp-bridge ($ADP_BRIDGE, default
# target/debug/adp-bridge). Runs itself inside fly.sh's namespace with `--inner`.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${ADP_BRIDGE:-target/debug/adp-bridge}
if [ "${1:-}" = "--inner" ]; then
    out=$2
    "$bin" fly --config configs/scenarios/sitl-ardupilot.toml --set-guid-options \
        --trajectory paper --duration 40 >"$out/summary.txt" 2>"$out/bridge.log" &
    b=$!
    for _ in $(seq 1 200); do
        grep -q "waiting for the vehicle to be ready" "$out/bridge.log" && break
        sleep 0.1
    done
    grep -q "waiting for the vehicle to be ready" "$out/bridge.log" \
        || { echo "killed-SITL: the bridge never started waiting for the EKF" >&2; kill $b; exit 1; }
    sleep 1
    t0=$(date +%s%N)
    pkill -KILL -x arducopter
    set +e
    wait $b
    rc=$?
    set -e
    ms=$(( ($(date +%s%N) - t0) / 1000000 ))
    err=$(grep -E "^error:" "$out/bridge.log" | tail -n 1)
    echo "SITL killed while the bridge waited for its EKF: bridge exit $rc after $ms ms: $err"
    [ $rc -ne 0 ] || { echo "killed-SITL: the bridge exited 0" >&2; exit 1; }
    [ $ms -lt 1000 ] || { echo "killed-SITL: named after $ms ms (bound 1 s)" >&2; exit 1; }
    case $err in
        # EOF, or a reset when the kill left unread bytes in the socket (once, on a loaded
        # machine): either names the dead link.
        *"tcpout:127.0.0.1:5760: the autopilot closed the connection"*) ;;
        *"tcpout:127.0.0.1:5760: the connection was reset by the autopilot"*) ;;
        *) echo "killed-SITL: the error does not name the dead link" >&2; tail -n 20 "$out/bridge.log" >&2; exit 1 ;;
    esac
    exit 0
fi
out=${1:-out/ci-ap-killed}
kit=../shared/ardupilot-sitl
[ -x "$kit/fly.sh" ] || { echo "killed-SITL: $kit/fly.sh not found" >&2; exit 2; }
[ -x "$bin" ] || { echo "killed-SITL: $bin not built" >&2; exit 2; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
"$kit/fly.sh" -o "$out" -t 120 -- env ADP_BRIDGE="$bin" "$0" --inner "$out"

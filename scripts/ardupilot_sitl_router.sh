#!/usr/bin/env bash
# The paper flight on ArduPilot SITL behind MAVProxy with its default settings (a 4 Hz
# stream-rate request every 15 s), beside a GCS that reads every parameter and the mission list
# during the flight (issue 22.3):
#   scripts/ardupilot_sitl_router.sh [OUTDIR]
# MAVProxy (`$MAVPROXY`, default .venv/bin/mavproxy.py) masters SERIAL0 (tcp 5760) and feeds
# two UDP endpoints: the bridge (udpin 14550) and scripts/gcs_reader.py (udpin 14551). Checks:
# the flight completes (scripts/flight_checks.py, the ArduPilot bounds), the GCS read all
# parameters and the mission while armed, and the vehicle's heartbeat never paused ≥ 3 s.
# Needs root (fly.sh), a built adp-bridge ($ADP_BRIDGE), python3 with pymavlink ($PYTHON) and
# MAVProxy (scripts/requirements.txt, in the venv scripts/check.sh makes; or $MAVPROXY). In CI.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = --inner ]; then
    out=$2
    "$MAVPROXY" --master tcp:127.0.0.1:5760 --out udp:127.0.0.1:14550 --out udp:127.0.0.1:14551 \
        --daemon --non-interactive --state-basedir "$out/mavproxy" > "$out/mavproxy.log" 2>&1 &
    mp=$!
    "$PYTHON" scripts/gcs_reader.py --connect udpin:127.0.0.1:14551 --json "$out/gcs.json" \
        > "$out/gcs.log" 2>&1 &
    gcs=$!
    set +e
    "$ADP_BRIDGE" fly --config configs/scenarios/sitl-ardupilot.toml --set-guid-options \
        --connect udpin:127.0.0.1:14550 --trajectory paper --duration "${DURATION:-40}" \
        --log "$out/flight.csv" > "$out/summary.txt" 2> "$out/bridge.log"
    rc=$?
    wait "$gcs"; grc=$?
    kill "$mp" 2>/dev/null; wait "$mp" 2>/dev/null
    echo "bridge exit $rc, gcs exit $grc" > "$out/exits.txt"
    exit 0
fi
out=${1:-out/ap-router}
mkdir -p "$out/mavproxy"
out=$(cd "$out" && pwd)
export ADP_BRIDGE=${ADP_BRIDGE:-$PWD/target/debug/adp-bridge}
export PYTHON=${PYTHON:-$PWD/.venv/bin/python}
export MAVPROXY=${MAVPROXY:-$(dirname "$PYTHON")/mavproxy.py}
[ -x "$MAVPROXY" ] || { echo "ardupilot_sitl_router: no MAVProxy at $MAVPROXY" >&2; exit 2; }
../shared/ardupilot-sitl/fly.sh -o "$out" -t 300 -- "$0" --inner "$out"
cat "$out/summary.txt"
cat "$out/exits.txt" "$out/gcs.log"
grep -E "LOCAL_POSITION_NED|streams again" "$out/bridge.log" | head -5 || true
read -r _ _ rc _ _ grc < "$out/exits.txt"
rc=${rc%,}
[ "$rc" = 0 ] || { echo "ardupilot_sitl_router: the flight failed (exit $rc)" >&2; tail -20 "$out/bridge.log" >&2; exit 1; }
"$ADP_BRIDGE" report "$out/flight.csv" --out "$out/report" --json "$out/report.json" | grep -v '\.png$'
python3 scripts/flight_checks.py "$out" --max-rms "${MAX_RMS:-0.15}" --max-err "${MAX_ERR:-0.3}" --no-limit-cycle --no-refusals
[ "$grc" = 0 ] || { echo "ardupilot_sitl_router: the GCS did not read everything during the flight" >&2; exit 1; }
python3 - "$out/gcs.json" "$out/summary.txt" <<'EOF'
import json, re, sys
g = json.load(open(sys.argv[1]))
m = re.search(r"^ignored: (\d+) messages of other systems or components, (\d+) answers", open(sys.argv[2]).read(), re.M)
assert m and int(m.group(1)) > 0, "the router's and the GCS's traffic was not counted as ignored"
print("ok   the bridge ignored %s messages of other systems (the router's, the GCS's) and %s of the autopilot's answers to them"
      % (m.group(1), m.group(2)))
assert g["max_vehicle_heartbeat_gap_s"] < 3.0, g
print("ok   the GCS read %d/%d parameters and %d/%d mission items while armed; vehicle heartbeat gap ≤ %.2f s"
      % (g["params_received"], g["param_count"], g["mission_items"], g["mission_count"], g["max_vehicle_heartbeat_gap_s"]))
EOF

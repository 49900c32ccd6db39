#!/usr/bin/env bash
# Runs the pymavlink and MAVSDK missions (an offboard flight, then a geofence and a mission flown
# in AUTO.MISSION) against adp-sim over UDP loopback, each against a fresh sim at --speed
# $SIM_SPEED (default 2: the scripts time out on the wall clock, generously). Exits non-zero if any mission fails; always stops the sim it started.
#
#   PYTHON=.venv/bin/python scripts/run_missions.sh          # after: python3 -m venv .venv &&
#                                                             #   .venv/bin/pip install -r scripts/requirements.txt
# Env: PYTHON (default .venv/bin/python), ADP_SIM (a prebuilt adp-sim binary; default: cargo
# build), SIM_PORT / CLIENT_PORT (default 14680 / 14640: PX4's 14580 / 14540 + 100, so a real
# SITL or another test on the default ports doesn't collide), GRPC_PORT (default 50151),
# OUT (logs, default target/missions), SIM_ARGS (extra adp-sim options, e.g.
# "--attitude rigid-body --disturbance constant:1,0,0").
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-.venv/bin/python}
SIM_PORT=${SIM_PORT:-14680}
CLIENT_PORT=${CLIENT_PORT:-14640}
GRPC_PORT=${GRPC_PORT:-50151}
OUT=${OUT:-target/missions}
SIM_ARGS=${SIM_ARGS:-}
SIM_SPEED=${SIM_SPEED:-2}
mkdir -p "$OUT"

if [[ ! -x "$PYTHON" ]] && ! command -v "$PYTHON" >/dev/null; then
    echo "run_missions: no python at $PYTHON (set PYTHON=...)" >&2
    exit 2
fi
# $ADP_SIM (built if not given), SIM_PID, stop_sim and its trap.
source scripts/adp_sim_lib.sh

failed=0
run_mission() {
    local name=$1; shift
    echo "=== $name"
    "$ADP_SIM" --bind "127.0.0.1:$SIM_PORT" --peer "127.0.0.1:$CLIENT_PORT" --speed "$SIM_SPEED" \
        --log "$OUT/$name-truth.csv" $SIM_ARGS >"$OUT/$name-sim.log" 2>&1 &
    SIM_PID=$!
    sleep 0.3
    if ! kill -0 "$SIM_PID" 2>/dev/null; then
        echo "run_missions: adp-sim did not start:" >&2
        cat "$OUT/$name-sim.log" >&2
        SIM_PID=""
        failed=1
        return
    fi
    local rc=0
    timeout 300 "$PYTHON" "$@" || rc=$?
    stop_sim
    if [[ $rc -ne 0 ]]; then
        echo "=== $name FAILED (rc $rc); sim log: $OUT/$name-sim.log"
        failed=1
    else
        echo "=== $name OK"
    fi
}

run_mission pymavlink scripts/mission_pymavlink.py --url "udpin:127.0.0.1:$CLIENT_PORT"
run_mission mavsdk scripts/mission_mavsdk.py --url "udpin://127.0.0.1:$CLIENT_PORT" --grpc-port "$GRPC_PORT"

exit $failed

#!/usr/bin/env bash
# The paper trajectory on real ArduPilot Copter SITL (../shared/ardupilot-sitl) through a GPS
# glitch (issue 18): a second client on SERIAL1 (tcp 127.0.0.1:5762,
# scripts/ardupilot_glitch.py) sets SIM_GPS1_GLTCH_X = 0.0003 (≈ 33 m north) 12 s after arming
# and back to 0 15 s later, and logs ArduPilot's true state (SIMSTATE, SIM_STATE). EKF3 rejects
# the glitching GPS, then resets its position onto it (the estimate steps ≈ 33 m north, ≈ 10 s
# after the glitch starts) and back at a lane switch after it ends; the bridge must re-anchor on
# each. Checked by scripts/glitch_checks.py: completes, lands, disarms; ≥ 1 reset seen; no
# tilt-limited step within 5 s after a reset; |Δu_cmd| ≤ $MAX_DU m/s² (3) between steps; the
# true path within $MAX_TRUE_ERR m (2) of the plan shifted by the resets.
#   scripts/ardupilot_sitl_glitch.sh [OUTDIR]
# Needs root (fly.sh makes a network namespace), a built adp-bridge ($ADP_BRIDGE, default
# target/debug/adp-bridge) and python3 with pymavlink ($PYTHON, default .venv/bin/python).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = "--inside" ]; then
    # Run by fly.sh in the SITL's namespace: the glitch client and the bridge side by side.
    out=$2
    "$PYTHON" scripts/ardupilot_glitch.py "$out/truth.csv" --after 12 --hold 15 \
        --glitch-x 0.0003 >"$out/glitch.txt" 2>&1 &
    gp=$!
    set +e
    "$ADP_BRIDGE" fly --config configs/scenarios/sitl-ardupilot.toml --set-guid-options \
        --trajectory paper --duration 40 --log "$out/flight.csv" >"$out/summary.txt" 2>"$out/bridge.log"
    rc=$?
    wait $gp
    grc=$?
    set -e
    cat "$out/glitch.txt"
    [ $grc -eq 0 ] || echo "ardupilot_sitl_glitch: the glitch client failed (exit $grc)" >&2
    exit $(( rc != 0 ? rc : grc ))
fi
out=${1:-out/ci-ardupilot-glitch}
kit=../shared/ardupilot-sitl
export ADP_BRIDGE=${ADP_BRIDGE:-target/debug/adp-bridge}
export PYTHON=${PYTHON:-.venv/bin/python}
[ -x "$kit/fly.sh" ] || { echo "ardupilot_sitl_glitch: $kit/fly.sh not found" >&2; exit 2; }
[ -x "$ADP_BRIDGE" ] || { echo "ardupilot_sitl_glitch: $ADP_BRIDGE not built" >&2; exit 2; }
"$PYTHON" -c "import pymavlink" 2>/dev/null || {
    echo "ardupilot_sitl_glitch: $PYTHON has no pymavlink (python3 -m venv .venv && .venv/bin/pip install -r scripts/requirements.txt)" >&2
    exit 2
}
mkdir -p "$out"
out=$(cd "$out" && pwd)
set +e
"$kit/fly.sh" -o "$out" -t 300 -- "$PWD/scripts/ardupilot_sitl_glitch.sh" --inside "$out"
rc=$?
set -e
cat "$out/summary.txt"
grep -h "STATUSTEXT\|SET SIM_GPS" "$out/truth.events.txt" | grep -iv "calibration\|probing\|detected\|RC7\|alignment\|initialised\|active\|Ready\|origin set\|Field Elevation" || true
if [ $rc -ne 0 ]; then
    echo "ardupilot_sitl_glitch: the flight failed (exit $rc); last lines of $out/bridge.log:" >&2
    tail -n 20 "$out/bridge.log" >&2
    exit 1
fi
grep "estimator reset" "$out/bridge.log" | sed 's/^.*WARN //' || true
"$ADP_BRIDGE" report "$out/flight.csv" --out "$out/report" --json "$out/report.json" | grep -v '\.png$'
python3 scripts/glitch_checks.py "$out" --max-du "${MAX_DU:-3.0}" --max-true-err "${MAX_TRUE_ERR:-2.0}"

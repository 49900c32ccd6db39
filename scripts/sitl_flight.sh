#!/usr/bin/env bash
# Fly the paper trajectory (40 s) on a real SITL and check the flight (run by scripts/check.sh
# through px4_sitl_flight.sh, px4_sitl_hover.sh and ardupilot_sitl_flight.sh; usable by hand):
#   scripts/sitl_flight.sh px4|ardupilot [OUTDIR] [-p NAME=VALUE ...]
# $TRAJECTORY (paper) and $DURATION (40 s) choose another flight, e.g. px4_sitl_hover.sh's.
# Needs root (the kits' fly.sh make a network namespace) and a built adp-bridge ($ADP_BRIDGE,
# default target/debug/adp-bridge). The bridge is started right after the SITL's ports open:
# it waits for the vehicle itself. Bounds (env overrides), checked by scripts/flight_checks.py
# on the summary and `adp-bridge report --json`; always: the flight completes, lands, disarms.
#   px4 (../shared/px4-sih, issue 10): RMS ≤ $MAX_RMS m (0.30), max ≤ $MAX_ERR m (0.6), the
#     horizontal command about its 1 s average ≤ $MAX_FLUCT m/s² RMS (0.5), tilt-limited steps
#     ≤ $MAX_TILT_SHARE (0.02), no limit cycle, the ESO's δ̂ within $MAX_DRAG_MISMATCH (0.25)
#     of SIH's drag −(SIH_KDV/SIH_MASS)·v, no DENIED/UNSUPPORTED answer.
#   ardupilot (../shared/ardupilot-sitl, issue 14; default parameters, float traps on, no
#     stream-rate parameter; GUID_OPTIONS set by the bridge, --set-guid-options): RMS ≤
#     $MAX_RMS m (0.15), max ≤ $MAX_ERR m (0.3), no limit cycle, no DENIED/UNSUPPORTED answer.
set -euo pipefail
cd "$(dirname "$0")/.."
ap=${1:-}
case $ap in px4|ardupilot) shift ;; *) echo "usage: $0 px4|ardupilot [OUTDIR] [-p NAME=VALUE]..." >&2; exit 2 ;; esac
out=${1:-out/ci-$ap}
shift || true
bin=${ADP_BRIDGE:-target/debug/adp-bridge}
kdv=1.0; mass=1.0
params=()
while [ $# -gt 0 ]; do
    case $1 in
        -p) params+=(-p "$2")
            case $2 in SIH_KDV=*) kdv=${2#*=} ;; SIH_MASS=*) mass=${2#*=} ;; esac
            shift 2 ;;
        *) echo "usage: $0 $ap [OUTDIR] [-p NAME=VALUE]..." >&2; exit 2 ;;
    esac
done
case $ap in
    px4)
        kit=../shared/px4-sih
        fly=(--connect udpin:127.0.0.1:14540)
        report=(--drag-per-s "$(python3 -c "print($kdv / $mass)")")
        bounds=(--max-rms "${MAX_RMS:-0.30}" --max-err "${MAX_ERR:-0.6}"
                --max-fluct "${MAX_FLUCT:-0.5}" --max-tilt-share "${MAX_TILT_SHARE:-0.02}"
                --no-limit-cycle --no-refusals)
        # MAX_DRAG_MISMATCH=none: no drag check (a hover has no speed to measure drag at).
        if [ "${MAX_DRAG_MISMATCH:-}" != none ]; then
            bounds+=(--max-drag-mismatch "${MAX_DRAG_MISMATCH:-0.25}")
        fi ;;
    ardupilot)
        kit=../shared/ardupilot-sitl
        fly=(--config configs/scenarios/sitl-ardupilot.toml --set-guid-options)
        report=()
        bounds=(--max-rms "${MAX_RMS:-0.15}" --max-err "${MAX_ERR:-0.3}" --no-limit-cycle --no-refusals) ;;
esac
[ -x "$kit/fly.sh" ] || { echo "sitl_flight: $kit/fly.sh not found" >&2; exit 2; }
[ -x "$bin" ] || { echo "sitl_flight: $bin not built" >&2; exit 2; }
mkdir -p "$out"
set +e
"$kit/fly.sh" -o "$out" -t 300 "${params[@]}" -- "$bin" fly "${fly[@]}" \
    --trajectory "${TRAJECTORY:-paper}" --duration "${DURATION:-40}" --log "$out/flight.csv" >"$out/summary.txt" 2>"$out/bridge.log"
rc=$?
set -e
cat "$out/summary.txt"
if [ $rc -ne 0 ]; then
    echo "sitl_flight ($ap): the flight failed (exit $rc); last lines of $out/bridge.log:" >&2
    tail -n 20 "$out/bridge.log" >&2
    exit 1
fi
"$bin" report "$out/flight.csv" --out "$out/report" "${report[@]}" --json "$out/report.json" \
    | grep -v '\.png$'
python3 scripts/flight_checks.py "$out" "${bounds[@]}"

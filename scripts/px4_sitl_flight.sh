#!/usr/bin/env bash
# Fly the paper trajectory (40 s) on real PX4 SITL (../shared/px4-sih, SIH quadrotor) and check
# the flight against issue 10's bounds. Run by scripts/check.sh; usable by hand:
#   scripts/px4_sitl_flight.sh [OUTDIR] [-p NAME=VALUE ...]     (e.g. -p SIH_MASS=1.5)
# Needs root (fly.sh makes a network namespace) and a built adp-bridge ($ADP_BRIDGE, default
# target/debug/adp-bridge). Bounds: the flight completes, lands and disarms; over the track
# phase RMS ≤ $MAX_RMS m (0.30), max ≤ $MAX_ERR m (0.6), the horizontal command about its 1 s
# average ≤ $MAX_FLUCT m/s² RMS (0.5), tilt-limited steps ≤ $MAX_TILT_SHARE (0.02), no limit
# cycle; the ESO's δ̂ within $MAX_DRAG_MISMATCH (0.25) of SIH's drag −(SIH_KDV/SIH_MASS)·v.
set -euo pipefail
cd "$(dirname "$0")/.."
kit=../shared/px4-sih
out=${1:-out/ci-px4}
shift || true
bin=${ADP_BRIDGE:-target/debug/adp-bridge}
kdv=1.0; mass=1.0
params=()
while [ $# -gt 0 ]; do
    case $1 in
        -p) params+=(-p "$2")
            case $2 in SIH_KDV=*) kdv=${2#*=} ;; SIH_MASS=*) mass=${2#*=} ;; esac
            shift 2 ;;
        *) echo "usage: $0 [OUTDIR] [-p NAME=VALUE]..." >&2; exit 2 ;;
    esac
done
[ -x "$kit/fly.sh" ] || { echo "px4_sitl_flight: $kit/fly.sh not found" >&2; exit 2; }
[ -x "$bin" ] || { echo "px4_sitl_flight: $bin not built" >&2; exit 2; }
mkdir -p "$out"
set +e
"$kit/fly.sh" -o "$out" -t 300 "${params[@]}" -- "$bin" fly --connect udpin:127.0.0.1:14540 \
    --trajectory paper --duration 40 --log "$out/flight.csv" >"$out/summary.txt" 2>"$out/bridge.log"
rc=$?
set -e
cat "$out/summary.txt"
if [ $rc -ne 0 ]; then
    echo "px4_sitl_flight: the flight failed (exit $rc); last lines of $out/bridge.log:" >&2
    tail -n 20 "$out/bridge.log" >&2
    exit 1
fi
drag=$(python3 -c "print($kdv / $mass)")
"$bin" report "$out/flight.csv" --out "$out/report" --drag-per-s "$drag" --json "$out/report.json" \
    | grep -v '\.png$'
python3 - "$out" <<'PY'
import json, os, sys
out = sys.argv[1]
r = json.load(open(os.path.join(out, "report.json")))
summary = open(os.path.join(out, "summary.txt")).read()
env = lambda k, d: float(os.environ.get(k, d))
checks = [
    ("outcome Completed", "outcome: Completed" in summary),
    ("landed and disarmed", "armed false, landed OnGround" in summary),
    (f"RMS {r['rms_m']:.3f} m <= {env('MAX_RMS', 0.30)}", r["rms_m"] <= env("MAX_RMS", 0.30)),
    (f"max {r['max_m']:.3f} m <= {env('MAX_ERR', 0.6)}", r["max_m"] <= env("MAX_ERR", 0.6)),
    (f"command fluctuation {r['fluctuation_m_s2']:.3f} m/s2 <= {env('MAX_FLUCT', 0.5)}",
     r["fluctuation_m_s2"] <= env("MAX_FLUCT", 0.5)),
    (f"tilt-limited {100 * r['tilt_limited_share']:.1f} % <= {100 * env('MAX_TILT_SHARE', 0.02):.0f} %",
     r["tilt_limited_share"] <= env("MAX_TILT_SHARE", 0.02)),
    ("no limit cycle", not r["limit_cycle"]),
    (f"drag mismatch {100 * r['drag']['mismatch']:.1f} % <= {100 * env('MAX_DRAG_MISMATCH', 0.25):.0f} %",
     r["drag"]["mismatch"] <= env("MAX_DRAG_MISMATCH", 0.25)),
]
bad = [c for c, ok in checks if not ok]
for c, ok in checks:
    print(("ok   " if ok else "FAIL ") + c)
sys.exit(1 if bad else 0)
PY

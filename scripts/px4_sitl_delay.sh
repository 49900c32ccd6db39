#!/usr/bin/env bash
# The delay table's PX4 SITL rows (issue 18): the paper trajectory on real PX4 SITL
# (../shared/px4-sih), clean and through scripts/delay_proxy.py (100 ± 50 ms each way, FIFO,
# seeded), at 50 and 100 Hz position streams (link.telemetry_rate_hz), the bridge on its defaults:
#   scripts/px4_sitl_delay.sh [OUTDIR] [RATES] [DURATION_S]     (default out/px4-delay "50 100" 40)
# Prints one table row per rate: clean RMS, delayed RMS, ratio, and the delayed flight's
# tilt-limited share and the proxy's applied delays. Needs root (fly.sh) and a built adp-bridge
# ($ADP_BRIDGE, default target/release/adp-bridge). Delays: $DELAY_MS (100), $JITTER_MS (50),
# $SEED (1). Exit 1 if a flight fails or a delayed RMS exceeds $MAX_RATIO (3) × its clean RMS.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/px4-delay}
rates=${2:-50 100}
dur=${3:-40}
bin=${ADP_BRIDGE:-target/release/adp-bridge}
kit=../shared/px4-sih
delay=${DELAY_MS:-100}; jitter=${JITTER_MS:-50}; seed=${SEED:-1}; max_ratio=${MAX_RATIO:-3}
[ -x "$kit/fly.sh" ] || { echo "px4_sitl_delay: $kit/fly.sh not found" >&2; exit 2; }
[ -x "$bin" ] || { echo "px4_sitl_delay: $bin not built" >&2; exit 2; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
bin=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
proxy=$(pwd)/scripts/delay_proxy.py

# rms KEY FILE: the summary's RMS (m) and tilt-limited steps from `report --json`.
metrics() {
    python3 - "$1" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))
def find(d, *names):
    for n in names:
        if n in d:
            return d[n]
    for v in d.values():
        if isinstance(v, dict):
            x = find(v, *names)
            if x is not None:
                return x
    return None
rms = find(r, "rms_m", "rms")
tilt = find(r, "tilt_limited_share", "tilt_share")
print(f"{rms} {tilt}")
EOF
}

fly() { # fly NAME RATE delayed|clean
    local name=$1 rate=$2 kind=$3 dir="$out/$1"
    mkdir -p "$dir"
    printf '[link]\ntelemetry_rate_hz = %s\n' "$rate" >"$dir/link.toml"
    local cmd
    if [ "$kind" = delayed ]; then
        cmd="python3 $proxy --listen 127.0.0.1:14540 --bridge 127.0.0.1:14640 --delay-ms $delay \
--jitter-ms $jitter --seed $seed 2>$dir/proxy.log & P=\$!; \
$bin fly --config $dir/link.toml --connect udpin:127.0.0.1:14640 --trajectory paper \
--duration $dur --log $dir/flight.csv; R=\$?; kill -TERM \$P; wait \$P; exit \$R"
    else
        cmd="$bin fly --config $dir/link.toml --connect udpin:127.0.0.1:14540 --trajectory paper \
--duration $dur --log $dir/flight.csv"
    fi
    if ! "$kit/fly.sh" -o "$dir" -t 300 -- sh -c "$cmd" >"$dir/summary.txt" 2>"$dir/bridge.log"; then
        echo "px4_sitl_delay: $name failed; last lines of $dir/bridge.log:" >&2
        tail -n 20 "$dir/bridge.log" >&2
        return 1
    fi
    "$bin" report "$dir/flight.csv" --out "$dir/report" --json "$dir/report.json" >/dev/null
}

fail=0
echo "| vehicle | position stream | clean RMS | 100 ± 50 ms RMS | ratio | delayed: tilt-limited share, proxy |"
echo "|---|---|---|---|---|---|"
for rate in $rates; do
    fly "clean-$rate" "$rate" clean || { fail=1; continue; }
    fly "delayed-$rate" "$rate" delayed || { fail=1; continue; }
    read -r c _ < <(metrics "$out/clean-$rate/report.json")
    read -r d t < <(metrics "$out/delayed-$rate/report.json")
    p=$(grep -o 'autopilot -> bridge.*' "$out/delayed-$rate/proxy.log" | tr -d '\n')
    ratio=$(python3 -c "print(f'{$d / $c:.2f}')")
    echo "| PX4 SITL (SIH) | $rate Hz | $(printf %.3f "$c") m | $(printf %.3f "$d") m | ${ratio}× | $t; $p |"
    python3 -c "import sys; sys.exit(0 if $d <= $max_ratio * $c else 1)" || fail=1
done
exit $fail

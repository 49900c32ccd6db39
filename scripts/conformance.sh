#!/usr/bin/env bash
# Conformance of adp-sim against the real PX4: runs scripts/conformance.py's fixed MAVLink
# sequence against adp-sim (loopback, free-ish ports, --speed $SIM_SPEED) and against the PX4
# v1.17 SITL in ../shared/px4-sih (its fly.sh: private network namespace, needs root), prints
# the side-by-side table and fails on any difference not listed in
# scripts/conformance_known.toml. The simulator's manual, sim/README.md, shows this table
# (between the conformance markers): --update-readme rewrites it there, otherwise a stale copy
# fails the run.
#
#   PYTHON=.venv/bin/python scripts/conformance.sh [--update-readme]
#
# Env: PYTHON (default .venv/bin/python), ADP_SIM (a built adp-sim; default: cargo build),
# PX4_SIH (default ../shared/px4-sih), OUT (default target/conformance), SIM_SPEED (default 3),
# SIM_PORT / CLIENT_PORT (default 14880 / 14840). Without a usable PX4 kit (not root, or the
# kit missing) the PX4 side is the recording scripts/conformance_px4.json, and it says so.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-.venv/bin/python}
PX4_SIH=${PX4_SIH:-../shared/px4-sih}
OUT=${OUT:-target/conformance}
SIM_SPEED=${SIM_SPEED:-3}
SIM_PORT=${SIM_PORT:-14880}
CLIENT_PORT=${CLIENT_PORT:-14840}
UPDATE=0
[[ "${1:-}" == "--update-readme" ]] && UPDATE=1
mkdir -p "$OUT"

# $ADP_SIM (built if not given), SIM_PID, stop_sim and its trap.
source scripts/adp_sim_lib.sh

echo "=== conformance: adp-sim (--speed $SIM_SPEED)"
"$ADP_SIM" --bind "127.0.0.1:$SIM_PORT" --peer "127.0.0.1:$CLIENT_PORT" --speed "$SIM_SPEED" \
    >"$OUT/sim.log" 2>&1 &
SIM_PID=$!
sleep 0.3
timeout 300 "$PYTHON" scripts/conformance.py probe --url "udpin:127.0.0.1:$CLIENT_PORT" \
    --out "$OUT/sim.json" >"$OUT/sim-probe.log" 2>&1 || { cat "$OUT/sim-probe.log"; exit 1; }
stop_sim
tail -1 "$OUT/sim-probe.log"

echo "=== conformance: PX4 SITL ($PX4_SIH)"
PX4_JSON="$OUT/px4.json"
if [[ -x "$PX4_SIH/fly.sh" && $(id -u) -eq 0 ]]; then
    if ! timeout 600 "$PX4_SIH/fly.sh" -o "$OUT/px4" -t 420 -- "$PYTHON" scripts/conformance.py probe \
        --url udpin:127.0.0.1:14540 --out "$PX4_JSON" >"$OUT/px4-probe.log" 2>&1; then
        cat "$OUT/px4-probe.log"
        echo "conformance: the probe against PX4 failed (PX4's console: $OUT/px4/px4.log)" >&2
        exit 1
    fi
    tail -1 "$OUT/px4-probe.log"
else
    echo "conformance: no usable PX4 kit at $PX4_SIH (root needed): comparing with the recording scripts/conformance_px4.json"
    PX4_JSON=scripts/conformance_px4.json
fi

echo "=== conformance: comparison"
"$PYTHON" scripts/conformance.py compare --sim "$OUT/sim.json" --px4 "$PX4_JSON" --markdown "$OUT/table.md"

# sim/README.md shows this table, between the markers.
"$PYTHON" - "$OUT/table.md" "$UPDATE" sim/README.md <<'EOF'
import sys
table, update, doc = open(sys.argv[1]).read(), sys.argv[2] == "1", sys.argv[3]
begin, end = "<!-- conformance:begin -->\n", "<!-- conformance:end -->"
readme = open(doc).read()
i, j = readme.find(begin), readme.find(end)
if i < 0 or j < 0:
    sys.exit(f"conformance: {doc} has no conformance markers")
current = readme[i + len(begin):j]
if current == table:
    print(f"conformance: the table in {doc} is up to date")
elif update:
    open(doc, "w").write(readme[:i + len(begin)] + table + readme[j:])
    print(f"conformance: the table in {doc} updated")
else:
    sys.exit(f"conformance: the table in {doc} differs from this run's: "
             "scripts/conformance.sh --update-readme (and check the diff)")
EOF
if [[ "$PX4_JSON" == "$OUT/px4.json" && $UPDATE -eq 1 ]]; then
    cp "$OUT/px4.json" scripts/conformance_px4.json
fi

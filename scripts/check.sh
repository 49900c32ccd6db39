#!/usr/bin/env bash
# The project's whole test suite, exactly as CI runs it (.ci/run calls this script).
# Usage: scripts/check.sh        (from anywhere inside the repository)
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s (at %d s)\n' "$*" "$SECONDS"; }

step "cargo fmt --all --check"
cargo fmt --all --check

step "cargo clippy --workspace --all-targets -- -D warnings"
cargo clippy --workspace --all-targets -- -D warnings

step "layers (ARCHITECTURE.md): no forbidden import; core, reproduction and link without tokio, the daemon without adp-sim"
scripts/check_layers.sh

step "cargo test --workspace"
cargo test --workspace

step "docs: every relative link resolves, the docs' cheap commands still run (scripts/check_docs.sh)"
# The debug binaries cargo test built.
scripts/check_docs.sh

step "reproduce finishes and writes its JSON (test profile: deps optimised)"
# The binary `cargo test` built for the integration tests (CARGO_BIN_EXE_adp-bridge): the same
# features, so no second debug build.
test -x target/debug/adp-bridge
out=$(mktemp -d)
./target/debug/adp-bridge reproduce --out "$out/figures" --json "$out/reproduce.json"
test -s "$out/reproduce.json"
rm -rf "$out"

# The SITL flights, in two groups (one per kit), one after the other. The tools both need are
# installed first.
step "socat for the serial lines (Debian)"
command -v socat >/dev/null || { apt-get update -qq && apt-get install -y -qq socat; }

step "Python tools for the SITL and mission scripts (pymavlink, MAVSDK-Python: a project-local venv from PyPI)"
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r scripts/requirements.txt
export PYTHON="$PWD/.venv/bin/python" ADP_SIM="$PWD/target/debug/adp-sim"

px4_group() {
    step "real PX4 SITL: the paper trajectory on ../shared/px4-sih, bounds of issue 10"
    px4out=$(mktemp -d)
    scripts/px4_sitl_flight.sh "$px4out/px4"   # on failure its logs stay in $px4out
    rm -rf "$px4out"

    step "real PX4 SITL: a 20 s hover, issue 10's hover bound as decided (RMS ≤ 0.15 m, fluctuation ≤ 0.5 m/s², no tilt limit)"
    px4out=$(mktemp -d)
    scripts/px4_sitl_hover.sh "$px4out/px4-hover"   # on failure its logs stay in $px4out
    rm -rf "$px4out"

    step "adp-sim against the real PX4 SITL: scripts/conformance.sh (fails on an unlisted difference)"
    scripts/conformance.sh

    step "pymavlink and MAVSDK missions against adp-sim"
    scripts/run_missions.sh
}

ardupilot_group() {
    step "real ArduPilot SITL: the paper trajectory on ../shared/ardupilot-sitl right after boot (default parameters, float traps on, --set-guid-options), bounds of issue 14"
    apout=$(mktemp -d)
    scripts/ardupilot_sitl_flight.sh "$apout/ap"   # on failure its logs stay in $apout
    # The serial flights' bounds are this TCP flight's RMS × 1.5 (921600) and × 2 (115200).
    tcp_rms=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["rms_m"])' "$apout/ap/report.json")
    rm -rf "$apout"

    step "real ArduPilot SITL through a 33 m GPS glitch (SIM_GPS1_GLTCH_X from a second client on SERIAL1): estimator resets re-anchored, bounds of issue 18"
    glout=$(mktemp -d)
    scripts/ardupilot_sitl_glitch.sh "$glout/ap"   # on failure its logs stay in $glout
    rm -rf "$glout"

    step "real ArduPilot SITL killed while the bridge waits for it: the dead link named within 1 s (issue 14)"
    killout=$(mktemp -d)
    scripts/ardupilot_sitl_killed.sh "$killout/ap"   # on failure its logs stay in $killout
    rm -rf "$killout"

    for run in 921600:1.5 115200:2; do
        baud=${run%%:*}; factor=${run#*:}
        step "real ArduPilot SITL over a serial line at $baud baud (SERIAL2 on a pty, held to the byte rate by scripts/serial_relay.py; the link budget chooses the rates): RMS ≤ $factor × the TCP flight's, issue 22"
        serout=$(mktemp -d)
        MAX_RMS=$(python3 -c "print(round($factor * $tcp_rms, 4))") \
            scripts/ardupilot_sitl_serial.sh "$baud" "$serout/ap"   # on failure its logs stay in $serout
        rm -rf "$serout"
    done
}

# One group after the other: flown side by side (the kits have separate locks) they took 384 s
# instead of 677 s, but two fresh-clone runs of three then failed on timing in the PX4 group's
# conformance probe and in the killed-SITL check, with both SITLs, two bridges and the serial
# relay on two cores. Sequential is what held in every run before.
px4_group
ardupilot_group

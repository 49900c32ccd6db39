#!/usr/bin/env bash
# The project's whole test suite, exactly as CI runs it (.ci/run calls this script).
# Usage: scripts/check.sh        (from anywhere inside the repository)
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s (at %d s)\n' "$*" "$SECONDS"; }

step "cargo fmt --all --check"
cargo fmt --all --check

# The SITL flights are wall-clock bound (≈ 15 min, half a core: PX4 SIH, a bridge, a proxy),
# the builds are CPU bound (≈ 13 min of both cores from a fresh clone). So: build the binaries
# the flights fly first, start the flights, and build everything else beside them at nice 19
# (CFS gives a nice-19 task ≈ 1.5 % of a core a nice-0 task wants: the flights keep their
# timing); the tests run once both are done, with only the light adp-sim missions beside them
# (their own flights are wall-clock too). The flights fly a copy of the binaries (cargo test relinks
# target/debug/adp-bridge with the dev-dependencies' features while they run).
step "cargo build --workspace --bins (what the SITL flights and the mission scripts fly)"
cargo build --workspace --bins
bins=$(mktemp -d)
sitl_log="$bins/sitl.log"
cp target/debug/adp-bridge target/debug/adp-sim "$bins/"
export ADP_BRIDGE="$bins/adp-bridge" ADP_SIM="$bins/adp-sim"
# The tools the SITL flights need, installed first.
step "socat for the serial lines (Debian)"
command -v socat >/dev/null || { apt-get update -qq && apt-get install -y -qq socat; }

step "Python tools for the SITL and mission scripts (pymavlink, MAVSDK-Python: a project-local venv from PyPI)"
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r scripts/requirements.txt
export PYTHON="$PWD/.venv/bin/python"

px4_group() {
    step "real PX4 SITL: the paper trajectory on ../shared/px4-sih, bounds of issue 10"
    px4out=$(mktemp -d)
    scripts/px4_sitl_flight.sh "$px4out/px4"   # on failure its logs stay in $px4out
    rm -rf "$px4out"

    step "real PX4 SITL: a 20 s hover, issue 10's hover bound as decided (RMS ≤ 0.15 m, fluctuation ≤ 0.5 m/s², no tilt limit)"
    px4out=$(mktemp -d)
    scripts/px4_sitl_hover.sh "$px4out/px4-hover"   # on failure its logs stay in $px4out
    rm -rf "$px4out"

    step "real PX4 SITL over a serial line (PX4's serial MAVLink instance on a pty held to 921600 baud), unplugged for 0.5 s mid-track and plugged back in: reopened, ridden through, resumed; issue 22"
    px4out=$(mktemp -d)
    scripts/px4_sitl_serial.sh "$px4out/px4-serial"   # on failure its logs stay in $px4out
    rm -rf "$px4out"

    step "adp-sim against the real PX4 SITL: scripts/conformance.sh (fails on an unlisted difference)"
    scripts/conformance.sh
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

    step "real ArduPilot SITL behind MAVProxy with its default settings (4 Hz stream requests every 15 s), beside a GCS reading every parameter and the mission while armed: issue 22.3"
    rtout=$(mktemp -d)
    scripts/ardupilot_sitl_router.sh "$rtout/ap"   # on failure its logs stay in $rtout
    rm -rf "$rtout"
}

# adp-sim only, no kit: flown beside `cargo test` (below).
missions_group() {
    step "pymavlink and MAVSDK missions against adp-sim"
    scripts/run_missions.sh
}

service_group() {
    step "the Debian package and its service (scripts/deb_smoke.sh, issue 22): build, dpkg -i, the unit's ExecStart against adp-sim started 20 s later, idle, SIGUSR1 flies and lands, SIGTERM exits 0, purge"
    ADP_BRIDGE_BIN="$ADP_BRIDGE" scripts/deb_smoke.sh
}

# One group after the other: flown side by side (the kits have separate locks) they took 384 s
# instead of 677 s, but two fresh-clone runs of three then failed on timing in the PX4 group's
# conformance probe and in the killed-SITL check, with both SITLs, two bridges and the serial
# relay on two cores. Sequential is what held in every run before.
step "the SITL flights start, in the background (their log follows the tests): PX4 (flight, hover, serial, conformance), then ArduPilot (flight, glitch, killed, serial at 921600 and 115200, behind MAVProxy)"
( px4_group; ardupilot_group ) > "$sitl_log" 2>&1 &
sitl_pid=$!
side_pid=""
# Whatever fails below, the flights are stopped (each fly.sh stops its SITL on TERM) and their
# log shown.
kill_tree() {
    local child
    for child in $(pgrep -P "$1" || true); do kill_tree "$child"; done
    kill -TERM "$1" 2>/dev/null || true
}
stop_bg() { # PID LOG WHAT
    if [[ -n "$1" ]] && kill -0 "$1" 2>/dev/null; then
        kill_tree "$1"
        wait "$1" 2>/dev/null || true
        echo "(the $3 were stopped; their log so far:)"
        cat "$2"
    fi
}
stop_all() {
    stop_bg "$sitl_pid" "$sitl_log" "SITL flights"
    stop_bg "$side_pid" "$side_log" "adp-sim missions and the service check"
}
side_log="$bins/side.log"
trap stop_all EXIT

step "cargo clippy --workspace --all-targets -- -D warnings (nice 19, beside the flights)"
nice -n 19 cargo clippy --workspace --all-targets -- -D warnings

step "layers (ARCHITECTURE.md): no forbidden import; core, reproduction and link without tokio, the daemon without adp-sim (nice 19)"
nice -n 19 scripts/check_layers.sh

step "cargo test --workspace --no-run (nice 19: the test binaries, built beside the flights)"
nice -n 19 cargo test --workspace --no-run

step "waiting for the SITL flights"
sitl_rc=0
wait "$sitl_pid" || sitl_rc=$?
cat "$sitl_log"
if [ "$sitl_rc" -ne 0 ]; then
    echo "the SITL flights failed (exit $sitl_rc): see their log above" >&2
    exit "$sitl_rc"
fi

# The adp-sim missions and the .deb's service check fly adp-sim on the wall clock with
# generous timeouts and take little CPU (a sim, a client, a bridge); `cargo test` spends most of
# its time waiting on its own wall-clock flights (≈ 15 % of a core) and holds under two busy
# loops (issue 21). So they run side by side, on the machine the SITL flights have left.
step "the adp-sim missions (pymavlink, MAVSDK), then the .deb's service on adp-sim, in the background beside cargo test (their log follows it)"
( missions_group; service_group ) > "$side_log" 2>&1 &
side_pid=$!

step "cargo test --workspace"
cargo test --workspace

step "waiting for the adp-sim missions and the service check"
side_rc=0
wait "$side_pid" || side_rc=$?
trap - EXIT
cat "$side_log"
rm -rf "$bins"
if [ "$side_rc" -ne 0 ]; then
    echo "the adp-sim missions or the service check failed (exit $side_rc): see their log above" >&2
    exit "$side_rc"
fi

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


#!/usr/bin/env bash
# CI smoke test of the Debian package and its service (issue 22, item 4), without systemctl:
# build the .deb (scripts/build_deb.sh), install it (dpkg -i: needs root), check the files
# landed (and that `systemd-analyze verify` accepts the unit, where it exists), then run the
# unit's ExecStart line with the unit's environment against adp-sim on loopback, the sim
# started 20 s after the service:
#   the service waits (JSON log lines), a MAV_CMD_MISSION_START from a pymavlink client before
#   the sim is up is answered TEMPORARILY_REJECTED; the sim comes, the service idles (5 s: the
#   sim stays disarmed); SIGUSR1 → the hover mission of the packaged config flies, lands,
#   disarms, the service idles again; SIGTERM → exit 0. Then the package is purged.
# Always stops what it starts (trap), and purges the package it installed.
#
#   sudo scripts/deb_smoke.sh
# Env: ADP_BRIDGE_BIN (packaged binary; default target/debug/adp-bridge, built if missing),
# ADP_SIM (default target/debug/adp-sim, built if missing), PYTHON (default .venv/bin/python,
# with pymavlink), SIM_SPEED (default 2), OUT (logs kept on failure; default a temp dir).
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'deb_smoke (%d s): %s\n' "$SECONDS" "$*"; }
fail() { say "FAILED: $*" >&2; exit 1; }

[[ $(id -u) -eq 0 ]] || { echo "deb_smoke: needs root (dpkg -i)" >&2; exit 2; }
if dpkg-query -W -f='${Status}' adp-bridge 2>/dev/null | grep -q 'ok installed'; then
    echo "deb_smoke: adp-bridge is already installed here: not touching it" >&2
    exit 2
fi
PYTHON=${PYTHON:-.venv/bin/python}
SIM_SPEED=${SIM_SPEED:-2}
if [[ -z "${ADP_BRIDGE_BIN:-}" ]]; then
    [[ -x target/debug/adp-bridge ]] || cargo build -q --bin adp-bridge
    ADP_BRIDGE_BIN=target/debug/adp-bridge
fi
export ADP_BRIDGE_BIN
# $ADP_SIM (built if not given), SIM_PID, stop_sim.
source scripts/adp_sim_lib.sh
out=${OUT:-$(mktemp -d)}
mkdir -p "$out"

SVC_PID=""
installed=0
ok=0
cleanup() {
    if [[ -n "$SVC_PID" ]]; then
        kill -TERM "$SVC_PID" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$SVC_PID" 2>/dev/null || break; sleep 0.1; done
        kill -KILL "$SVC_PID" 2>/dev/null || true
        wait "$SVC_PID" 2>/dev/null || true
    fi
    stop_sim
    if [[ $installed -eq 1 ]]; then dpkg --purge adp-bridge >/dev/null || true; fi
    if [[ $ok -eq 1 && -z "${OUT:-}" ]]; then
        rm -rf "$out"
    elif [[ $ok -ne 1 ]]; then
        echo "deb_smoke: logs in $out" >&2
        tail -n 30 "$out/service.log" >&2 2>/dev/null || true
    fi
}
trap cleanup EXIT INT TERM

# Two free loopback UDP ports: the service's and the sim's.
read -r BRIDGE_PORT SIM_PORT < <(python3 -c '
import socket
s = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*(x.getsockname()[1] for x in s))')

say "building the package from $ADP_BRIDGE_BIN"
deb=$(scripts/build_deb.sh "$out/deb" | tail -n 1)
dpkg-deb -c "$deb" >"$out/contents.txt"
for f in ./usr/bin/adp-bridge ./usr/lib/systemd/system/adp-bridge.service \
    ./etc/adp-bridge/bridge.toml ./usr/share/doc/adp-bridge/hardware.md; do
    grep -q " $f\$" "$out/contents.txt" || fail "$deb lacks $f"
done
say "$(basename "$deb"): $(du -h "$deb" | cut -f1), $(wc -l <"$out/contents.txt") entries"

dpkg -i "$deb" >"$out/dpkg.log" 2>&1 || { cat "$out/dpkg.log" >&2; fail "dpkg -i"; }
installed=1
unit=/usr/lib/systemd/system/adp-bridge.service
test -x /usr/bin/adp-bridge || fail "/usr/bin/adp-bridge not installed"
test -s /etc/adp-bridge/bridge.toml || fail "/etc/adp-bridge/bridge.toml not installed"
test -s "$unit" || fail "$unit not installed"
grep -qx /etc/adp-bridge/bridge.toml /var/lib/dpkg/info/adp-bridge.conffiles \
    || fail "bridge.toml is not a conffile"
say "installed: $(/usr/bin/adp-bridge --version)"
if command -v systemd-analyze >/dev/null; then
    systemd-analyze verify --man=no "$unit" >"$out/verify.log" 2>&1 \
        || { cat "$out/verify.log" >&2; fail "systemd-analyze verify $unit"; }
    say "systemd-analyze verify $unit: ok"
fi

# The unit's command and environment, as systemd would run them; the installed config with
# the link pointed at the sim's loopback port, its clock and the log moved to $out.
exec_start=$(sed -n 's/^ExecStart=//p' "$unit")
mapfile -t unit_env < <(sed -n 's/^Environment=//p' "$unit")
[[ -n "$exec_start" && ${#unit_env[@]} -gt 0 ]] || fail "no ExecStart / Environment in $unit"
{
    echo "time_scale = $SIM_SPEED"
    sed -e "s|^connect = .*|connect = \"udpin:127.0.0.1:$BRIDGE_PORT\"|" \
        -e "s|^log = .*|log = \"$out/flight.csv\"|" /etc/adp-bridge/bridge.toml
} >"$out/bridge.toml"
say "ExecStart=$exec_start (${unit_env[*]}, ADP_BRIDGE_CONFIG=$out/bridge.toml)"
# shellcheck disable=SC2086 # ExecStart is a command line: split as systemd does
env "${unit_env[@]}" ADP_BRIDGE_CONFIG="$out/bridge.toml" $exec_start >"$out/service.log" 2>&1 &
SVC_PID=$!

# The service's JSON log lines: `logged TEXT` is true once a line's message starts with TEXT.
logged() {
    python3 - "$out/service.log" "$1" <<'EOF'
import json, sys
for line in open(sys.argv[1], errors="replace"):
    try:
        msg = json.loads(line).get("fields", {}).get("message", "")
    except ValueError:
        continue
    if msg.startswith(sys.argv[2]):
        sys.exit(0)
sys.exit(1)
EOF
}
count() { grep -c "\"message\":\"$1" "$out/service.log" || true; }
wait_logged() { # TEXT SECONDS
    local end=$((SECONDS + $2))
    until logged "$1"; do
        kill -0 "$SVC_PID" 2>/dev/null || fail "the service exited while waiting for \"$1\""
        ((SECONDS < end)) || fail "no \"$1\" within $2 s"
        sleep 0.2
    done
}

wait_logged "waiting for the autopilot" 10
say "the service waits for the autopilot; a trigger now:"
"$PYTHON" scripts/deb_smoke_client.py start --to "127.0.0.1:$BRIDGE_PORT" \
    --expect TEMPORARILY_REJECTED || fail "MISSION_START before the autopilot"
t_sim=$((SECONDS + 20))
while ((SECONDS < t_sim)); do
    kill -0 "$SVC_PID" 2>/dev/null || fail "the service exited before the autopilot came"
    sleep 0.5
done
logged "autopilot heard" && fail "heard an autopilot before there was one"
say "starting adp-sim (--speed $SIM_SPEED) 20 s after the service"
"$ADP_SIM" --bind "127.0.0.1:$SIM_PORT" --peer "127.0.0.1:$BRIDGE_PORT" --speed "$SIM_SPEED" \
    >"$out/sim.log" 2>&1 &
SIM_PID=$!
wait_logged "idle: waiting for the trigger" 30
say "idle; watching the sim for 5 s"
"$PYTHON" scripts/deb_smoke_client.py watch --sim "127.0.0.1:$SIM_PORT" --seconds 5 \
    --expect-disarmed || fail "the sim armed while the service idled"
logged "armed" && fail "the service armed while idle"

say "SIGUSR1 (systemctl kill -s USR1 adp-bridge)"
kill -USR1 "$SVC_PID"
wait_logged "mission starting" 10
wait_logged "armed" 60
wait_logged "mission ended; idle again" 180
grep '"message":"mission ended; idle again"' "$out/service.log" | grep -q '"outcome":"Completed"' \
    || fail "the mission did not complete: $(grep '"mission ended' "$out/service.log")"
logged "disarmed; mission complete" || fail "no disarm after the landing"
end=$((SECONDS + 30))
until [[ $(count "idle: waiting for the trigger") -ge 2 ]]; do
    ((SECONDS < end)) || fail "not idle again within 30 s of the mission's end"
    sleep 0.2
done
"$PYTHON" scripts/deb_smoke_client.py watch --sim "127.0.0.1:$SIM_PORT" --seconds 2 \
    --expect-disarmed || fail "the sim is still armed after the mission"
say "mission flown, landed, disarmed; idle again"

kill -TERM "$SVC_PID"
rc=0
wait "$SVC_PID" || rc=$?
SVC_PID=""
[[ $rc -eq 0 ]] || fail "SIGTERM while idle: exit $rc (want 0)"
logged "adp-bridge serve stopped" || fail "no stop line"
stop_sim
dpkg --purge adp-bridge >"$out/dpkg.log" 2>&1 || { cat "$out/dpkg.log" >&2; fail "dpkg --purge"; }
installed=0
test ! -e /usr/bin/adp-bridge || fail "/usr/bin/adp-bridge left after the purge"
test ! -e /etc/adp-bridge/bridge.toml || fail "/etc/adp-bridge/bridge.toml left after the purge"
ok=1
say "OK: installed, waited, idled, flew on SIGUSR1, idled, stopped with exit 0, purged"

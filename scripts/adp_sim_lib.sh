# Sourced (not run) by scripts/run_missions.sh and scripts/conformance.sh: the adp-sim binary
# and stopping the one started. After sourcing: $ADP_SIM is a built adp-sim (as given, else
# `cargo build`), `SIM_PID=$!` after starting it in the background, and the trap stops it on
# exit; `stop_sim` stops it earlier (TERM, up to 5 s, then KILL).

if [[ -z "${ADP_SIM:-}" ]]; then
    cargo build -q -p adp-sim --bin adp-sim
    ADP_SIM=target/debug/adp-sim
fi

SIM_PID=""
stop_sim() {
    if [[ -n "$SIM_PID" ]]; then
        kill -TERM "$SIM_PID" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$SIM_PID" 2>/dev/null || break; sleep 0.1; done
        kill -KILL "$SIM_PID" 2>/dev/null || true
        wait "$SIM_PID" 2>/dev/null || true
        SIM_PID=""
    fi
}
trap stop_sim EXIT INT TERM

#!/usr/bin/env bash
# The layers of ARCHITECTURE.md, enforced: fails on a forbidden import (run by scripts/check.sh).
#   1. source rules: what each room's files may not name (grep, comments excluded);
#   2. build rules: the control core, the reproduction and `link` build without tokio, and the
#      daemon without the simulator (cargo check / cargo tree on the feature combinations).
set -euo pipefail
cd "$(dirname "$0")/.."
fail=0

# forbid ROOM REGEX WHY: no non-comment line of ROOM's .rs files may match REGEX.
forbid() {
    local room=$1 regex=$2 why=$3 hits
    hits=$(grep -rnE --include='*.rs' "$regex" "$room" | grep -vE '^[^:]+:[0-9]+:\s*//' || true)
    if [ -n "$hits" ]; then
        echo "forbidden import in $room ($why):"
        echo "$hits" | sed 's/^/  /'
        fail=1
    fi
}

io='\b(tokio|mavlink)::|std::net|std::time::(Instant|SystemTime)|std::thread'
forbid src/control "$io|crate::(link|app|transport|reproduce|offline)" "sans-IO core: no tokio, mavlink, sockets, clocks or shell"
forbid src/link '\btokio::|crate::(app|transport)|adp_sim' "pure MAVLink glue: no tokio, no shell, no simulator"
forbid src/transport 'crate::app|adp_sim' "transports: no mission logic, no simulator"

forbid src/offline/diagnose.rs "$io|crate::(link|app|transport)" "the diagnosis is pure"
# The simulator: physics sans-IO and MAVLink-free; the vehicle sans-IO (only server.rs and
# main.rs touch sockets, threads and the wall clock).
for f in plant disturbance quadrotor poscontrol frames streams; do
    forbid "sim/src/$f.rs" "$io|crate::(vehicle|server|config|codec|signing)" "adp-sim physics: sans-IO, no MAVLink"
done
forbid sim/src/vehicle '\btokio::|std::net|std::time::(Instant|SystemTime)|std::thread|crate::server' "adp-sim vehicle: a sans-IO state machine (mavlink types are its vocabulary)"
forbid src/reproduce '\b(tokio|mavlink)::|crate::(link|app|transport)' "the reproduction is offline"
# `demo` is a leaf: only main.rs may use it (no cycles through it).
hits=$(grep -rnE --include='*.rs' 'demo::' src | grep -vE '^src/main.rs:|^src/app/demo.rs:|^[^:]+:[0-9]+:\s*//' || true)
if [ -n "$hits" ]; then echo "only main.rs may use app::demo:"; echo "$hits" | sed 's/^/  /'; fail=1; fi
# app/demo.rs is the one file of app that may name adp_sim: re-check the rest without it.
hits=$(grep -rnE --include='*.rs' 'adp_sim' src/app src/transport src/link | grep -vE '^src/app/demo.rs:|^[^:]+:[0-9]+:\s*//' || true)
[ -z "$hits" ] || { echo "adp_sim outside app/demo.rs:"; echo "$hits" | sed 's/^/  /'; fail=1; }

# No import cycle between two files of one folder (issue 20): one file owns what both need.
# The check first proves it can fail: a deliberate two-file cycle must be refused.
cyc=$(mktemp -d)
mkdir -p "$cyc/src/app"
printf 'pub mod a;\npub mod b;\n' > "$cyc/src/app/mod.rs"
printf 'use super::b::B;\npub struct A;\n' > "$cyc/src/app/a.rs"
printf 'use crate::app::a::A;\npub struct B;\n' > "$cyc/src/app/b.rs"
if python3 scripts/import_cycles.py --crate-root "$cyc/src" > /dev/null; then
    echo "import_cycles.py passed a deliberate cycle (src/app/a.rs ↔ b.rs)"; fail=1
fi
rm -rf "$cyc"
python3 scripts/import_cycles.py --crate-root src --crate-root sim/src || fail=1
# No function over 100 lines outside tests (issue 20): split into named steps.
python3 scripts/long_functions.py src sim/src > /dev/null || { python3 scripts/long_functions.py src sim/src; fail=1; }

# Build rules.
cargo check -q -p adp-bridge --lib --no-default-features
cargo check -q -p adp-bridge --lib --no-default-features --features reproduce
cargo check -q -p adp-bridge --lib --no-default-features --features link
cargo check -q -p adp-bridge --bin adp-bridge --no-default-features --features daemon
cargo check -q -p adp-sim --lib --no-default-features
tree() { cargo tree -q -p adp-bridge --no-default-features -e normal "$@"; }
if tree --features link | grep -qE '^\S*\s*tokio|[ ─]tokio v'; then
    echo "link pulls in tokio:"; tree --features link -i tokio || true; fail=1
fi
if tree --features reproduce | grep -qE '[ ─](tokio|mavlink) v'; then
    echo "the reproduction pulls in tokio or mavlink"; fail=1
fi
if tree --features daemon | grep -qE '[ ─]adp-sim v'; then
    echo "the daemon depends on adp-sim:"; tree --features daemon -i adp-sim || true; fail=1
fi
[ $fail -eq 0 ] && echo "layers: ok"
exit $fail

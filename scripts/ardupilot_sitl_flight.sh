#!/usr/bin/env bash
# The paper trajectory on real ArduPilot Copter SITL (../shared/ardupilot-sitl), started right
# after boot with default parameters (float traps on, no stream-rate parameter) and the
# bridge's GUID_OPTIONS opt-in, checked against issue 14's bounds:
#   scripts/ardupilot_sitl_flight.sh [OUTDIR] [-p NAME=VALUE ...]
# See scripts/sitl_flight.sh (the bounds, $ADP_BRIDGE, the env overrides).
exec "$(dirname "$0")/sitl_flight.sh" ardupilot "$@"

#!/usr/bin/env bash
# The paper trajectory on real PX4 SITL (../shared/px4-sih), checked against issue 10's bounds:
#   scripts/px4_sitl_flight.sh [OUTDIR] [-p NAME=VALUE ...]     (e.g. -p SIH_MASS=1.5)
# See scripts/sitl_flight.sh (the bounds, $ADP_BRIDGE, the env overrides).
exec "$(dirname "$0")/sitl_flight.sh" px4 "$@"

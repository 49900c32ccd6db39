#!/usr/bin/env bash
# A 20 s hover on real PX4 SITL (../shared/px4-sih), checked against issue 10's hover bound as
# decided (issue 18.6): RMS ≤ 0.15 m against PX4's own estimate (its EKF is 0.06–0.15 m off SIH's
# truth while hovering, so a tighter bound would measure the estimator), the horizontal command
# about its 1 s average ≤ 0.5 m/s² RMS, no tilt-limited step, no limit cycle:
#   scripts/px4_sitl_hover.sh [OUTDIR] [-p NAME=VALUE ...]
# See scripts/sitl_flight.sh ($ADP_BRIDGE, the env overrides).
export TRAJECTORY=hover DURATION=20
export MAX_RMS=${MAX_RMS:-0.15} MAX_ERR=${MAX_ERR:-0.6} MAX_FLUCT=${MAX_FLUCT:-0.5}
export MAX_TILT_SHARE=${MAX_TILT_SHARE:-0.0} MAX_DRAG_MISMATCH=none
exec "$(dirname "$0")/sitl_flight.sh" px4 "$@"

#!/usr/bin/env python3
"""Check a flight flown through an estimator glitch (scripts/ardupilot_sitl_glitch.sh):

    glitch_checks.py OUTDIR [--max-du 3.0] [--max-true-err 2.0] [--tilt-window 5]
                            [--min-resets 1]

OUTDIR holds summary.txt (the bridge's), flight.csv (its log) and truth.csv (the second
client's: ArduPilot's true state SIMSTATE / SIM_STATE with the latest LOCAL_POSITION_NED,
scripts/ardupilot_glitch.py). Checks, printing every figure:
  - the flight completes, lands and disarms (the summary);
  - the bridge saw at least --min-resets estimator resets (the log's `resets` column);
  - no tilt-limited step within --tilt-window s after a reset;
  - |Δu_cmd| between consecutive steps of the track phase <= --max-du m/s²;
  - the true path within --max-true-err m of the plan shifted by the resets: the logged plan
    (reported frame) less the re-anchoring offset, mapped to the true frame by the constant
    offset between ArduPilot's estimate and its truth measured before the glitch.
Exit 1 on a failed check.
"""

import argparse
import bisect
import csv
import math
import sys

R_EARTH = 6378137.0


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def fnum(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return math.nan


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--max-du", type=float, default=3.0)
    ap.add_argument("--max-true-err", type=float, default=2.0)
    ap.add_argument("--tilt-window", type=float, default=5.0)
    ap.add_argument("--min-resets", type=int, default=1)
    a = ap.parse_args()
    fails = []

    summary = open(f"{a.out}/summary.txt").read()
    completed = "outcome: Completed" in summary.splitlines()  # not "Completed (degraded: …)"
    ended = "at the end: armed false, landed OnGround" in summary
    print(f"glitch_checks: outcome Completed {completed}; at the end disarmed and on the ground {ended}")
    if not (completed and ended):
        fails.append("the flight did not complete, land and disarm")

    log = read_csv(f"{a.out}/flight.csv")
    t = [fnum(r["time_s"]) for r in log]
    vt = [int(r["vehicle_time_ms"]) for r in log]
    track = [r["phase"] == "track" for r in log]
    n = [int(r.get("resets", 0) or 0) for r in log]
    off = [[fnum(r.get(f"reset_d{k}", 0.0)) for k in "xyz"] for r in log]
    ref = [[fnum(r[f"ref_{k}"]) for k in "xyz"] for r in log]
    est = [[fnum(r[k]) for k in "xyz"] for r in log]
    uc = [[fnum(r[f"uc_{k}"]) for k in "xyz"] for r in log]
    tilt = [r["tilt_limited"] == "1" for r in log]

    resets = [i for i in range(1, len(log)) if n[i] > n[i - 1]]
    for i in resets:
        d = [off[i][k] - off[i - 1][k] for k in range(3)]
        print(f"glitch_checks: reset at {t[i]:.2f} s (vehicle {vt[i] / 1000:.2f} s, {log[i]['phase']}): "
              f"[{d[0]:.2f}, {d[1]:.2f}, {d[2]:.2f}] m ENU ({math.hypot(*d):.2f} m)")
    print(f"glitch_checks: {len(resets)} estimator resets seen by the bridge")
    if len(resets) < a.min_resets:
        fails.append(f"{len(resets)} resets seen, expected >= {a.min_resets}")

    track_tilt = sum(1 for i in range(len(log)) if track[i] and tilt[i])
    after = sum(1 for i in range(len(log))
                if tilt[i] and any(0 <= t[i] - t[j] <= a.tilt_window for j in resets))
    print(f"glitch_checks: tilt-limited steps: {track_tilt} in the track phase, {after} within "
          f"{a.tilt_window:.0f} s after a reset")
    if after > 0:
        fails.append(f"{after} tilt-limited steps after a reset")

    worst, worst_at = 0.0, math.nan
    worst_near = 0.0
    for i in range(1, len(log)):
        if not (track[i] and track[i - 1]):
            continue
        if not all(math.isfinite(x) for x in uc[i] + uc[i - 1]):
            continue
        du = math.dist(uc[i], uc[i - 1])
        if du > worst:
            worst, worst_at = du, t[i]
        if any(-1.0 <= t[i] - t[j] <= 3.0 for j in resets):
            worst_near = max(worst_near, du)
    print(f"glitch_checks: max |Δu_cmd| between steps: {worst:.2f} m/s² over the track phase "
          f"(at {worst_at:.2f} s), {worst_near:.2f} m/s² within [-1, +3] s of a reset "
          f"(bound {a.max_du})")
    if worst > a.max_du:
        fails.append(f"|Δu_cmd| {worst:.2f} > {a.max_du} m/s²")

    # The truth: SIMSTATE (lat/lon 1e-7°, 50 Hz) rows, SIM_STATE (altitude, 10 Hz) rows.
    truth = read_csv(f"{a.out}/truth.csv")
    hz = [r for r in truth if r["alt_m"] == "nan" and int(r["est_time_ms"]) > 0]
    vz = [r for r in truth if r["alt_m"] != "nan" and int(r["est_time_ms"]) > 0]
    if not hz or not vz:
        print("glitch_checks: no truth rows", file=sys.stderr)
        return 1
    lat0, lon0 = fnum(hz[0]["lat_deg"]), fnum(hz[0]["lon_deg"])
    coslat = math.cos(math.radians(lat0))

    def en(r):  # truth east, north (m) from lat/lon
        return ((fnum(r["lon_deg"]) - lon0) * math.pi / 180 * R_EARTH * coslat,
                (fnum(r["lat_deg"]) - lat0) * math.pi / 180 * R_EARTH)

    h_t = [int(r["est_time_ms"]) for r in hz]
    v_t = [int(r["est_time_ms"]) for r in vz]

    def truth_at(ms):
        k = bisect.bisect_left(h_t, ms)
        cand = [j for j in (k - 1, k) if 0 <= j < len(h_t)]
        j = min(cand, key=lambda j: abs(h_t[j] - ms))
        m = bisect.bisect_left(v_t, ms)
        cv = [q for q in (m - 1, m) if 0 <= q < len(v_t)]
        q = min(cv, key=lambda q: abs(v_t[q] - ms))
        if abs(h_t[j] - ms) > 30 or abs(v_t[q] - ms) > 120:
            return None
        e, nn = en(hz[j])
        return (e, nn, fnum(vz[q]["alt_m"]))

    # The estimate's frame against the truth's: the mean difference over the track phase
    # before the first reset (ENU; the estimate is what the log's x, y, z are).
    first = vt[resets[0]] if resets else max(vt) + 1
    glitch_on = [int(r["time_boot_ms"]) for r in truth if fnum(r["glitch_x"]) != 0.0]
    start_glitch = min(glitch_on) if glitch_on else first
    pairs = []
    for i in range(len(log)):
        if track[i] and vt[i] < min(first, start_glitch):
            tr = truth_at(vt[i])
            if tr is not None:
                pairs.append([est[i][k] - off[i][k] - tr[k] for k in range(3)])
    if not pairs:
        print("glitch_checks: no track rows before the glitch to align the truth with", file=sys.stderr)
        return 1
    c = [sum(p[k] for p in pairs) / len(pairs) for k in range(3)]
    worst_true, worst_t, compared = 0.0, math.nan, 0
    for i in range(len(log)):
        if not track[i] or not all(math.isfinite(x) for x in ref[i]):
            continue
        tr = truth_at(vt[i])
        if tr is None:
            continue
        plan = [ref[i][k] - off[i][k] - c[k] for k in range(3)]
        e = math.dist(plan, tr)
        compared += 1
        if e > worst_true:
            worst_true, worst_t = e, t[i]
    print(f"glitch_checks: true path (SIMSTATE/SIM_STATE) vs the plan shifted by the resets: max "
          f"{worst_true:.2f} m (at {worst_t:.2f} s) over {compared} track rows (frames aligned "
          f"by [{c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}] m over {len(pairs)} rows before the glitch; "
          f"bound {a.max_true_err} m)")
    if compared < 100:
        fails.append(f"only {compared} rows compared with the truth")
    if worst_true > a.max_true_err:
        fails.append(f"true path {worst_true:.2f} m off the plan")

    if fails:
        for f in fails:
            print(f"glitch_checks: FAIL: {f}", file=sys.stderr)
        return 1
    print("glitch_checks: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())

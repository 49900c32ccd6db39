#!/usr/bin/env python3
"""Check one SITL flight against bounds (scripts/sitl_flight.sh runs it for PX4 and ArduPilot).

    flight_checks.py OUTDIR [--max-rms M] [--max-err M] [--max-fluct M_S2] [--max-tilt-share F]
                     [--max-drag-mismatch F] [--no-limit-cycle] [--no-refusals]

Reads OUTDIR/summary.txt (adp-bridge fly's summary) and OUTDIR/report.json (adp-bridge report
--json). Always: the flight completed, landed and disarmed. Each option adds its check; all are
printed ("ok   ..." / "FAIL ..."); the exit status is 1 if any failed.
"""
import argparse
import json
import os
import re
import sys


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--max-rms", type=float)
    ap.add_argument("--max-err", type=float)
    ap.add_argument("--max-fluct", type=float)
    ap.add_argument("--max-tilt-share", type=float)
    ap.add_argument("--max-drag-mismatch", type=float)
    ap.add_argument("--no-limit-cycle", action="store_true")
    ap.add_argument("--no-refusals", action="store_true",
                    help="no DENIED or UNSUPPORTED answer to any command the bridge sent")
    a = ap.parse_args()
    r = json.load(open(os.path.join(a.out, "report.json")))
    summary = open(os.path.join(a.out, "summary.txt")).read()
    checks = [
        ("outcome Completed (not degraded, not held)", "outcome: Completed" in summary.splitlines()),
        ("landed and disarmed", "armed false, landed OnGround" in summary),
    ]
    if a.max_rms is not None:
        checks.append((f"RMS {r['rms_m']:.3f} m <= {a.max_rms}", r["rms_m"] <= a.max_rms))
    if a.max_err is not None:
        checks.append((f"max {r['max_m']:.3f} m <= {a.max_err}", r["max_m"] <= a.max_err))
    if a.max_fluct is not None:
        checks.append((f"command fluctuation {r['fluctuation_m_s2']:.3f} m/s2 <= {a.max_fluct}",
                       r["fluctuation_m_s2"] <= a.max_fluct))
    if a.max_tilt_share is not None:
        checks.append((f"tilt-limited {100 * r['tilt_limited_share']:.1f} % <= "
                       f"{100 * a.max_tilt_share:.0f} %",
                       r["tilt_limited_share"] <= a.max_tilt_share))
    if a.no_limit_cycle:
        checks.append(("no limit cycle", not r["limit_cycle"]))
    if a.max_drag_mismatch is not None:
        d = r.get("drag")
        checks.append((f"drag mismatch {100 * d['mismatch']:.1f} % <= {100 * a.max_drag_mismatch:.0f} %"
                       if d else "drag mismatch (no drag in the report)",
                       bool(d) and d["mismatch"] <= a.max_drag_mismatch))
    if a.no_refusals:
        m = re.search(r"^command answers: (.*)$", summary, re.M)
        counts = dict(re.findall(r"([A-Z_]+) (\d+)", m.group(1))) if m else {}
        denied, unsupported = int(counts.get("DENIED", -1)), int(counts.get("UNSUPPORTED", -1))
        checks.append((f"no DENIED or UNSUPPORTED answer ({m.group(0) if m else 'no command answers line'})",
                       denied == 0 and unsupported == 0))
    for c, ok in checks:
        print(("ok   " if ok else "FAIL ") + c)
    sys.exit(0 if all(ok for _, ok in checks) else 1)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""A ground station that takes the vehicle over mid-flight (issue 18.4's hand-over check).

    gcs_takeover.py [--connect URL] [--after S] [--land-after S] [--timeout S]

Connects as a GCS (sysid 255, compid 190; default `udpout:127.0.0.1:18570`, PX4 SITL's GCS
link), heartbeats at 1 Hz, waits until the vehicle is armed, then `--after` s later switches it
to Hold (PX4 AUTO_LOITER: DO_SET_MODE 1, 4, 3) and `--land-after` s after that commands
NAV_LAND; exits once the vehicle has disarmed (or at `--timeout`). Prints each step with the
vehicle's time_boot_ms.
"""
import argparse
import sys
import time

from pymavlink import mavutil


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", default="udpout:127.0.0.1:18570")
    ap.add_argument("--after", type=float, default=15.0)
    ap.add_argument("--land-after", type=float, default=5.0)
    ap.add_argument("--timeout", type=float, default=240.0)
    a = ap.parse_args()
    m = mavutil.mavlink_connection(a.connect, source_system=255, source_component=190)
    deadline = time.monotonic() + a.timeout
    last_hb = 0.0
    armed_at = held_at = landed_cmd_at = None
    boot_ms = 0
    M = mavutil.mavlink
    while time.monotonic() < deadline:
        now = time.monotonic()
        if now - last_hb >= 1.0:
            m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            last_hb = now
        msg = m.recv_match(blocking=True, timeout=0.2)
        if msg is None:
            continue
        t = msg.get_type()
        if hasattr(msg, "time_boot_ms"):
            boot_ms = msg.time_boot_ms
        if t != "HEARTBEAT" or msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            continue
        armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        if armed and armed_at is None:
            armed_at = now
            print(f"gcs: vehicle armed (time_boot_ms {boot_ms})", flush=True)
        if armed_at is not None and held_at is None and now - armed_at >= a.after:
            m.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0)
            held_at = now
            print(f"gcs: DO_SET_MODE Hold (AUTO_LOITER) sent (time_boot_ms {boot_ms})", flush=True)
        if held_at is not None and landed_cmd_at is None and now - held_at >= a.land_after:
            m.mav.command_long_send(1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, float("nan"), float("nan"),
                                    float("nan"), float("nan"))
            landed_cmd_at = now
            print(f"gcs: NAV_LAND sent (time_boot_ms {boot_ms})", flush=True)
        if landed_cmd_at is not None and not armed:
            print(f"gcs: vehicle disarmed (time_boot_ms {boot_ms})", flush=True)
            return 0
    print("gcs: timed out", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())

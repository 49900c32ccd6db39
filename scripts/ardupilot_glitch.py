#!/usr/bin/env python3
"""Second client on ArduPilot SITL's SERIAL1: inject a GPS glitch and log the true state.

    ardupilot_glitch.py OUT.csv [--connect tcp:127.0.0.1:5762] [--after 12] [--hold 15]
                                [--glitch-x 0.0003] [--timeout 280]

Waits for the vehicle to arm, sets SIM_GPS1_GLTCH_X = --glitch-x (degrees of latitude,
0.0003 ≈ 33 m north) --after s later and back to 0 --hold s after that, and exits once the
vehicle has disarmed again (or at --timeout). OUT.csv gets one row per SIMSTATE (msg 164,
ArduPilot's true state) with the time_boot_ms of the latest LOCAL_POSITION_NED, the estimate
(LOCAL_POSITION_NED, NED m) and the glitch value in force; OUT.csv's sibling
OUT.events.txt gets every STATUSTEXT and the parameter changes, with time_boot_ms.
"""

import argparse
import csv
import sys
import time

from pymavlink import mavutil


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--connect", default="tcp:127.0.0.1:5762")
    ap.add_argument("--after", type=float, default=12.0)
    ap.add_argument("--hold", type=float, default=15.0)
    ap.add_argument("--glitch-x", type=float, default=0.0003)
    ap.add_argument("--timeout", type=float, default=280.0)
    a = ap.parse_args()

    deadline = time.monotonic() + a.timeout
    m = None
    while m is None:
        try:
            m = mavutil.mavlink_connection(a.connect, source_system=250, source_component=190)
        except OSError:
            if time.monotonic() > deadline:
                print("glitch: cannot connect", file=sys.stderr)
                return 2
            time.sleep(0.5)
    m.wait_heartbeat(timeout=30)
    tgt = (m.target_system, m.target_component)

    def interval(msg_id: int, hz: float) -> None:
        m.mav.command_long_send(*tgt, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    for msg_id, hz in ((164, 50.0), (32, 50.0), (193, 10.0), (108, 10.0)):
        interval(msg_id, hz)

    def set_param(name: str, value: float) -> None:
        m.mav.param_set_send(tgt[0], tgt[1], name.encode(), value,
                             mavutil.mavlink.MAV_PARAM_TYPE_REAL32)

    events = open(a.out.rsplit(".", 1)[0] + ".events.txt", "w")
    f = open(a.out, "w", newline="")
    w = csv.writer(f)
    w.writerow(["time_boot_ms", "lat_deg", "lon_deg", "alt_m", "est_n", "est_e", "est_d",
                "est_time_ms", "glitch_x", "ekf_flags"])
    boot_ms = 0
    est = (float("nan"),) * 3
    est_ms = 0
    ekf_flags = 0
    armed_at = None
    disarmed_after_arm = False
    glitch = 0.0
    stage = 0  # 0 waiting, 1 glitch on, 2 glitch off
    last_req = time.monotonic()
    while time.monotonic() < deadline and not disarmed_after_arm:
        msg = m.recv_match(blocking=True, timeout=0.5)
        now = time.monotonic()
        if now - last_req > 5.0:
            # ArduPilot forgets SET_MESSAGE_INTERVAL for a link it has not heard from? Renew.
            for msg_id, hz in ((164, 50.0), (32, 50.0), (193, 10.0)):
                interval(msg_id, hz)
            last_req = now
        if armed_at is not None:
            if stage == 0 and now - armed_at >= a.after:
                set_param("SIM_GPS1_GLTCH_X", a.glitch_x)
                glitch = a.glitch_x
                stage = 1
                events.write(f"{boot_ms} SET SIM_GPS1_GLTCH_X {a.glitch_x}\n")
            elif stage == 1 and now - armed_at >= a.after + a.hold:
                set_param("SIM_GPS1_GLTCH_X", 0.0)
                glitch = 0.0
                stage = 2
                events.write(f"{boot_ms} SET SIM_GPS1_GLTCH_X 0\n")
        if msg is None:
            continue
        t = msg.get_type()
        if (t == "HEARTBEAT" and msg.get_srcSystem() == tgt[0] and msg.get_srcComponent() == 1
                and msg.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID):
            armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed and armed_at is None:
                armed_at = now
                events.write(f"{boot_ms} ARMED\n")
            elif not armed and armed_at is not None:
                disarmed_after_arm = True
                events.write(f"{boot_ms} DISARMED\n")
        elif t in ("ATTITUDE", "SYSTEM_TIME", "GLOBAL_POSITION_INT"):
            boot_ms = max(boot_ms, int(msg.time_boot_ms))
        elif t == "LOCAL_POSITION_NED":
            boot_ms = max(boot_ms, int(msg.time_boot_ms))
            est = (msg.x, msg.y, msg.z)
            est_ms = int(msg.time_boot_ms)
        elif t == "EKF_STATUS_REPORT":
            ekf_flags = int(msg.flags)
        elif t == "STATUSTEXT":
            events.write(f"{boot_ms} STATUSTEXT {msg.text}\n")
            events.flush()
        elif t == "SIMSTATE":
            w.writerow([boot_ms, msg.lat / 1e7, msg.lng / 1e7, float("nan"), *est, est_ms,
                        glitch, ekf_flags])
        elif t == "SIM_STATE":
            # Altitude (and lat/lon in full precision) from SIM_STATE when it comes.
            w.writerow([boot_ms, msg.lat if abs(msg.lat) <= 90 else msg.lat / 1e7,
                        msg.lon if abs(msg.lon) <= 180 else msg.lon / 1e7, msg.alt, *est,
                        est_ms, glitch, ekf_flags])
    if stage < 2 and armed_at is not None:
        set_param("SIM_GPS1_GLTCH_X", 0.0)
    f.close()
    events.close()
    print(f"glitch: armed {armed_at is not None}, stage {stage}, disarmed {disarmed_after_arm}")
    return 0 if disarmed_after_arm and stage == 2 else 1


if __name__ == "__main__":
    sys.exit(main())

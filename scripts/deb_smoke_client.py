#!/usr/bin/env python3
"""The ground-station side of scripts/deb_smoke.sh (pymavlink, loopback UDP only).

    deb_smoke_client.py start --to 127.0.0.1:PORT --expect TEMPORARILY_REJECTED
        Send COMMAND_LONG MAV_CMD_MISSION_START (first/last item 0) as 255/190 to the bridge
        (1/191) and wait up to 5 s for its COMMAND_ACK; exit 1 unless its result is --expect.
    deb_smoke_client.py watch --sim 127.0.0.1:PORT --seconds 5 [--expect-disarmed]
        Heartbeat to adp-sim (so it sends to us too) and read its HEARTBEATs for --seconds:
        exit 1 if none arrives, or (--expect-disarmed) if one says armed. Prints what it saw.
"""
import argparse
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

GCS = dict(source_system=255, source_component=190)


def start(args):
    m = mavutil.mavlink_connection(f"udpout:{args.to}", **GCS)
    mav = m.mav
    mav.command_long_send(1, 191, mavutil.mavlink.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    deadline = time.time() + 5
    while time.time() < deadline:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is None or ack.command != mavutil.mavlink.MAV_CMD_MISSION_START:
            continue
        name = mavutil.mavlink.enums["MAV_RESULT"][ack.result].name.replace("MAV_RESULT_", "")
        src = f"{ack.get_srcSystem()}/{ack.get_srcComponent()}"
        print(f"MAV_CMD_MISSION_START → COMMAND_ACK {name} from {src}")
        return 0 if name == args.expect else 1
    print("MAV_CMD_MISSION_START: no COMMAND_ACK within 5 s")
    return 1


def watch(args):
    m = mavutil.mavlink_connection(f"udpout:{args.sim}", **GCS)
    end = time.time() + args.seconds
    beats = armed = 0
    next_hb = 0.0
    while time.time() < end:
        if time.time() >= next_hb:
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_hb = time.time() + 1.0
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if hb is None or hb.get_srcSystem() != 1 or hb.get_srcComponent() != 1:
            continue
        beats += 1
        armed += bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    print(f"adp-sim over {args.seconds:.0f} s: {beats} heartbeats, {armed} of them armed")
    if beats == 0:
        return 1
    return 1 if args.expect_disarmed and armed else 0


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("start")
    s.add_argument("--to", required=True)
    s.add_argument("--expect", required=True)
    w = sub.add_parser("watch")
    w.add_argument("--sim", required=True)
    w.add_argument("--seconds", type=float, default=5.0)
    w.add_argument("--expect-disarmed", action="store_true")
    args = p.parse_args()
    return start(args) if args.cmd == "start" else watch(args)


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""A ground station beside the bridge behind a router (issue 22.3): reads every parameter and
the mission list while the vehicle flies.

    gcs_reader.py [--connect URL] [--timeout S] [--json FILE]

Connects as a GCS (sysid 255, compid 190; default `udpin:127.0.0.1:14551`, a MAVProxy `--out`),
heartbeats at 1 Hz, waits until the vehicle is armed, then reads all parameters
(PARAM_REQUEST_LIST, then the missing ones by index) and the mission (MISSION_REQUEST_LIST,
MISSION_REQUEST_INT for each item, MISSION_ACK). Prints and writes (`--json`) what it got and
the longest gap between the vehicle's HEARTBEATs; exits 0 when both reads are complete and
were done while armed, 1 otherwise.
"""
import argparse
import json
import sys
import time

from pymavlink import mavutil


def pump(m, st, wait=0.05):
    """One message (or None), keeping the GCS's heartbeat and the vehicle's state."""
    now = time.monotonic()
    if now - st["hb_sent"] >= 1.0:
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        st["hb_sent"] = now
    msg = m.recv_match(blocking=True, timeout=wait)
    if msg is None:
        return None
    if msg.get_srcSystem() != st["sysid"] and st["sysid"] is not None:
        return msg
    if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
        st["sysid"] = msg.get_srcSystem()
        if st["last_hb"] is not None:
            st["max_hb_gap"] = max(st["max_hb_gap"], now - st["last_hb"])
        st["last_hb"] = now
        st["armed"] = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    return msg


def read_params(m, st, deadline):
    got, count = {}, None
    m.mav.param_request_list_send(st["sysid"], 1)
    quiet_since = time.monotonic()
    while time.monotonic() < deadline:
        msg = pump(m, st)
        if msg is not None and msg.get_type() == "PARAM_VALUE":
            count = msg.param_count
            got[msg.param_index] = msg.param_id
            quiet_since = time.monotonic()
        if count is not None and len(got) >= count:
            return count, len(got)
        if count is not None and time.monotonic() - quiet_since > 2.0:
            for i in [i for i in range(count) if i not in got][:50]:
                m.mav.param_request_read_send(st["sysid"], 1, b"", i)
            quiet_since = time.monotonic()
    return count, len(got)


def read_mission(m, st, deadline):
    m.mav.mission_request_list_send(st["sysid"], 1, 0)
    count, items, seq, asked = None, 0, 0, 0.0
    while time.monotonic() < deadline:
        msg = pump(m, st)
        t = msg.get_type() if msg is not None else None
        if t == "MISSION_COUNT":
            count = msg.count
            if count == 0:
                return 0, 0
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM") and count is not None and msg.seq == seq:
            items += 1
            seq += 1
            if seq >= count:
                m.mav.mission_ack_send(st["sysid"], 1, 0, 0)
                return count, items
        if count is not None and time.monotonic() - asked > 0.5:
            m.mav.mission_request_int_send(st["sysid"], 1, seq, 0)
            asked = time.monotonic()
        elif count is None and time.monotonic() - asked > 1.0:
            m.mav.mission_request_list_send(st["sysid"], 1, 0)
            asked = time.monotonic()
    return count, items


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", default="udpin:127.0.0.1:14551")
    ap.add_argument("--timeout", type=float, default=240.0)
    ap.add_argument("--json")
    a = ap.parse_args()
    m = mavutil.mavlink_connection(a.connect, source_system=255, source_component=190)
    deadline = time.monotonic() + a.timeout
    st = {"hb_sent": 0.0, "sysid": None, "last_hb": None, "max_hb_gap": 0.0, "armed": False}
    while time.monotonic() < deadline and not st["armed"]:
        pump(m, st, 0.2)
    out = {"armed_seen": st["armed"]}
    if st["armed"]:
        t0 = time.monotonic()
        out["param_count"], out["params_received"] = read_params(m, st, deadline)
        out["params_s"] = round(time.monotonic() - t0, 1)
        out["mission_count"], out["mission_items"] = read_mission(m, st, deadline)
        out["still_armed_after"] = st["armed"]
    out["max_vehicle_heartbeat_gap_s"] = round(st["max_hb_gap"], 2)
    print("gcs_reader: " + json.dumps(out))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f)
    ok = (
        st["armed"]
        and out.get("param_count")
        and out["params_received"] == out["param_count"]
        and out.get("mission_count") is not None
        and out["mission_items"] == out["mission_count"]
        and out["still_armed_after"]
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

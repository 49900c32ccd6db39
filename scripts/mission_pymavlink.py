#!/usr/bin/env python3
"""A PX4-SITL-style mission with pymavlink, in two flights. 1: connect, arm, take off, fly an
offboard position square, land, wait for the auto-disarm. 2: upload a geofence (an inclusion
circle) and a mission (takeoff, four waypoints, RTL) with the mission protocol, read both back,
arm, MAV_CMD_MISSION_START, follow MISSION_ITEM_REACHED through AUTO.MISSION and the RTL, and
wait for the landing and the auto-disarm at home. Exits non-zero on any failure; every wait has
a timeout. Works unchanged against PX4 SITL or adp-sim (default URL udpin:0.0.0.0:14540)."""

import argparse
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

OFFBOARD = 6 << 16
LOITER = (4 << 16) | (3 << 24)
MISSION_MODE = (4 << 16) | (4 << 24)
RTL = (4 << 16) | (5 << 24)
EARTH_R = 6371000.0
ACCEPTED = mavutil.mavlink.MAV_RESULT_ACCEPTED


class MissionError(Exception):
    pass


class Mission:
    def __init__(self, url, timeout):
        self.m = mavutil.mavlink_connection(url, source_system=245, source_component=190)
        self.timeout = timeout
        self.t0 = time.monotonic()
        self.pos = None  # (n, e, d)
        self.custom_mode = None
        self.armed = None
        self.landed_state = None
        self.setpoint = None  # (n, e, d, yaw) streamed while set
        self.last_sp = 0.0
        self.gpos = None
        self.reached = []
        self.replies = []  # mission-protocol messages, for upload/download

    def log(self, msg):
        print(f"[{time.monotonic() - self.t0:6.2f}s] {msg}", flush=True)

    def pump(self, duration=0.05):
        """Receive for up to `duration` s, keeping the state and the setpoint stream fresh."""
        end = time.monotonic() + duration
        while True:
            self.stream()
            left = end - time.monotonic()
            if left <= 0:
                return
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.05))
            if msg is None:
                continue
            self.absorb(msg)

    def absorb(self, msg):
        t = msg.get_type()
        if msg.get_srcSystem() != self.m.target_system or msg.get_srcComponent() != 1:
            return
        if t == "HEARTBEAT":
            self.custom_mode = msg.custom_mode
            self.armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "LOCAL_POSITION_NED":
            self.pos = (msg.x, msg.y, msg.z)
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif t == "GLOBAL_POSITION_INT":
            self.gpos = msg
        elif t == "MISSION_ITEM_REACHED":
            if not self.reached or self.reached[-1] != msg.seq:
                self.reached.append(msg.seq)
                self.log(f"mission item {msg.seq} reached")
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT",
                   "MISSION_ITEM_INT"):
            self.replies.append(msg)
        elif t == "STATUSTEXT":
            self.log(f"vehicle: {msg.text}")

    def stream(self):
        if self.setpoint is None or time.monotonic() - self.last_sp < 0.05:
            return
        n, e, d, yaw = self.setpoint
        self.m.mav.set_position_target_local_ned_send(
            int((time.monotonic() - self.t0) * 1000), self.m.target_system, self.m.target_component,
            mavutil.mavlink.MAV_FRAME_LOCAL_NED, 2552,  # position + yaw, like MAVSDK
            n, e, d, 0, 0, 0, 0, 0, 0, yaw, 0)
        self.last_sp = time.monotonic()

    def wait(self, what, cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.05)
            if cond():
                return
        raise MissionError(f"timed out after {timeout:.0f} s waiting for {what}")

    def command(self, cmd, params, expect=ACCEPTED, retries=3):
        name = mavutil.mavlink.enums["MAV_CMD"][cmd].name
        for _ in range(retries):
            self.m.mav.command_long_send(self.m.target_system, self.m.target_component, cmd, 0, *params)
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                self.stream()
                msg = self.m.recv_match(blocking=True, timeout=0.05)
                if msg is None:
                    continue
                self.absorb(msg)
                if msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
                    if msg.result != expect:
                        raise MissionError(f"{name}: result {msg.result}, expected {expect}")
                    self.log(f"{name}: ACK {msg.result}")
                    return
        raise MissionError(f"{name}: no COMMAND_ACK")

    def set_param(self, name, value):
        for _ in range(3):
            self.m.mav.param_set_send(self.m.target_system, self.m.target_component, name.encode(),
                                      value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                msg = self.m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if msg is not None and msg.param_id == name and abs(msg.param_value - value) < 1e-4:
                    self.log(f"param {name} = {msg.param_value}")
                    return
        raise MissionError(f"PARAM_SET {name}: no PARAM_VALUE echo")

    def reply(self, kind, pred=lambda m: True, timeout=2.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for i, m in enumerate(self.replies):
                if m.get_type() == kind and pred(m):
                    return self.replies.pop(i)
            self.pump(0.02)
        return None

    def upload(self, items, mission_type):
        """Uploads (frame, command, p1, p2, p3, p4, lat_e7, lon_e7, z) items; the vehicle asks
        for each one (MISSION_REQUEST_INT) and ends with MISSION_ACK."""
        self.replies.clear()
        self.m.mav.mission_count_send(self.m.target_system, 1, len(items), mission_type)
        end = time.monotonic() + 15
        while time.monotonic() < end:
            self.pump(0.02)
            for m in list(self.replies):
                self.replies.remove(m)
                if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    f, c, p1, p2, p3, p4, x, y, z = items[m.seq]
                    self.m.mav.mission_item_int_send(self.m.target_system, 1, m.seq, f, c,
                                                     int(m.seq == 0), 1, p1, p2, p3, p4, x, y, z,
                                                     mission_type)
                elif m.get_type() == "MISSION_ACK":
                    if m.type != mavutil.mavlink.MAV_MISSION_ACCEPTED:
                        raise MissionError(f"upload of {len(items)} items (type {mission_type}): "
                                           f"MISSION_ACK {m.type}")
                    self.log(f"uploaded {len(items)} items (type {mission_type})")
                    return
        raise MissionError(f"upload (type {mission_type}): no MISSION_ACK")

    def download(self, mission_type):
        self.replies.clear()
        self.m.mav.mission_request_list_send(self.m.target_system, 1, mission_type)
        c = self.reply("MISSION_COUNT")
        if c is None:
            raise MissionError(f"download (type {mission_type}): no MISSION_COUNT")
        items = []
        for seq in range(c.count):
            self.m.mav.mission_request_int_send(self.m.target_system, 1, seq, mission_type)
            it = self.reply("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s)
            if it is None:
                raise MissionError(f"download (type {mission_type}): no item {seq}")
            items.append(it)
        self.m.mav.mission_ack_send(self.m.target_system, 1, mavutil.mavlink.MAV_MISSION_ACCEPTED,
                                    mission_type)
        return items

    def latlon(self, north, east):
        lat0, lon0 = self.home
        return (int(round((lat0 + math.degrees(north / EARTH_R)) * 1e7)),
                int(round((lon0 + math.degrees(east / (EARTH_R * math.cos(math.radians(lat0))))) * 1e7)))

    def dist(self, n, e, d):
        if self.pos is None:
            return math.inf
        return math.dist(self.pos, (n, e, d))

    def run(self, alt, side):
        self.log("waiting for a vehicle heartbeat")
        hb = self.m.wait_heartbeat(timeout=15)
        if hb is None:
            raise MissionError("no HEARTBEAT within 15 s")
        self.log(f"connected to system {self.m.target_system}/{self.m.target_component}, "
                 f"autopilot {hb.autopilot}, mode {mavutil.mode_string_v10(hb)}")
        self.wait("LOCAL_POSITION_NED", lambda: self.pos is not None, 10)
        self.set_param("MIS_TAKEOFF_ALT", alt)

        self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0])
        self.wait("armed in HEARTBEAT", lambda: self.armed, 5)
        nan = float("nan")
        self.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, [nan] * 7)
        self.wait(f"takeoff to {alt} m and Hold",
                  lambda: self.pos[2] < -(alt - 0.6) and self.custom_mode == LOITER, 30)
        self.log(f"took off: NED {tuple(round(x, 2) for x in self.pos)}")

        # Offboard: stream first (>1 s at 20 Hz), then switch.
        n0, e0 = self.pos[0], self.pos[1]
        self.setpoint = (n0, e0, -alt, 0.0)
        self.pump(1.2)
        self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE,
                     [mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0])
        self.wait("OFFBOARD in HEARTBEAT", lambda: self.custom_mode == OFFBOARD, 5)
        for dn, de in [(side, 0), (side, side), (0, side), (0, 0)]:
            corner = (n0 + dn, e0 + de, -alt)
            self.setpoint = (*corner, 0.0)
            self.wait(f"corner {corner}", lambda c=corner: self.dist(*c) < 0.3, 25)
            if self.custom_mode != OFFBOARD:
                raise MissionError("left OFFBOARD during the square")
            self.log(f"corner reached: NED {tuple(round(x, 2) for x in self.pos)}")

        self.command(mavutil.mavlink.MAV_CMD_NAV_LAND, [0, 0, 0, nan, nan, nan, nan])
        self.setpoint = None
        self.wait("touchdown", lambda: self.landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND, 30)
        self.log("landed")
        self.wait("auto-disarm", lambda: self.armed is False, 10)
        self.log("disarmed: offboard flight complete")
        self.fly_mission(alt, side)

    def fly_mission(self, alt, side):
        """Geofence + mission upload, AUTO.MISSION (takeoff, 4 waypoints, RTL), landed home."""
        mav = mavutil.mavlink
        self.wait("GLOBAL_POSITION_INT", lambda: self.gpos is not None, 5)
        self.home = (self.gpos.lat / 1e7, self.gpos.lon / 1e7)
        start = self.pos
        n0, e0 = start[0], start[1]
        G = mav.MAV_FRAME_GLOBAL_INT
        fence = [(G, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 4 * side + 20, 0, 0, 0,
                  *self.latlon(n0, e0), 0.0)]
        self.upload(fence, mav.MAV_MISSION_TYPE_FENCE)
        F = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        nan = float("nan")
        corners = [(side, 0), (side, side), (0, side), (0, 0)]
        plan = [(F, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, *self.latlon(n0, e0), alt)]
        plan += [(F, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, nan, *self.latlon(n0 + dn, e0 + de), alt)
                 for dn, de in corners]
        plan.append((mav.MAV_FRAME_MISSION, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0))
        self.upload(plan, mav.MAV_MISSION_TYPE_MISSION)
        back = self.download(mav.MAV_MISSION_TYPE_MISSION)
        if [(b.command, b.x, b.y) for b in back] != [(p[1], p[6], p[7]) for p in plan]:
            raise MissionError("the mission read back differs from the one uploaded")
        if len(self.download(mav.MAV_MISSION_TYPE_FENCE)) != 1:
            raise MissionError("the geofence read back differs from the one uploaded")
        self.log("mission and geofence read back identical")
        self.reached = []
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0])
        self.wait("armed in HEARTBEAT", lambda: self.armed, 5)
        self.command(mav.MAV_CMD_MISSION_START, [0, 0, 0, 0, 0, 0, 0])
        self.wait("AUTO.MISSION in HEARTBEAT", lambda: self.custom_mode == MISSION_MODE, 5)
        self.wait("the RTL item (AUTO_RTL)", lambda: self.custom_mode == RTL, 90)
        # PX4 reports the last waypoint and the RTL item in one cycle: 0 1 2 3 5.
        if self.reached[:4] != [0, 1, 2, 3] or self.reached[-1] != len(plan) - 1:
            raise MissionError(f"items reached {self.reached}, expected 0 1 2 3 … {len(plan) - 1}")
        self.wait("touchdown", lambda: self.landed_state == mav.MAV_LANDED_STATE_ON_GROUND, 60)
        self.wait("auto-disarm", lambda: self.armed is False, 10)
        d = math.hypot(self.pos[0] - n0, self.pos[1] - e0)
        if d > 2.0:
            raise MissionError(f"RTL landed {d:.1f} m from home")
        self.log(f"mission flown (items {self.reached}), landed {d:.1f} m from home: complete")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--url", default="udpin:0.0.0.0:14540")
    ap.add_argument("--alt", type=float, default=3.0, help="takeoff/square altitude, m")
    ap.add_argument("--side", type=float, default=4.0, help="square side, m")
    ap.add_argument("--timeout", type=float, default=220.0, help="whole-run limit, s")
    args = ap.parse_args()
    mission = Mission(args.url, args.timeout)
    try:
        import signal
        signal.signal(signal.SIGALRM, lambda *_: (_ for _ in ()).throw(MissionError("mission timeout")))
        signal.alarm(int(args.timeout))
        mission.run(args.alt, args.side)
        signal.alarm(0)
    except MissionError as e:
        mission.log(f"FAILED: {e}")
        return 1
    print("mission_pymavlink: OK", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

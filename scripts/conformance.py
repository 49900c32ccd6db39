#!/usr/bin/env python3
"""Conformance probe: one fixed sequence of MAVLink exchanges run against a vehicle (adp-sim or
the real PX4 SITL in ../shared/px4-sih), recorded as (check, observation) pairs; and the
comparison of two recordings as a side-by-side table that fails on any difference not listed,
with its reason, in scripts/conformance_known.toml.

  conformance.py probe --url udpin:127.0.0.1:14540 --out px4.json      # one recording
  conformance.py compare --sim sim.json --px4 px4.json [--markdown table.md]

The sequence: connect (HEARTBEAT, AUTOPILOT_VERSION, SYS_STATUS, stream rates), message
intervals, unknown commands, parameters, modes and arming rules, MAVFTP, the mission protocol
(mission, fence, rally), OFFBOARD entry and loss, takeoff and DO_REPOSITION, MANUAL_CONTROL in
Position mode and its loss, an AUTO.MISSION flight (takeoff, four waypoints, RTL) and a
geofence that makes a mission infeasible. Observations are discrete (results, modes, counts,
rates and times rounded into bands) so that a recording is the same from run to run. Durations
are taken from the vehicle's own clock (time_boot_ms), so a simulator running faster than real
time gives the same answers. Needs pymavlink; MAVLINK20 is set here.
"""

import argparse
import json
import math
import os
import struct
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
NAN = float("nan")
MODES = {
    (1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (3, 1): "ORBIT",
    (4, 1): "AUTO_READY", (4, 2): "AUTO_TAKEOFF", (4, 3): "AUTO_LOITER", (4, 4): "AUTO_MISSION",
    (4, 5): "AUTO_RTL", (4, 6): "AUTO_LAND", (6, 0): "OFFBOARD", (7, 0): "STABILIZED",
}
RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
           4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
MISSION_RESULTS = {v: k[len("MAV_MISSION_"):] for k, v in vars(M).items()
                   if k.startswith("MAV_MISSION_") and isinstance(v, int)
                   and not k.startswith("MAV_MISSION_TYPE")}
R = 6371000.0


class ProbeError(Exception):
    pass


def mode_name(custom_mode):
    return MODES.get(((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF), f"0x{custom_mode:08x}")


def band(x, edges, unit=""):
    """'a–b unit' for the band of `edges` that holds x."""
    if x is None:
        return "never"
    lo = None
    for e in edges:
        if x < e:
            return f"< {e}{unit}" if lo is None else f"{lo}–{e}{unit}"
        lo = e
    return f"≥ {lo}{unit}"


def rate_band(hz):
    """The nominal stream rate a measured one is (PX4's rates are these to a few %)."""
    for nominal in (0.5, 1, 5, 10, 20, 30, 50, 100, 250):
        if abs(hz - nominal) <= 0.3 * nominal:
            return f"{nominal:g} Hz"
    return "off" if hz < 0.2 else f"{hz:.0f} Hz (irregular)"


class Probe:
    def __init__(self, url):
        self.m = mavutil.mavlink_connection(url, source_system=245, source_component=190)
        self.obs = []
        self.t_boot = 0.0  # vehicle clock, s
        self.custom_mode = None
        self.base_mode = None
        self.status = None
        self.pos = None  # NED
        self.yaw = 0.0  # rad, NED
        self.gpos = None
        self.landed = None
        self.mission_current = None
        self.reached = []
        self.texts = []
        self.acks = []
        self.inbox = []  # other replies, for the protocol steps
        self.counts = {}
        self.arrivals = {}  # message type → vehicle times of arrival, while a rate is measured
        self.setpoint = None  # (n, e, d)
        self.last_sp = 0.0
        self.sticks = None  # (x, y, z, r)
        self.last_stick = 0.0
        self.home = None

    # ------------------------------------------------------------------ plumbing

    def record(self, key, value):
        self.obs.append((key, str(value)))
        print(f"  {key:<44} {value}", flush=True)

    def absorb(self, msg):
        if msg.get_srcSystem() != self.m.target_system or msg.get_srcComponent() != 1:
            return
        t = msg.get_type()
        self.counts[t] = self.counts.get(t, 0) + 1
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and t in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
            self.t_boot = max(self.t_boot, tb / 1000.0)
        if t in self.arrivals:
            self.arrivals[t].append(self.t_boot)
        if t == "HEARTBEAT":
            self.custom_mode, self.base_mode, self.status = msg.custom_mode, msg.base_mode, msg.system_status
        elif t == "LOCAL_POSITION_NED":
            self.pos = (msg.x, msg.y, msg.z)
        elif t == "ATTITUDE":
            self.yaw = msg.yaw
        elif t == "GLOBAL_POSITION_INT":
            self.gpos = msg
        elif t == "EXTENDED_SYS_STATE":
            self.landed = msg.landed_state
        elif t == "MISSION_CURRENT":
            self.mission_current = msg
        elif t == "MISSION_ITEM_REACHED":
            if not self.reached or self.reached[-1] != msg.seq:
                self.reached.append(msg.seq)
        elif t == "STATUSTEXT":
            self.texts.append(msg.text)
        elif t == "COMMAND_ACK":
            self.acks.append((time.monotonic(), msg))
        elif t in ("MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ITEM_INT",
                   "MISSION_ACK", "PARAM_VALUE", "MESSAGE_INTERVAL", "FILE_TRANSFER_PROTOCOL",
                   "AUTOPILOT_VERSION", "HOME_POSITION", "SYS_STATUS"):
            self.inbox.append(msg)

    def streams(self):
        now = time.monotonic()
        if self.setpoint is not None and now - self.last_sp >= 0.05:
            n, e, d = self.setpoint
            self.m.mav.set_position_target_local_ned_send(
                int(self.t_boot * 1000), 1, 1, M.MAV_FRAME_LOCAL_NED, 0b100111111000,
                n, e, d, 0, 0, 0, 0, 0, 0, 0, 0)
            self.last_sp = now
        if self.sticks is not None and now - self.last_stick >= 0.05:
            x, y, z, r = self.sticks
            self.m.mav.manual_control_send(1, x, y, z, r, 0)
            self.last_stick = now

    def pump(self, seconds):
        end = time.monotonic() + seconds
        while True:
            self.streams()
            left = end - time.monotonic()
            if left <= 0:
                return
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.02))
            if msg is not None:
                self.absorb(msg)

    def sleep(self, vehicle_s):
        """Pumps for `vehicle_s` of vehicle time (a simulator may run faster than the wall)."""
        t0 = self.t_boot
        end = time.monotonic() + 3 * vehicle_s + 2
        while time.monotonic() < end and self.t_boot - t0 < vehicle_s:
            self.pump(0.02)

    def wait(self, cond, vehicle_s, wall_s=None):
        """Pumps until cond() or `vehicle_s` of vehicle time (or `wall_s` wall time) passed;
        returns the vehicle time it took, or None."""
        t0 = self.t_boot
        end = time.monotonic() + (wall_s if wall_s is not None else 3 * vehicle_s + 5)
        while time.monotonic() < end and self.t_boot - t0 <= vehicle_s:
            if cond():
                return self.t_boot - t0
            self.pump(0.02)
        return self.t_boot - t0 if cond() else None

    def take(self, kind, pred=lambda m: True, seconds=1.0):
        """The first reply of type `kind` (from the inbox) that satisfies pred, or None."""
        end = time.monotonic() + seconds
        while True:
            for i, m in enumerate(self.inbox):
                if m.get_type() == kind and pred(m):
                    return self.inbox.pop(i)
            if time.monotonic() >= end:
                return None
            self.pump(0.01)

    def command(self, cmd, *p, frame=None, x=0, y=0):
        """Sends a command and returns the result of its last ACK (PX4 may ACK twice)."""
        p = list(p) + [0.0] * (7 - len(p))
        self.acks.clear()
        if frame is None:
            self.m.mav.command_long_send(1, 1, cmd, 0, *p)
        else:
            self.m.mav.command_int_send(1, 1, frame, cmd, 0, 0, p[0], p[1], p[2], p[3], x, y, p[6])
        end = time.monotonic() + 1.5
        first = None
        while time.monotonic() < end:
            self.pump(0.02)
            mine = [a for _, a in self.acks if a.command == cmd]
            if mine and first is None:
                first = time.monotonic()
                end = min(end, first + 0.3)
        mine = [a for _, a in self.acks if a.command == cmd]
        return RESULTS.get(mine[-1].result, str(mine[-1].result)) if mine else "no ACK"

    def set_mode(self, main, sub):
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def mode(self):
        return mode_name(self.custom_mode) if self.custom_mode is not None else "?"

    def armed(self):
        return bool(self.base_mode and self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def ll(self, north, east):
        lat0, lon0 = self.home
        return (int(round((lat0 + math.degrees(north / R)) * 1e7)),
                int(round((lon0 + math.degrees(east / (R * math.cos(math.radians(lat0))))) * 1e7)))

    # ------------------------------------------------------------------ mission protocol

    def upload(self, items, mtype):
        """items: (frame, command, p1..p4, north, east, z); returns (requests seen, ACK)."""
        self.inbox.clear()
        self.m.mav.mission_count_send(1, 1, len(items), mtype)
        seen = []
        end = time.monotonic() + 10
        while time.monotonic() < end:
            r = self.take("MISSION_REQUEST_INT", seconds=0.05) or self.take("MISSION_REQUEST", seconds=0.0)
            if r is not None:
                seen.append(r.get_type())
                f, c, p1, p2, p3, p4, n, e, z = items[r.seq]
                x, y = self.ll(n, e) if n is not None else (0, 0)
                self.m.mav.mission_item_int_send(1, 1, r.seq, f, c, 0, 1, p1, p2, p3, p4, x, y, z, mtype)
                continue
            a = self.take("MISSION_ACK", seconds=0.0)
            if a is not None:
                return sorted(set(seen)), MISSION_RESULTS.get(a.type, str(a.type))
        return sorted(set(seen)), "no ACK"

    def download(self, mtype):
        self.inbox.clear()
        self.m.mav.mission_request_list_send(1, 1, mtype)
        c = self.take("MISSION_COUNT", seconds=1.5)
        if c is None:
            return None
        items = []
        for s in range(c.count):
            self.m.mav.mission_request_int_send(1, 1, s, mtype)
            it = self.take("MISSION_ITEM_INT", lambda m, s=s: m.seq == s, seconds=1.5)
            if it is None:
                return items + ["missing"]
            items.append(it)
        self.m.mav.mission_ack_send(1, 1, 0, mtype)
        return items

    # ------------------------------------------------------------------ the sequence

    def run(self):
        print("== connect", flush=True)
        hb = self.m.wait_heartbeat(timeout=30)
        if hb is None:
            raise ProbeError("no HEARTBEAT within 30 s")
        self.absorb(hb)
        self.sleep(4.0)
        self.record("heartbeat.type/autopilot", f"{hb.type}/{hb.autopilot}")
        self.record("heartbeat.ids", f"{hb.get_srcSystem()}/{hb.get_srcComponent()}")
        self.record("heartbeat.boot mode", f"{self.mode()} armed={self.armed()} base_mode={self.base_mode}")
        self.record("heartbeat.system_status (disarmed)", self.status)
        streams = ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "ATTITUDE_QUATERNION",
                   "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "MISSION_CURRENT",
                   "EXTENDED_SYS_STATE", "ALTITUDE", "HOME_POSITION")
        for name in streams:
            self.counts[name] = 0
            self.arrivals[name] = []
        t0 = self.t_boot
        self.sleep(4.0)
        dt = max(self.t_boot - t0, 1e-3)
        for name in streams:
            # From the intervals between arrivals where there are several: a 0.5 Hz stream
            # counted in a 4 s window reads 0.5 or 0.75 Hz depending on its phase.
            ts = self.arrivals.pop(name)
            span = ts[-1] - ts[0] if len(ts) >= 2 else 0.0
            hz = (len(ts) - 1) / span if span > 0 else self.counts[name] / dt
            self.record(f"rate.{name}", rate_band(hz))
        g = self.gpos
        if g is None:
            raise ProbeError("no GLOBAL_POSITION_INT")
        self.home = (g.lat / 1e7, g.lon / 1e7)
        self.inbox.clear()
        self.record("cmd.REQUEST_MESSAGE(AUTOPILOT_VERSION)", self.command(M.MAV_CMD_REQUEST_MESSAGE, 148))
        av = self.take("AUTOPILOT_VERSION")
        if av is not None:
            caps = [n[len("MAV_PROTOCOL_CAPABILITY_"):] for n, v in vars(M).items()
                    if n.startswith("MAV_PROTOCOL_CAPABILITY_") and n.endswith(
                        ("MISSION_INT", "COMMAND_INT", "FTP", "MISSION_FENCE", "MISSION_RALLY",
                         "MAVLINK2", "PARAM_ENCODE_BYTEWISE", "SET_ATTITUDE_TARGET",
                         "SET_POSITION_TARGET_LOCAL_NED"))
                    and av.capabilities & v]
            self.record("autopilot_version.capabilities", " ".join(sorted(caps)))
        ss = self.take("SYS_STATUS", seconds=1.0)
        if ss is not None:
            bits = {"GYRO": 1, "ACCEL": 2, "MAG": 4, "BARO": 8, "GPS": 32, "GEOFENCE": 1 << 20,
                    "PREARM": 1 << 28}
            for field in ("present", "enabled", "health"):
                v = getattr(ss, f"onboard_control_sensors_{field}")
                self.record(f"sys_status.{field}", " ".join(k for k, b in bits.items() if v & b))
        self.record("cmd.REQUEST_MESSAGE(HOME_POSITION)", self.command(M.MAV_CMD_REQUEST_MESSAGE, 242))
        self.record("cmd.REQUEST_MESSAGE(HEARTBEAT)", self.command(M.MAV_CMD_REQUEST_MESSAGE, 0))
        self.record("cmd.MAV_CMD_USER_1 (no handler)", self.command(31010))
        self.record("cmd.id 4242 (not in common.xml)", self.command(4242))

        print("== message intervals", flush=True)

        def interval(mid):
            self.inbox.clear()
            r = self.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, mid)
            mi = self.take("MESSAGE_INTERVAL", lambda m: m.message_id == mid, seconds=0.5)
            return f"{r}, {mi.interval_us if mi else 'no MESSAGE_INTERVAL'}"

        self.record("interval.get LOCAL_POSITION_NED", interval(32))
        self.record("interval.get HEARTBEAT", interval(0))
        self.record("interval.get SCALED_IMU (26)", interval(26))
        self.record("interval.set LOCAL_POSITION_NED 10 Hz", self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 100000))
        self.record("interval.get after set 10 Hz", interval(32))
        self.record("interval.set LOCAL_POSITION_NED -1", self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 32, -1))
        self.record("interval.get after set -1", interval(32))
        self.record("interval.set LOCAL_POSITION_NED 0 (default)", self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 0))
        self.record("interval.get after set 0", interval(32))

        print("== parameters", flush=True)
        self.inbox.clear()
        self.m.mav.param_request_list_send(1, 1)
        first = self.take("PARAM_VALUE", seconds=3.0)
        self.record("param.list count", first.param_count if first else "no PARAM_VALUE")
        self.sleep(3.0)
        for name in ("MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "MPC_XY_VEL_MAX", "NAV_ACC_RAD",
                     "RTL_RETURN_ALT", "RTL_MIN_DIST", "GF_ACTION", "NAV_RCL_ACT", "COM_OF_LOSS_T",
                     "COM_OBL_RC_ACT", "COM_DISARM_LAND", "COM_RC_IN_MODE", "SYS_AUTOSTART",
                     "MAV_SYS_ID", "MPC_TKO_SPEED", "MPC_LAND_SPEED"):
            self.inbox.clear()
            self.m.mav.param_request_read_send(1, 1, name.encode(), -1)
            pv = self.take("PARAM_VALUE", lambda m, n=name: m.param_id == n, seconds=1.5)
            if pv is None:
                self.record(f"param.{name}", "no answer")
                continue
            v = pv.param_value
            if pv.param_type == M.MAV_PARAM_TYPE_INT32:
                v = struct.unpack("<i", struct.pack("<f", v))[0]
            else:
                v = round(v, 3)
            self.record(f"param.{name}", f"{v} (type {pv.param_type})")
        self.inbox.clear()
        self.m.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
        self.record("param.unknown name", "answered" if self.take("PARAM_VALUE", seconds=1.0) else "no answer")
        self.m.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 3.0, M.MAV_PARAM_TYPE_REAL32)
        pv = self.take("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT", seconds=1.5)
        self.record("param.set MIS_TAKEOFF_ALT 3 → echo", round(pv.param_value, 3) if pv else "no echo")

        print("== MAVFTP", flush=True)
        for op, path, what in ((4, b"@PARAM/param.pck", "OpenFileRO @PARAM/param.pck"),
                               (3, b"/", "ListDirectory /")):
            payload = struct.pack("<HBBBBBBI", 10 + op, 0, op, len(path), 0, 0, 0, 0) + path
            self.inbox.clear()
            self.m.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
            r = self.take("FILE_TRANSFER_PROTOCOL", seconds=1.0)
            if r is None:
                self.record(f"ftp.{what}", "no answer")
            else:
                b = bytes(r.payload)
                code = b[12] if b[3] == 129 else None
                self.record(f"ftp.{what}", "ACK" if b[3] == 128 else f"NAK {code}")

        print("== modes and arming", flush=True)
        self.record("mode.POSCTL disarmed, no sticks", self.set_mode(3, 0))
        self.sleep(0.5)
        self.record("arm.in POSCTL without MANUAL_CONTROL", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        self.record("mode.AUTO_MISSION without a mission", self.set_mode(4, 4))
        self.sleep(0.5)
        self.record("arm.in AUTO_MISSION without a mission", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        self.record("cmd.MISSION_START without a mission", self.command(M.MAV_CMD_MISSION_START, 0, 0))
        self.record("mode.OFFBOARD disarmed, no setpoints", self.set_mode(6, 0))
        self.sleep(0.5)
        self.record("arm.in OFFBOARD without setpoints", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        self.record("mode.Hold (AUTO_LOITER)", self.set_mode(4, 3))
        self.sleep(0.5)
        self.record("arm.in Hold", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        # HEARTBEAT is 1 Hz: 0.5 s after the ACK PX4's may not show the arming yet (it did not
        # in one run); wait for it, at most 2 s.
        self.wait(lambda: self.armed(), 2)
        self.sleep(0.2)
        self.record("heartbeat.armed Hold", f"base_mode={self.base_mode} system_status={self.status}")
        self.record("mode.OFFBOARD armed, no setpoints", self.set_mode(6, 0))
        self.record("arm.disarm on the ground", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0))
        self.record("arm.param1 = 2", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 2))

        print("== mission protocol", flush=True)
        for t, name in ((0, "mission"), (1, "fence"), (2, "rally")):
            d = self.download(t)
            self.record(f"plan.{name} download (none stored)", "no MISSION_COUNT" if d is None else f"{len(d)} items")
        self.sleep(1.2)
        mc = self.mission_current
        self.record("mission_current.no plan", f"seq {mc.seq} total {mc.total} state {mc.mission_state} mode {mc.mission_mode}" if mc else "none")
        self.inbox.clear()
        self.m.mav.mission_request_int_send(1, 1, 0, 0)
        self.record("plan.MISSION_REQUEST_INT outside a download",
                    "answered" if self.take("MISSION_ITEM_INT", seconds=0.5) or self.take("MISSION_ACK", seconds=0.0) else "no answer")
        F = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        wp = lambda n, e: (F, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, n, e, 4.0)  # noqa: E731
        mission = [(F, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0.0, 0.0, 4.0),
                   wp(6.0, 0.0), wp(6.0, 6.0), wp(0.0, 6.0), wp(0.0, 0.0),
                   (M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, None, None, 0.0)]
        seen, result = self.upload(mission, 0)
        self.record("plan.mission upload (takeoff, 4 waypoints, RTL)", f"{result}, requests {' '.join(seen)}")
        self.sleep(1.2)
        mc = self.mission_current
        self.record("mission_current.after upload", f"seq {mc.seq} total {mc.total} state {mc.mission_state} mode {mc.mission_mode}" if mc else "none")
        d = self.download(0)
        if d is None:
            self.record("plan.mission download", "no MISSION_COUNT")
        else:
            same = len(d) == len(mission) and all(
                not isinstance(it, str) and it.command == m_[1] and it.frame == m_[0]
                and (m_[6] is None or (it.x, it.y) == self.ll(m_[6], m_[7]))
                for it, m_ in zip(d, mission))
            self.record("plan.mission download", f"{len(d)} items, {'identical' if same else 'DIFFERENT'}, current flag on {[i.seq for i in d if not isinstance(i, str) and i.current]}")
        spline = [(F, M.MAV_CMD_NAV_SPLINE_WAYPOINT, 0, 0, 0, NAN, 1.0, 1.0, 4.0)]
        self.record("plan.upload with NAV_SPLINE_WAYPOINT", self.upload(spline, 0)[1])
        local = [(M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, None, None, -4.0)]
        self.record("plan.upload in MAV_FRAME_LOCAL_NED", self.upload(local, 0)[1])
        self.record("plan.mission kept after refused uploads", f"{len(self.download(0) or [])} items")
        G = M.MAV_FRAME_GLOBAL_INT
        circle = [(G, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 50, 0, 0, 0, 0.0, 0.0, 0.0)]
        self.record("plan.fence upload (circle r 50 m)", self.upload(circle, 1)[1])
        d = self.download(1)
        self.record("plan.fence download", "no MISSION_COUNT" if d is None else f"{len(d)} items, command {d[0].command if d else '-'}")
        rally = [(F, M.MAV_CMD_NAV_RALLY_POINT, 0, 0, 0, 0, 5.0, 5.0, 10.0)]
        self.record("plan.rally upload", self.upload(rally, 2)[1])
        d = self.download(2)
        self.record("plan.rally download", "no MISSION_COUNT" if d is None else f"{len(d)} items")
        self.inbox.clear()
        self.m.mav.mission_clear_all_send(1, 1, 2)
        a = self.take("MISSION_ACK", seconds=1.0)
        self.record("plan.clear rally", f"{MISSION_RESULTS.get(a.type)} type {a.mission_type}" if a else "no ACK")
        self.record("plan.rally after clear", f"{len(self.download(2) or [])} items")

        print("== OFFBOARD entry and loss", flush=True)
        self.record("arm.for offboard", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        # 6 m: PX4's Position mode without RC descends (below); from 3 m it sometimes reached
        # the ground before the next section's Hold, and the rest of the run was on the ground.
        self.setpoint = (0.0, 0.0, -6.0)
        self.sleep(1.5)
        self.record("mode.OFFBOARD armed after a 1.5 s stream", self.set_mode(6, 0))
        took = self.wait(lambda: self.mode() == "OFFBOARD", 3)
        self.record("heartbeat.OFFBOARD armed", f"base_mode={self.base_mode} system_status={self.status}" if took is not None else f"mode {self.mode()}")
        climbed = self.wait(lambda: self.pos and self.pos[2] < -5.7, 15)
        self.record("offboard.climb to 6 m", band(climbed, [10, 15], " s"))
        self.setpoint = None
        lost = self.wait(lambda: self.mode() != "OFFBOARD", 5)
        self.record("offboard.loss → mode", self.mode())
        # PX4 (COM_OF_LOSS_T 1 s, then its failsafe) took 0.8–2.0 s in most runs and 2.0–3.0 s
        # in one on a loaded machine: one band, which still tells "at once" and "never" apart.
        self.record("offboard.loss after", band(lost, [0.8, 3.0, 5.0], " s"))
        self.sleep(1.5)
        self.record("heartbeat.after loss", f"base_mode={self.base_mode} system_status={self.status}")
        self.sleep(1.5)
        self.record("offboard.3 s after loss", f"{self.mode()}, height {band(-self.pos[2], [5.5], ' m')}")

        print("== reposition and land", flush=True)
        self.record("mode.Hold in the air", self.set_mode(4, 3))
        self.sleep(1.0)
        amsl = self.gpos.alt / 1000.0 - self.gpos.relative_alt / 1000.0
        x, y = self.ll(0.0, 8.0)
        self.record("cmd.DO_REPOSITION 8 m east (COMMAND_INT, AMSL)", self.command(
            M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, 0, 0, amsl + 4.0, frame=M.MAV_FRAME_GLOBAL_INT, x=x, y=y))
        # Not recorded: whether PX4 arrives. PX4 v1.17 SIH flew this reposition in < 10 s in
        # every CI run until 2026-12-22, then in 2 of 4 runs never came within 1 m (nor 2 m)
        # in 25 s, on a quiet machine too; the runs that arrived settled 0.7-1.0 m off the
        # point. A value that flips makes the table (sim/README.md) flip. The wait stays, so
        # the orbit below starts from where it always did.
        self.wait(lambda: self.pos and math.hypot(self.pos[0], self.pos[1] - 8.0) < 1.0 and abs(self.pos[2] + 4) < 0.7, 25)
        self.record("reposition.mode", self.mode())
        x, y = self.ll(0.0, 8.0)
        self.record("cmd.DO_ORBIT r 4 m around a point 4 m north", self.command(
            M.MAV_CMD_DO_ORBIT, 4.0, 1.5, 0, 0, 0, 0, NAN, frame=M.MAV_FRAME_GLOBAL_INT, x=self.ll(4.0, 8.0)[0], y=y))
        self.sleep(1.0)
        self.record("orbit.mode", f"{self.mode()} base_mode={self.base_mode}")
        self.sleep(4.0)
        self.record("mode.Hold after orbit", self.set_mode(4, 3))
        self.record("cmd.NAV_LAND", self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN))
        self.wait(lambda: self.mode() == "AUTO_LAND", 2)
        self.record("land.mode", self.mode())
        landed = self.wait(lambda: self.landed == M.MAV_LANDED_STATE_ON_GROUND, 30)
        self.record("land.touchdown", band(landed, [30], " s"))
        disarmed = self.wait(lambda: not self.armed(), 6)
        self.record("land.auto-disarm after touchdown", band(disarmed, [1, 3, 5], " s"))
        self.sleep(1.0)
        self.record("land.mode after disarm", self.mode())

        print("== takeoff", flush=True)
        self.record("mode.Hold", self.set_mode(4, 3))
        self.record("arm.for takeoff", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        self.record("cmd.NAV_TAKEOFF (NaN params)", self.command(M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN))
        self.sleep(0.3)
        self.record("takeoff.mode", self.mode())
        took = self.wait(lambda: self.mode() == "AUTO_LOITER", 20)
        self.record("takeoff.then", f"{self.mode()} at {band(-self.pos[2], [1.0, 3.2], ' m')} (MIS_TAKEOFF_ALT 3)")

        print("== MANUAL_CONTROL in POSCTL", flush=True)
        self.sticks = (0, 0, 500, 0)
        self.sleep(1.0)
        self.record("mode.POSCTL with sticks", self.set_mode(3, 0))
        self.sleep(1.0)
        p0, yaw = self.pos, self.yaw
        self.sticks = (500, 0, 500, 0)  # half forward
        self.sleep(2.0)
        self.sticks = (0, 0, 500, 0)
        self.sleep(2.0)
        p1 = self.pos
        dn, de = p1[0] - p0[0], p1[1] - p0[1]
        along = dn * math.cos(yaw) + de * math.sin(yaw)
        across = -dn * math.sin(yaw) + de * math.cos(yaw)
        # Forward is the nearest of the four stick directions (within 45°): a swapped or flipped
        # axis lands 90° or 180° off. PX4 drifts sideways after its takeoff (one run: 1.7 m
        # forward, 1.2 m right, 35°), so a tighter cone flips from run to run.
        forward = along > 0.5 and abs(across) < along
        self.record("manual.stick forward", f"{'moved forward' if forward else f'moved {along:.1f} m forward, {across:.1f} m right'}, mode {self.mode()}")
        self.sticks = None
        lost = self.wait(lambda: self.mode() != "POSCTL", 3)
        self.record("manual.loss → mode", f"{self.mode()} after {band(lost, [0.2, 2.0], ' s')}, system_status={self.status}")
        changed = self.wait(lambda: self.mode() != "AUTO_LOITER", 8)
        self.record("manual.then", f"{self.mode()} after {band(changed, [1, 3, 8], ' s')}")
        self.record("mode.Hold", self.set_mode(4, 3))
        self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
        self.wait(lambda: not self.armed(), 40)

        print("== AUTO.MISSION flight", flush=True)
        self.record("mode.Hold before the mission", self.set_mode(4, 3))
        self.reached = []
        armed_at = self.pos
        self.record("arm.for the mission", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        self.record("cmd.MISSION_START", self.command(M.MAV_CMD_MISSION_START, 0, 0))
        self.wait(lambda: self.mode() == "AUTO_MISSION", 3)
        self.sleep(1.5)
        mc = self.mission_current
        self.record("mission.mode", self.mode())
        self.record("mission_current.flying", f"state {mc.mission_state} mode {mc.mission_mode}" if mc else "none")
        modes = [self.mode()]

        def track():
            if self.mode() != modes[-1]:
                modes.append(self.mode())
            return not self.armed()

        done = self.wait(track, 150)
        # The last waypoint (at home, RTL next) is left out: PX4 reports it reached in some runs
        # and not in others, and the table must be the same from run to run.
        last_wp = len(mission) - 2
        self.record("mission.items reached (MISSION_ITEM_REACHED, but the last waypoint)",
                    " ".join(str(i) for i in self.reached if i != last_wp))
        # PX4 passes through AUTO_LOITER for a moment between the mission's last waypoint and
        # its RTL item in some runs and not in others (seen 2026-12-22): that moment is dropped,
        # so the table is the same from run to run.
        for i in range(len(modes) - 2, 0, -1):
            if modes[i - 1:i + 2] == ["AUTO_MISSION", "AUTO_LOITER", "AUTO_RTL"]:
                del modes[i]
        self.record("mission.modes", " → ".join(modes))
        self.record("mission.landed and disarmed", "yes" if done is not None else f"no ({self.mode()})")
        self.record("mission.landed from where it armed", band(math.hypot(self.pos[0] - armed_at[0], self.pos[1] - armed_at[1]), [1.5, 3, 6], " m"))
        self.sleep(1.2)
        mc = self.mission_current
        self.record("mission_current.after", f"seq {mc.seq} total {mc.total} state {mc.mission_state} mode {mc.mission_mode}" if mc else "none")

        print("== RTL from OFFBOARD away from home", flush=True)
        # Issue 21: home is where the vehicle armed (here: where the mission landed, not the
        # local origin); RTL from a point 3 m east and 2 m north of it, within RTL_MIN_DIST,
        # must return there and land (adp-sim once flew to the local origin and hovered).
        self.record("mode.Hold before RTL", self.set_mode(4, 3))
        home = self.pos
        self.record("arm.for RTL", self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        self.setpoint = (home[0] + 2.0, home[1] + 3.0, -4.0)
        self.sleep(1.5)
        self.record("mode.OFFBOARD for RTL", self.set_mode(6, 0))
        there = self.wait(lambda: self.pos and math.hypot(self.pos[0] - home[0] - 2.0, self.pos[1] - home[1] - 3.0) < 0.7
                          and abs(self.pos[2] + 4.0) < 0.7, 25)
        self.record("rtl.offboard point reached", "yes" if there is not None else f"no ({self.mode()})")
        self.record("cmd.NAV_RETURN_TO_LAUNCH from OFFBOARD", self.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
        self.setpoint = None
        rtl_modes = []

        def rtl_track():
            # The modes while armed, after OFFBOARD (HEARTBEAT is 1 Hz: it may still show
            # OFFBOARD at first). What PX4 shows after the disarm varies (once: OFFBOARD again).
            if not self.armed():
                return True
            if self.mode() != "OFFBOARD" and (not rtl_modes or self.mode() != rtl_modes[-1]):
                rtl_modes.append(self.mode())
            return False

        done = self.wait(rtl_track, 90)
        self.record("rtl.modes while armed", " → ".join(rtl_modes))
        self.record("rtl.landed and disarmed", "yes" if done is not None else f"no ({self.mode()})")
        self.record("rtl.landed from where it armed",
                    band(math.hypot(self.pos[0] - home[0], self.pos[1] - home[1]), [1.5, 3, 6], " m"))

        print("== geofence feasibility", flush=True)
        small = [(G, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 15, 0, 0, 0, 0.0, 0.0, 0.0)]
        self.record("plan.fence upload (circle r 15 m)", self.upload(small, 1)[1])
        far = [(F, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0.0, 0.0, 4.0), wp(0.0, 25.0)]
        self.record("plan.mission with a waypoint 25 m out", self.upload(far, 0)[1])
        self.sleep(1.2)
        # PX4 takes its time to report the new plan: one run in CI still read the previous
        # mission's total (6) 1.2 s after the upload. Wait (5 s at most) for MISSION_CURRENT
        # to count the items just uploaded; if it never does, the last one seen is recorded.
        self.wait(lambda: self.mission_current is not None and self.mission_current.total == len(far), 5)
        mc = self.mission_current
        self.record("mission_current.infeasible", f"total {mc.total} state {mc.mission_state}" if mc else "none")
        self.record("cmd.MISSION_START infeasible", self.command(M.MAV_CMD_MISSION_START, 0, 0))
        self.inbox.clear()
        self.m.mav.mission_clear_all_send(1, 1, 255)
        a = self.take("MISSION_ACK", seconds=1.0)
        self.record("plan.clear all (255)", f"{MISSION_RESULTS.get(a.type)} type {a.mission_type}" if a else "no ACK")


def probe(args):
    p = Probe(args.url)
    try:
        p.run()
        ok = True
    except ProbeError as e:
        p.record("probe.aborted", str(e))
        ok = False
    with open(args.out, "w") as f:
        json.dump(p.obs, f, indent=1, ensure_ascii=False)
    print(f"conformance: {len(p.obs)} observations → {args.out}", flush=True)
    return 0 if ok else 1


def load_known(path):
    try:
        import tomllib
    except ImportError:  # Python < 3.11
        import tomli as tomllib  # type: ignore
    with open(path, "rb") as f:
        return tomllib.load(f).get("known", {})


def compare(args):
    sim = json.load(open(args.sim))
    px4 = json.load(open(args.px4))
    known = load_known(args.known)
    keys = [k for k, _ in px4] + [k for k, _ in sim if k not in dict(px4)]
    s, p = dict(sim), dict(px4)
    rows, unexplained, stale = [], [], []
    for k in keys:
        a, b = s.get(k, "—"), p.get(k, "—")
        if a == b:
            rows.append((k, a, b, "same"))
            continue
        kn = known.get(k)
        if kn and kn.get("sim") == a and kn.get("px4") == b:
            rows.append((k, a, b, "known: " + kn["why"]))
        else:
            rows.append((k, a, b, "**DIFFERENT**"))
            unexplained.append(k)
    for k, kn in known.items():
        if s.get(k) == p.get(k) or k not in s or k not in p:
            stale.append(k)
    esc = lambda x: str(x).replace("|", "\\|")  # noqa: E731
    lines = ["| check | adp-sim | PX4 v1.17 SITL | |", "|---|---|---|---|"]
    lines += [f"| {esc(k)} | {esc(a)} | {esc(b)} | {esc(w)} |" for k, a, b, w in rows]
    same = sum(1 for r in rows if r[3] == "same")
    summary = (f"{len(rows)} checks: {same} the same, {len(rows) - same - len(unexplained)} known "
               f"differences, {len(unexplained)} unexplained")
    table = "\n".join(lines) + "\n\n" + summary + "\n"
    print(table)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(table)
    for k in stale:
        print(f"conformance: known difference {k!r} no longer occurs (remove it from {args.known})")
    if unexplained:
        print(f"conformance: FAILED: {len(unexplained)} differences not listed in {args.known}: "
              + ", ".join(unexplained))
        return 1
    return 2 if stale and args.strict else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("probe", help="run the sequence against a vehicle")
    a.add_argument("--url", default="udpin:127.0.0.1:14540")
    a.add_argument("--out", required=True)
    b = sub.add_parser("compare", help="compare an adp-sim and a PX4 recording")
    b.add_argument("--sim", required=True)
    b.add_argument("--px4", required=True)
    b.add_argument("--known", default=os.path.join(os.path.dirname(__file__), "conformance_known.toml"))
    b.add_argument("--markdown")
    b.add_argument("--strict", action="store_true", help="also fail on listed differences that no longer occur")
    args = ap.parse_args()
    return probe(args) if args.cmd == "probe" else compare(args)


if __name__ == "__main__":
    sys.exit(main())

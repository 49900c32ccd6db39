#!/usr/bin/env python3
"""pymavlink side of the MAVLink 2 signing interop test (tests/faults_signing.rs).

    pymavlink_signing.py sign KEYHEX      print frames signed by pymavlink (hex, one a line):
                                          ARM, DO_SET_MODE(OFFBOARD), SET_ATTITUDE_TARGET
    pymavlink_signing.py verify KEYHEX    read hex frames on stdin, print "ok TYPE" or "bad WHY"
    pymavlink_signing.py udp KEYHEX PORT  talk to adp-sim on 127.0.0.1:PORT with signing:
                                          print "hb <n>" for signed HEARTBEATs received and
                                          "ack <command> <result>" for the ARM it sends

Signing is set up with mavutil's own `setup_signing` (the API users call). Offline only:
loopback, bounded waits.
"""
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402


def conn(keyhex, address="udpout:127.0.0.1:9"):
    c = mavutil.mavlink_connection(address, source_system=245, source_component=190,
                                   dialect="common")
    c.setup_signing(bytes.fromhex(keyhex), sign_outgoing=True)
    return c


def sign(keyhex):
    c = conn(keyhex)
    m = c.mav
    msgs = [
        m.command_long_encode(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                              0, 21196, 0, 0, 0, 0, 0),
        m.command_long_encode(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                              1, 6, 0, 0, 0, 0, 0),
        m.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.9),
    ]
    for msg in msgs:
        print(msg.pack(m).hex())


def verify(keyhex):
    c = conn(keyhex)
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        try:
            msgs = c.mav.parse_buffer(bytes.fromhex(line)) or []
        except Exception as e:  # pymavlink raises MAVError on a bad signature
            print("bad", str(e).replace(" ", "_"))
            continue
        good = [x for x in msgs if x.get_type() != "BAD_DATA"]
        if good:
            print("ok", good[0].get_type())
        else:
            print("bad", msgs[0].reason.replace(" ", "_") if msgs else "nothing")


def udp(keyhex, port):
    c = conn(keyhex, f"udpout:127.0.0.1:{port}")
    hb = 0
    ack = None
    deadline = time.time() + 4
    c.mav.heartbeat_send(6, 8, 0, 0, 0)
    sent_arm = False
    while time.time() < deadline and (hb < 3 or ack is None):
        m = c.recv_match(blocking=True, timeout=0.2)
        if m is None:
            c.mav.heartbeat_send(6, 8, 0, 0, 0)
            continue
        t = m.get_type()
        if t == "HEARTBEAT" and m.get_srcSystem() == 1:
            hb += 1
            if not sent_arm:
                c.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                        0, 1, 0, 0, 0, 0, 0, 0)
                sent_arm = True
        elif t == "COMMAND_ACK" and m.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            ack = m.result
    print("hb", hb)
    print("ack", mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, -1 if ack is None else ack)
    sys.stdout.flush()


if __name__ == "__main__":
    if sys.argv[1] == "sign":
        sign(sys.argv[2])
    elif sys.argv[1] == "verify":
        verify(sys.argv[2])
    elif sys.argv[1] == "udp":
        udp(sys.argv[2], int(sys.argv[3]))
    else:
        sys.exit(f"unknown mode {sys.argv[1]}")

#!/usr/bin/env python3
"""A PX4-SITL-style mission with MAVSDK-Python's classic API, from the continued `mavsdk-grpc`
package (`import mavsdk_grpc as mavsdk`, bundled mavsdk_server), in two flights. 1: connect,
health_all_ok, arm, takeoff, offboard set_position_ned and set_attitude, land. 2: a geofence
(inclusion polygon) and a mission (takeoff, four waypoints, return to launch) uploaded with the
geofence and mission plugins, the mission read back, arm, start_mission, mission_progress to
the end, RTL, landed and disarmed at home. Exits non-zero on any failure; every wait has a
timeout. Default URL udpin://0.0.0.0:14540."""

import argparse
import asyncio
import math
import os
import sys
import time

from mavsdk_grpc import System
from mavsdk_grpc.geofence import FenceType, GeofenceData, Point, Polygon
from mavsdk_grpc.mission import MissionItem, MissionPlan
from mavsdk_grpc.offboard import Attitude, OffboardError, PositionNedYaw
from mavsdk_grpc.telemetry import FlightMode

EARTH_R = 6371000.0

T0 = time.monotonic()
DRONE = None  # the System, so main() can stop its mavsdk_server whatever happens


def log(msg):
    print(f"[{time.monotonic() - T0:6.2f}s] {msg}", flush=True)


async def first(aiter, pred, timeout, what):
    """The first item of an async stream that satisfies `pred`, within `timeout` s."""
    async def inner():
        async for x in aiter:
            if pred(x):
                return x
    try:
        return await asyncio.wait_for(inner(), timeout)
    except asyncio.TimeoutError:
        raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}") from None


async def ned(drone):
    pv = await first(drone.telemetry.position_velocity_ned(), lambda _: True, 5, "position")
    return pv.position, pv.velocity


async def run(url, grpc_port, alt):
    global DRONE
    drone = System(port=grpc_port)
    DRONE = drone
    log(f"connecting to {url} (mavsdk_server on gRPC port {grpc_port})")
    await asyncio.wait_for(drone.connect(system_address=url), 30)
    await first(drone.core.connection_state(), lambda s: s.is_connected, 30, "connection")
    log("connected")
    await first(drone.telemetry.health_all_ok(), bool, 20, "health_all_ok")
    log("health_all_ok")

    await asyncio.wait_for(drone.action.set_takeoff_altitude(alt), 10)
    await asyncio.wait_for(drone.action.arm(), 10)
    await first(drone.telemetry.armed(), bool, 5, "armed")
    log("armed")
    await asyncio.wait_for(drone.action.takeoff(), 10)
    await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > alt - 0.6, 30,
                f"takeoff to {alt} m")
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 10, "Hold")
    log("took off and holding")

    # Offboard position: a setpoint first, then start (MAVSDK streams at 20 Hz).
    p0, _ = await ned(drone)
    n0, e0 = p0.north_m, p0.east_m
    await drone.offboard.set_position_ned(PositionNedYaw(n0, e0, -alt, 0.0))
    try:
        await asyncio.wait_for(drone.offboard.start(), 10)
    except OffboardError as e:
        raise RuntimeError(f"offboard start failed: {e._result.result}") from None
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5, "OFFBOARD")
    log("offboard started")
    target = (n0 + 3.0, e0 + 2.0, -alt)
    await drone.offboard.set_position_ned(PositionNedYaw(*target, 90.0))
    await first(drone.telemetry.position_velocity_ned(),
                lambda pv: math.dist((pv.position.north_m, pv.position.east_m, pv.position.down_m),
                                     target) < 0.3,
                25, f"set_position_ned {target}")
    log(f"set_position_ned reached {target} (yaw 90°: facing east)")

    # Offboard attitude: nose down 5° while facing east must accelerate the vehicle east.
    await first(drone.telemetry.position_velocity_ned(),
                lambda pv: math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s) < 0.1, 10,
                "settled")
    await first(drone.telemetry.attitude_euler(), lambda a: abs(a.yaw_deg - 90.0) < 2.0, 10,
                "yaw 90°")
    hover = 0.5 / math.cos(math.radians(5.0))
    _, v1 = await ned(drone)
    await drone.offboard.set_attitude(Attitude(0.0, -5.0, 90.0, hover))
    await asyncio.sleep(2.0)
    p2, v2 = await ned(drone)
    dve, dvn = v2.east_m_s - v1.east_m_s, v2.north_m_s - v1.north_m_s
    log(f"set_attitude pitch -5° facing east for 2 s: Δv east {dve:.2f} m/s, north {dvn:.2f} m/s")
    # Expected g·tan(5°)·2 s ≈ 1.7 m/s east without wind; be lenient to gusts.
    if not (dve > 0.4 and abs(dvn) < 0.5 * dve):
        raise RuntimeError("set_attitude did not accelerate the vehicle forward (east)")
    # Back to a position hold before leaving offboard.
    await drone.offboard.set_position_ned(PositionNedYaw(p2.north_m, p2.east_m, -alt, 90.0))
    await asyncio.sleep(1.0)
    await asyncio.wait_for(drone.offboard.stop(), 10)
    log("offboard stopped")

    await asyncio.wait_for(drone.action.land(), 10)
    await first(drone.telemetry.in_air(), lambda a: not a, 40, "touchdown")
    log("landed")
    await first(drone.telemetry.armed(), lambda a: not a, 15, "auto-disarm")
    log("disarmed: offboard flight complete")
    await fly_mission(drone, alt)


def offset(lat0, lon0, north, east):
    return (lat0 + math.degrees(north / EARTH_R),
            lon0 + math.degrees(east / (EARTH_R * math.cos(math.radians(lat0)))))


async def fly_mission(drone, alt, side=8.0):
    """Geofence + mission upload, AUTO.MISSION (takeoff, 4 waypoints, RTL), landed home."""
    here = await first(drone.telemetry.position(), lambda _: True, 5, "position")
    lat0, lon0 = here.latitude_deg, here.longitude_deg
    fence = [Point(*offset(lat0, lon0, n, e)) for n, e in
             ((-side - 15, -side - 15), (2 * side + 15, -side - 15),
              (2 * side + 15, 2 * side + 15), (-side - 15, 2 * side + 15))]
    await asyncio.wait_for(drone.geofence.upload_geofence(
        GeofenceData(polygons=[Polygon(fence, FenceType.INCLUSION)], circles=[])), 10)
    log("geofence uploaded (inclusion polygon)")
    nan = float("nan")

    def item(north, east, action):
        lat, lon = offset(lat0, lon0, north, east)
        return MissionItem(lat, lon, alt, 5.0, False, nan, nan, MissionItem.CameraAction.NONE,
                           nan, nan, nan, nan, nan, action)

    items = [item(0, 0, MissionItem.VehicleAction.TAKEOFF)]
    items += [item(n, e, MissionItem.VehicleAction.NONE)
              for n, e in ((side, 0), (side, side), (0, side), (0, 0))]
    await drone.mission.set_return_to_launch_after_mission(True)
    await asyncio.wait_for(drone.mission.upload_mission(MissionPlan(items)), 15)
    back = await asyncio.wait_for(drone.mission.download_mission(), 15)
    if len(back.mission_items) != len(items) or any(
            abs(a.latitude_deg - b.latitude_deg) > 1e-6 or abs(a.longitude_deg - b.longitude_deg) > 1e-6
            for a, b in zip(back.mission_items, items)):
        raise RuntimeError(f"mission read back differs: {len(back.mission_items)} items")
    log(f"mission uploaded and read back: {len(items)} items + return to launch")
    await asyncio.wait_for(drone.action.arm(), 10)
    await asyncio.wait_for(drone.mission.start_mission(), 10)
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.MISSION, 10, "MISSION")
    log("mission started")
    await first(drone.mission.mission_progress(),
                lambda p: p.total > 0 and p.current == p.total, 120, "the end of the mission")
    log("mission progress: all items done")
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, 30,
                "return to launch")
    await first(drone.telemetry.in_air(), lambda a: not a, 60, "touchdown after RTL")
    await first(drone.telemetry.armed(), lambda a: not a, 15, "auto-disarm")
    p = await first(drone.telemetry.position(), lambda _: True, 5, "position")
    d = math.hypot((p.latitude_deg - lat0) * math.radians(1) * EARTH_R,
                   (p.longitude_deg - lon0) * math.radians(1) * EARTH_R * math.cos(math.radians(lat0)))
    if d > 2.0:
        raise RuntimeError(f"landed {d:.1f} m from home")
    log(f"landed {d:.1f} m from home, disarmed: mission complete")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--url", default="udpin://0.0.0.0:14540")
    ap.add_argument("--grpc-port", type=int, default=50051)
    ap.add_argument("--alt", type=float, default=3.0)
    ap.add_argument("--timeout", type=float, default=220.0, help="whole-run limit, s")
    args = ap.parse_args()
    rc = 1
    # Not asyncio.run(): on failure its task cancellation can hang on gRPC streams.
    loop = asyncio.new_event_loop()
    try:
        loop.run_until_complete(asyncio.wait_for(run(args.url, args.grpc_port, args.alt),
                                                 args.timeout))
        print("mission_mavsdk: OK", flush=True)
        rc = 0
    except asyncio.TimeoutError:
        log(f"FAILED: mission timeout ({args.timeout:.0f} s)")
    except Exception as e:  # noqa: BLE001 - report any failure as a non-zero exit
        log(f"FAILED: {type(e).__name__}: {e}")
    finally:
        if DRONE is not None:
            proc = getattr(DRONE, "_server_process", None)
            try:
                if proc is not None:
                    proc.kill()
                    proc.wait(timeout=5)  # reap it: os._exit skips MAVSDK's atexit cleanup
            except Exception:  # noqa: BLE001
                pass
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":
    main()

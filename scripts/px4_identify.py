#!/usr/bin/env python3
"""Identify PX4's inner loop as an offboard client sees it.

Two sub-commands:

  px4_identify.py fly --out DIR [--connect udpin:127.0.0.1:14540]
      Flies small attitude and thrust steps through SET_ATTITUDE_TARGET on a PX4 vehicle (run it
      inside ../shared/px4-sih/fly.sh), between them a slow position hold of its own, and records
      every ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ATTITUDE_TARGET and HIGHRES_IMU it receives and
      every setpoint it sends (DIR/raw.csv, DIR/steps.json).

  px4_identify.py fit DIR [--json OUT] [--png OUT]
      Cuts the recording into the steps, measures each response model-free (dead time, 10-90 %
      rise time, overshoot) and fits
          attitude (roll, pitch):  θ(s)/θ_sp(s) = wn² e^{-Ls} / (s² + 2ζ wn s + wn²)
          thrust → vertical acceleration:  a(s)/T_sp(s) = K e^{-Ls} / (τ s + 1)
      (acceleration = the derivative of LOCAL_POSITION_NED's velocity, as the bridge sees it; the
      accelerometer of HIGHRES_IMU is fitted too, for comparison). Writes the numbers as JSON and a
      figure of every step with its fit.

Time: every sample is placed on the vehicle clock (time_boot_ms); a setpoint is placed at the
vehicle time of the newest message received when it was sent, so the dead time is the one a
client sees (sending, PX4's scheduling and estimator, telemetry), not PX4's internal one alone.
"""
import argparse
import csv
import json
import math
import os
import sys
import time

GRAVITY = 9.80665


# ---------------------------------------------------------------------------------------------
# flying
# ---------------------------------------------------------------------------------------------

def euler_to_q(roll, pitch, yaw):
    """ZYX Euler (body FRD → NED) → [w, x, y, z] (as MAVSDK and PX4 build it)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def q_to_euler(q):
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class Vehicle:
    def __init__(self, url):
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.m = mavutil.mavlink_connection(url, source_system=1, source_component=191)
        self.t0 = time.monotonic()
        self.rows = []  # (kind, wall, vehicle_ms, v1..v7)
        self.last_ms = None
        self.pos = None  # (x, y, z, vx, vy, vz)
        self.att = None  # (roll, pitch, yaw)
        self.hb = None

    def wall(self):
        return time.monotonic() - self.t0

    def pump(self, timeout=0.0):
        """Read everything pending; record the messages we identify with."""
        end = time.monotonic() + timeout
        while True:
            msg = self.m.recv_match(blocking=False)
            if msg is None:
                if time.monotonic() >= end:
                    return
                time.sleep(0.0005)
                continue
            if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
                continue
            t = msg.get_type()
            w = self.wall()
            if t == "HEARTBEAT":
                self.hb = msg
            elif t == "LOCAL_POSITION_NED":
                self.last_ms = msg.time_boot_ms
                self.pos = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
                self.rows.append(("pos", w, msg.time_boot_ms, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, 0))
            elif t == "ATTITUDE_QUATERNION":
                self.last_ms = msg.time_boot_ms
                r, p, y = q_to_euler([msg.q1, msg.q2, msg.q3, msg.q4])
                self.att = (r, p, y)
                self.rows.append(("att", w, msg.time_boot_ms, r, p, y, msg.rollspeed, msg.pitchspeed, msg.yawspeed, 0))
            elif t == "ATTITUDE_TARGET":
                r, p, y = q_to_euler(list(msg.q))
                self.rows.append(("att_target", w, msg.time_boot_ms, r, p, y, msg.thrust, 0, 0, 0))
            elif t == "HIGHRES_IMU":
                self.rows.append(("imu", w, msg.time_usec // 1000, msg.xacc, msg.yacc, msg.zacc, 0, 0, 0, 0))
            elif t == "STATUSTEXT":
                print(f"  PX4: {msg.text}", file=sys.stderr)

    def command(self, cmd, p=(0, 0, 0, 0, 0, 0, 0)):
        self.m.mav.command_long_send(1, 1, cmd, 0, *p)

    def rate(self, msg_id, hz):
        self.command(511, (msg_id, 1e6 / hz, 0, 0, 0, 0, 0))

    def setpoint(self, roll, pitch, yaw, thrust):
        q = euler_to_q(roll, pitch, yaw)
        ms = self.last_ms or 0
        self.m.mav.set_attitude_target_send(ms, 1, 1, 7, q, 0, 0, 0, thrust)
        self.rows.append(("sp", self.wall(), ms, roll, pitch, yaw, thrust, 0, 0, 0))

    def param(self, name):
        for _ in range(5):
            self.m.mav.param_request_read_send(1, 1, name.encode(), -1)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                msg = self.m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if msg is not None and msg.param_id == name:
                    return msg.param_value
        raise SystemExit(f"could not read {name}")


def fly(args):
    v = Vehicle(args.connect)
    print("waiting for PX4's heartbeat", file=sys.stderr)
    if v.m.wait_heartbeat(timeout=30) is None:
        raise SystemExit("no heartbeat")
    for msg_id, hz in ((31, 200), (32, 100), (83, 100), (105, 100)):
        v.rate(msg_id, hz)
    hover = v.param("MPC_THR_HOVER")
    print(f"MPC_THR_HOVER = {hover}", file=sys.stderr)
    end = time.monotonic() + 5
    while v.pos is None or v.att is None:
        v.pump(0.05)
        if time.monotonic() > end:
            raise SystemExit("no position / attitude")
    yaw = v.att[2]
    p0 = v.pos[:3]

    period = 0.01
    state = {"next": time.monotonic(), "hover": hover}

    def hold_cmd(target):
        """A slow position hold (PD on the EKF estimate, NED) → roll, pitch, thrust."""
        x, y, z, vx, vy, vz = v.pos
        ax = -1.0 * (x - target[0]) - 1.6 * vx
        ay = -1.0 * (y - target[1]) - 1.6 * vy
        az = -1.5 * (z - target[2]) - 2.0 * vz
        fwd = math.cos(yaw) * ax + math.sin(yaw) * ay
        right = -math.sin(yaw) * ax + math.cos(yaw) * ay
        pitch = -math.atan2(fwd, GRAVITY)
        roll = math.atan2(right, GRAVITY)
        thrust = state["hover"] * (1 - az / GRAVITY) / (math.cos(roll) * math.cos(pitch))
        return max(-0.35, min(0.35, roll)), max(-0.35, min(0.35, pitch)), max(0.05, min(0.95, thrust))

    def run(duration, cmd_of_t):
        t_start = time.monotonic()
        while True:
            now = time.monotonic()
            if now - t_start >= duration:
                return
            v.pump(max(0.0, state["next"] - now))
            state["next"] += period
            r, p, th = cmd_of_t(time.monotonic() - t_start)
            v.setpoint(r, p, yaw, th)

    # Proof of life, OFFBOARD, arm.
    run(1.5, lambda t: (0.0, 0.0, 0.0))
    v.command(176, (1, 6, 0, 0, 0, 0, 0))
    run(1.0, lambda t: (0.0, 0.0, 0.0))
    v.command(400, (1, 0, 0, 0, 0, 0, 0))
    run(0.5, lambda t: (0.0, 0.0, 0.0))
    if v.hb is None or not (v.hb.base_mode & 128):
        raise SystemExit("not armed")
    print("armed; climbing", file=sys.stderr)
    alt = args.altitude
    target = [p0[0], p0[1], p0[2]]

    def climb(t):
        target[2] = p0[2] - min(alt, alt * t / 6.0)
        return hold_cmd(target)

    run(8.0, climb)
    run(4.0, lambda t: hold_cmd(target))

    # Hover thrust as flown: the mean thrust of the last 2 s of the hold.
    def settle_and_freeze():
        acc = []

        def f(t):
            c = hold_cmd(target)
            if t > 2.0:
                acc.append(c)
            return c

        run(4.0, f)
        return tuple(sum(c[i] for c in acc) / len(acc) for i in range(3))

    steps = []
    plan = []
    for rep in range(args.repeats):
        for axis in ("roll", "pitch"):
            for amp_deg in (4.0, -4.0, 8.0, -8.0):
                plan.append((axis, math.radians(amp_deg), 1.2))
        for amp in (0.08, -0.08, 0.08, -0.08):
            plan.append(("thrust", amp, 0.5))
    for axis, amp, hold in plan:
        base = settle_and_freeze()
        t_on = v.wall()
        ms_on = v.last_ms

        def step(t, axis=axis, amp=amp, hold=hold, base=base):
            r, p, th = base
            if t < hold:
                if axis == "roll":
                    r += amp
                elif axis == "pitch":
                    p += amp
                else:
                    th += amp
            return r, p, th

        run(2 * hold, step)
        steps.append({"axis": axis, "amplitude": amp, "hold_s": hold, "wall_on": t_on,
                      "vehicle_ms_on": ms_on, "base": base})
        print(f"  step {axis} {amp:+.3f} done", file=sys.stderr)
    print("landing", file=sys.stderr)
    run(3.0, lambda t: hold_cmd(target))
    v.command(21)
    end = time.monotonic() + 40
    while time.monotonic() < end:
        v.pump(0.1)
        if v.hb is not None and not (v.hb.base_mode & 128):
            break
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "raw.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["kind", "wall_s", "vehicle_ms", "a", "b", "c", "d", "e", "f", "g"])
        w.writerows(v.rows)
    with open(os.path.join(args.out, "steps.json"), "w") as f:
        json.dump({"hover_param": hover, "yaw": yaw, "steps": steps}, f, indent=1)
    print(f"recorded {len(v.rows)} rows, {len(steps)} steps in {args.out}", file=sys.stderr)


# ---------------------------------------------------------------------------------------------
# fitting
# ---------------------------------------------------------------------------------------------

def load(dirname):
    import numpy as np

    rows = {}
    with open(os.path.join(dirname, "raw.csv")) as f:
        r = csv.reader(f)
        next(r)
        for row in r:
            rows.setdefault(row[0], []).append([float(x) for x in row[1:]])
    data = {k: np.array(v) for k, v in rows.items()}
    with open(os.path.join(dirname, "steps.json")) as f:
        meta = json.load(f)
    return data, meta


def wall_to_vehicle(data):
    """Vehicle ms as a function of wall s: the lower envelope of (wall, ms) pairs (the samples
    that waited least on the link) with the clock rate fitted over the run."""
    import numpy as np

    a = data["att"]
    wall, ms = a[:, 0], a[:, 1]
    rate, off = np.polyfit(wall, ms, 1)
    resid = ms - (rate * wall + off)
    off += np.percentile(resid, 95)  # newest-sample alignment
    return lambda w: rate * w + off, rate / 1000.0


def second_order_delay(t, wn, zeta, delay):
    """Unit step response of wn²/(s²+2ζwn s+wn²) e^{-Ls}, for t ≥ 0 (sampled exactly)."""
    import numpy as np

    tt = np.clip(t - delay, 0.0, None)
    if zeta < 1.0:
        wd = wn * math.sqrt(1 - zeta * zeta)
        y = 1 - np.exp(-zeta * wn * tt) * (np.cos(wd * tt) + zeta / math.sqrt(1 - zeta * zeta) * np.sin(wd * tt))
    elif abs(zeta - 1.0) < 1e-9:
        y = 1 - np.exp(-wn * tt) * (1 + wn * tt)
    else:
        s1 = -wn * (zeta - math.sqrt(zeta * zeta - 1))
        s2 = -wn * (zeta + math.sqrt(zeta * zeta - 1))
        y = 1 + (s2 * np.exp(s1 * tt) - s1 * np.exp(s2 * tt)) / (s1 - s2)
    return np.where(t >= delay, y, 0.0)


def first_order_delay(t, tau, delay):
    import numpy as np

    tt = np.clip(t - delay, 0.0, None)
    return np.where(t >= delay, 1 - np.exp(-tt / tau), 0.0)


def metrics(t, y):
    """Model-free step metrics of a normalised response y (final value 1): dead time (first
    crossing of 10 %... reported as the 5 % crossing), 10-90 % rise time, overshoot."""
    import numpy as np

    def cross(level):
        idx = np.nonzero(y >= level)[0]
        if len(idx) == 0:
            return float("nan")
        i = idx[0]
        if i == 0:
            return float(t[0])
        return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))

    t5, t10, t90 = cross(0.05), cross(0.1), cross(0.9)
    return {"delay_s": t5, "rise_s": t90 - t10, "overshoot": float(max(0.0, np.max(y) - 1.0))}


def fit(args):
    import numpy as np
    from scipy.optimize import least_squares

    att_sets, thr_sets, imu_sets = [], [], []
    metas = []
    for dirname in args.dir:
        data, meta = load(dirname)
        metas.append(meta)
        to_ms, clock_rate = wall_to_vehicle(data)
        att, pos, imu = data["att"], data["pos"], data.get("imu")
        t_att = att[:, 1] / 1000.0
        t_pos = pos[:, 1] / 1000.0
        vz_up = -pos[:, 7]
        edges = []
        for s in meta["steps"]:
            t0 = to_ms(s["wall_on"]) / 1000.0
            # the step on, and the step back (an edge of the opposite sign), each observed for
            # hold_s
            edges.append((dict(s), t0))
            back = dict(s)
            back["amplitude"] = -s["amplitude"]
            back["edge"] = "off"
            edges.append((back, t0 + s["hold_s"]))
        for s, t_on in edges:
            hold = s["hold_s"]
            if s["axis"] in ("roll", "pitch"):
                col = 2 if s["axis"] == "roll" else 3
                sel = (t_att >= t_on - 0.2) & (t_att <= t_on + hold)
                t = t_att[sel] - t_on
                base = np.mean(att[(t_att >= t_on - 0.3) & (t_att < t_on), col])
                y = (att[sel, col] - base) / s["amplitude"]
                att_sets.append((s, t, y))
            else:
                sel = (t_pos >= t_on) & (t_pos <= t_on + hold)
                t = t_pos[sel] - t_on
                pre = (t_pos >= t_on - 0.3) & (t_pos < t_on)
                # velocity change relative to the pre-step trend (the hold was settled)
                slope, icpt = np.polyfit(t_pos[pre] - t_on, vz_up[pre], 1)
                y = (vz_up[sel] - (icpt + slope * t)) / s["amplitude"]
                thr_sets.append((s, t, y))
                if imu is not None and len(imu):
                    t_imu = imu[:, 1] / 1000.0
                    acc_up = -imu[:, 4]
                    sel = (t_imu >= t_on - 0.1) & (t_imu <= t_on + 0.3)
                    ti = t_imu[sel] - t_on
                    base = np.mean(acc_up[(t_imu >= t_on - 0.3) & (t_imu < t_on)])
                    imu_sets.append((s, ti, (acc_up[sel] - base) / s["amplitude"]))
    out = {"source": "scripts/px4_identify.py on ../shared/px4-sih (PX4 v1.17 SITL, SIH quadx)",
           "flights": len(metas), "hover_param": metas[0]["hover_param"], "steps": []}

    def fit_att(sets):
        def res(p):
            wn, zeta, delay = p
            return np.concatenate([second_order_delay(t, wn, zeta, delay) - y for _, t, y in sets])

        r = least_squares(res, [15.0, 0.7, 0.03], bounds=([1.0, 0.2, 0.0], [80.0, 2.0, 0.3]))
        return r.x

    def thr_response(t, k, tau, delay, drag):
        """Vertical velocity change after a unit thrust step: a lagged thrust
        (tau, delay) against a linear drag (the airframe's, fitted too), exact per sample."""
        y = np.zeros_like(t)
        f, v = 0.0, 0.0
        for i in range(1, len(t)):
            h = t[i] - t[i - 1]
            for sub in range(4):
                tm = t[i - 1] + (sub + 0.5) * h / 4
                target = 1.0 if tm >= delay else 0.0
                f += (target - f) * (1 - math.exp(-(h / 4) / tau))
                v += (k * f - drag * v) * h / 4
            y[i] = v
        return y

    def fit_thr(sets):
        def res(p):
            return np.concatenate([thr_response(t, *p) - y for _, t, y in sets])

        r = least_squares(res, [19.6, 0.03, 0.01, 1.0],
                          bounds=([1.0, 0.002, 0.0, 0.0], [60.0, 1.0, 0.3, 5.0]))
        return r.x

    wn, zeta, delay = fit_att(att_sets)
    k, tau, tdelay, drag = fit_thr(thr_sets)
    tt = np.linspace(0, 1.2, 1201)
    model_att = metrics(tt, second_order_delay(tt, wn, zeta, delay))
    model_thr = metrics(tt, first_order_delay(tt, tau, tdelay))
    # Model-free metrics per step (smoothed slightly for the acceleration: it is a derivative).
    per_att = []
    for s, t, y in att_sets:
        m = metrics(t[t >= 0], y[t >= 0])
        per_att.append(m)
        out["steps"].append({"axis": s["axis"], "amplitude": s["amplitude"], **m})
    def med(ms, key):
        return float(np.nanmedian([m[key] for m in ms]))

    out["attitude"] = {
        "model": "wn^2 e^{-Ls} / (s^2 + 2 zeta wn s + wn^2), roll and pitch setpoint -> angle",
        "wn_rad_s": float(wn), "zeta": float(zeta), "delay_s": float(delay),
        "model_metrics": model_att,
        "measured_median": {k2: med(per_att, k2) for k2 in ("delay_s", "rise_s", "overshoot")},
    }
    out["thrust"] = {
        "model": "K e^{-Ls} / (tau s + 1), normalised thrust -> vertical acceleration, fitted to "
                 "the EKF velocity (LOCAL_POSITION_NED) with a linear drag term",
        "gain_m_s2_per_unit": float(k), "tau_s": float(tau), "delay_s": float(tdelay),
        "drag_per_s": float(drag), "implied_hover_thrust": float(GRAVITY / k),
        "model_metrics": model_thr,
    }
    if imu_sets:
        def res_imu(p):
            ki, taui, di = p
            return np.concatenate([ki * first_order_delay(t, taui, di) - y for _, t, y in imu_sets])

        ki, taui, di = least_squares(res_imu, [19.6, 0.03, 0.01],
                                     bounds=([1.0, 0.002, 0.0], [60.0, 1.0, 0.3])).x
        out["thrust_imu"] = {"model": "the same, fitted to HIGHRES_IMU's specific force (first 0.3 s)",
                             "gain_m_s2_per_unit": float(ki), "tau_s": float(taui), "delay_s": float(di)}
    def clean(v):  # JSON has no NaN: a metric a step never reached is null
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v

    text = json.dumps(clean(out), indent=1, allow_nan=False)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    print(text)
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        ax = axes[0]
        for s, t, y in att_sets:
            ax.plot(t, y, color="tab:blue" if s["axis"] == "roll" else "tab:orange", alpha=0.35, lw=1)
        ax.plot(tt, second_order_delay(tt, wn, zeta, delay), "k", lw=2,
                label=f"fit: wn {wn:.1f} rad/s, ζ {zeta:.2f}, L {1000 * delay:.0f} ms")
        ax.set_xlim(-0.1, 1.2)
        ax.set_xlabel("time since the setpoint step (s)")
        ax.set_ylabel("angle / step")
        ax.set_title("PX4 SIH: roll (blue) and pitch (orange) steps")
        ax.legend(loc="lower right")
        ax.grid(alpha=0.3)
        ax = axes[1]
        for s, t, y in thr_sets:
            ax.plot(t, y, color="tab:green", alpha=0.5, lw=1)
        tv = np.linspace(0, 0.6, 601)
        ax.plot(tv, thr_response(tv, k, tau, tdelay, drag), "k", lw=2,
                label=f"fit: K {k:.1f} m/s², τ {1000 * tau:.0f} ms, L {1000 * tdelay:.0f} ms, drag {drag:.2f}/s")
        ax.set_xlim(-0.02, 0.6)
        ax.set_xlabel("time since the thrust step (s)")
        ax.set_ylabel("vertical velocity change / thrust step (m/s)")
        ax.set_title("PX4 SIH: thrust steps (EKF velocity)")
        ax.legend(loc="lower right")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fly")
    f.add_argument("--connect", default="udpin:127.0.0.1:14540")
    f.add_argument("--out", required=True)
    f.add_argument("--altitude", type=float, default=5.0)
    f.add_argument("--repeats", type=int, default=2)
    g = sub.add_parser("fit")
    g.add_argument("dir", nargs="+")
    g.add_argument("--json")
    g.add_argument("--png")
    a = ap.parse_args()
    (fly if a.cmd == "fly" else fit)(a)


if __name__ == "__main__":
    main()

//! Test helpers for the bridge: a tiny scripted PX4-like vehicle over UDP (for faults adp-sim
//! cannot produce), and runners that fly the bridge in-process against it or against adp-sim.
//! Loopback only, free ports, every wait under a timeout.

use std::net::UdpSocket;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::time::Instant;

use adp_bridge::app::{self, Config, RawConfig, Summary};
use mavlink::dialects::common::{self as mav, MavMessage};
use mavlink::{AsyncMavConnection, MavHeader, MavlinkVersion};
use nalgebra::{UnitQuaternion, Vector3};
use tokio_util::sync::CancellationToken;

/// Faults and behaviour of the fake vehicle. Times are vehicle seconds after arming.
#[derive(Clone, Debug)]
pub struct FakeOpts {
    /// Vehicle clock ÷ wall clock.
    pub speed: f64,
    /// Refuse the first N OFFBOARD requests (TEMPORARILY_REJECTED).
    pub refuse_offboard: u32,
    /// Stop LOCAL_POSITION_NED this long after arming.
    pub stop_position_after: Option<f64>,
    /// No HEARTBEAT over (start, length) after arming (positions keep flowing).
    pub heartbeat_gap: Option<(f64, f64)>,
    /// NaN positions from this time after arming.
    pub nan_after: Option<f64>,
    /// time_boot_ms restarts from 0 at this time after arming.
    pub reboot_after: Option<f64>,
    /// A second autopilot (sysid 2) on the same link, with garbage telemetry, from arming on
    /// (after the bridge locked onto sysid 1).
    pub second_autopilot: bool,
    /// Talk MAVLink 1.
    pub mavlink1: bool,
    /// Switch to POSCTL (a pilot taking over) at this time after arming.
    pub pilot_takeover_after: Option<f64>,
    /// Disarm (the pilot landed it) at this time after arming, once in POSCTL.
    pub pilot_disarms_after: Option<f64>,
    /// A STATUSTEXT (WARNING) sent when the pilot takes over (a failsafe's reason).
    pub takeover_text: Option<&'static str>,
    /// No HEARTBEAT at all (not even in replies) over (start, length), vehicle s since boot.
    pub heartbeat_gap_since_boot: Option<(f64, f64)>,
    /// Behave like ArduPilot Copter (mode numbers, autopilot 3) with this GUID_OPTIONS.
    pub ardupilot_guid_options: Option<f32>,
    /// Sign everything and accept only signed input with this key.
    pub signing_key: Option<[u8; 32]>,
    /// The vehicle is displaced by this NED offset (m) at this time after arming (a gust, an
    /// estimator reset).
    pub position_jump_after: Option<(f64, [f64; 3])>,
    /// Vehicle seconds after boot before it is ready to arm: until then SYS_STATUS's pre-arm
    /// bit is clear and, ArduPilot-like, the EKF reports constant-position mode (flags
    /// 0x00a7) and no LOCAL_POSITION_NED is sent (as ArduPilot SITL before "EKF3 IMU0 is using
    /// GPS"); then flags 0x033f and positions.
    pub ready_after: f64,
    /// Answer every SET_MESSAGE_INTERVAL with this instead of ACCEPTED (and ignore it).
    pub interval_answer: Option<mav::MavResult>,
    /// ArduPilot: REQUEST_DATA_STREAM rates are capped at this (Hz).
    pub data_stream_max_hz: f64,
    /// Refuse arming: COMMAND_ACK FAILED, then this STATUSTEXT (ArduPilot's order).
    pub refuse_arm: Option<&'static str>,
    /// Close the link (drop the connection) at this vehicle time after boot.
    pub die_at: Option<f64>,
    /// Close the link this long (vehicle s) after arming.
    pub die_after_arm: Option<f64>,
    /// Send no SYS_STATUS.
    pub no_sys_status: bool,
    /// SYS_STATUS never carries the pre-arm bit (older PX4, other stacks).
    pub no_prearm_bit: bool,
    /// Link blackout both ways over (start, length) after arming: nothing sent, everything
    /// received dropped (the vehicle flies on: offboard loss → POSCTL after 1 s).
    pub blackout: Option<(f64, f64)>,
    /// LOCAL_POSITION_NED and ATTITUDE_QUATERNION every this many 10 ms ticks (1 = 100 Hz).
    pub position_every: u64,
}

impl Default for FakeOpts {
    fn default() -> Self {
        FakeOpts {
            speed: 5.0,
            refuse_offboard: 0,
            stop_position_after: None,
            heartbeat_gap: None,
            nan_after: None,
            reboot_after: None,
            second_autopilot: false,
            mavlink1: false,
            pilot_takeover_after: None,
            pilot_disarms_after: None,
            takeover_text: None,
            heartbeat_gap_since_boot: None,
            ardupilot_guid_options: None,
            signing_key: None,
            position_jump_after: None,
            ready_after: 0.0,
            interval_answer: None,
            data_stream_max_hz: 50.0,
            refuse_arm: None,
            die_at: None,
            die_after_arm: None,
            no_sys_status: false,
            no_prearm_bit: false,
            blackout: None,
            position_every: 1,
        }
    }
}

/// What the fake vehicle received and did (wall seconds since its start).
#[derive(Clone, Debug, Default)]
pub struct FakeLog {
    /// SET_ATTITUDE_TARGET received: (wall s, vehicle mode at the time, message).
    pub setpoints: Vec<(f64, u32, mav::SET_ATTITUDE_TARGET_DATA)>,
    /// COMMAND_LONGs received: (wall s, message).
    pub commands: Vec<(f64, mav::COMMAND_LONG_DATA)>,
    /// Wall time of the last LOCAL_POSITION_NED sent.
    pub last_position_sent: f64,
    /// Wall time arming happened.
    pub armed_at: Option<f64>,
    /// Final state.
    pub armed: bool,
    /// Final custom mode.
    pub mode: u32,
    /// Final position NED.
    pub p_ned: [f64; 3],
    /// HEARTBEATs from the bridge: (sysid, compid, type, autopilot).
    pub bridge_heartbeats: Vec<(u8, u8, u8, u8)>,
    /// REQUEST_DATA_STREAMs: (stream id, rate).
    pub data_streams: Vec<(u8, u16)>,
    /// PARAM_SETs: (name, value).
    pub param_sets: Vec<(String, f32)>,
    /// Wall time the link was closed (`die_at`, `die_after_arm`), and when.
    pub died_at: Option<f64>,
    /// When the link was closed.
    pub died: Option<Instant>,
    /// When the fake was stopped ([`Fake::stop`]: the test's run had returned).
    pub stopped: Option<Instant>,
}

impl FakeLog {
    /// How long after the fake closed the link it was stopped (the bridge's run had ended).
    pub fn closed_to_stopped(&self) -> Option<Duration> {
        Some(self.stopped?.duration_since(self.died?))
    }
}

impl FakeLog {
    /// Commands with this MAV_CMD id.
    pub fn commands_of(&self, id: u32) -> Vec<&mav::COMMAND_LONG_DATA> {
        self.commands
            .iter()
            .filter(|(_, c)| c.command as u32 == id)
            .map(|(_, c)| c)
            .collect()
    }
    /// DO_SET_MODE requests for PX4 main/sub mode.
    pub fn set_modes(&self, main: f32, sub: f32) -> usize {
        self.commands_of(176)
            .iter()
            .filter(|c| c.param2 == main && c.param3 == sub)
            .count()
    }
}

pub const OFFBOARD: u32 = 6 << 16;
pub const HOLD: u32 = (4 << 16) | (3 << 24);
pub const LAND: u32 = (4 << 16) | (6 << 24);
pub const POSCTL: u32 = 3 << 16;

/// A running fake vehicle.
pub struct Fake {
    pub log: Arc<Mutex<FakeLog>>,
    stop: CancellationToken,
    task: tokio::task::JoinHandle<()>,
    /// Its TCP port ([`Fake::start_tcp`]).
    pub port: Option<u16>,
}

impl Fake {
    /// Start it, sending to the bridge at `bridge_port` on 127.0.0.1.
    pub async fn start(bridge_port: u16, opts: FakeOpts) -> Fake {
        let mut conn =
            mavlink::connect_async::<MavMessage>(&format!("udpout:127.0.0.1:{bridge_port}"))
                .await
                .expect("fake vehicle socket");
        conn.set_allow_recv_any_version(true);
        if opts.mavlink1 {
            conn.set_protocol_version(MavlinkVersion::V1);
        }
        if let Some(k) = opts.signing_key {
            conn.setup_signing(Some(mavlink::SigningConfig::new(k, 7, true, false)));
        }
        let log = Arc::new(Mutex::new(FakeLog::default()));
        let stop = CancellationToken::new();
        let task = tokio::spawn(run_fake(conn, opts, log.clone(), stop.clone()));
        Fake {
            log,
            stop,
            task,
            port: None,
        }
    }

    /// Start it as a TCP server on 127.0.0.1:`port` (0: a free one; see [`Fake::port`]), like
    /// ArduPilot SITL's SERIAL0: it serves the first client that connects
    /// (`tcpout:127.0.0.1:PORT`), with TCP_NODELAY as ArduPilot's SITL sockets (Nagle's
    /// batching would starve a 100 Hz stream on a sped-up or paused clock).
    pub async fn start_tcp(port: u16, opts: FakeOpts) -> Fake {
        let listener = std::net::TcpListener::bind(("127.0.0.1", port)).expect("fake TCP listener");
        let port = listener.local_addr().unwrap().port();
        listener.set_nonblocking(true).unwrap();
        let listener = tokio::net::TcpListener::from_std(listener).unwrap();
        let log = Arc::new(Mutex::new(FakeLog::default()));
        let stop = CancellationToken::new();
        let (l, st) = (log.clone(), stop.clone());
        let task = tokio::spawn(async move {
            let stream = tokio::select! {
                a = listener.accept() => a.expect("accept").0,
                () = st.cancelled() => return,
            };
            drop(listener); // one client, as SITL's SERIAL0
            stream.set_nodelay(true).unwrap();
            let cfg = mavlink::TcpConfig::from_stream(stream.into_std().unwrap()).unwrap();
            let mut conn = mavlink::AsyncConnectable::connect_async::<MavMessage>(&cfg)
                .await
                .expect("fake vehicle TCP connection");
            conn.set_allow_recv_any_version(true);
            run_fake(conn, opts, l, st).await;
        });
        Fake {
            log,
            stop,
            task,
            port: Some(port),
        }
    }

    /// Stop it and return its log.
    pub async fn stop(self) -> FakeLog {
        self.log.lock().unwrap().stopped = Some(Instant::now());
        self.stop.cancel();
        tokio::time::timeout(Duration::from_secs(5), self.task)
            .await
            .expect("fake vehicle did not stop")
            .ok();
        self.log.lock().unwrap().clone()
    }
}

struct Vehicle {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: UnitQuaternion<f64>,
    armed: bool,
    mode: u32,
    last_setpoint: f64,
    landed_since: Option<f64>,
    refusals_left: u32,
    thrust: f64,
}

const MASS: f64 = 2.0;
const G: f64 = 9.8;
const HOVER: f64 = 0.5;

/// ArduPilot Copter mode number of an (internal, PX4-encoded) mode.
fn ardupilot_mode(mode: u32) -> u32 {
    match mode {
        OFFBOARD => 20, // GUIDED_NOGPS
        LAND => 9,
        POSCTL => 2, // ALT_HOLD
        _ => 5,      // LOITER
    }
}

fn hb(ardupilot: bool, mode: u32, armed: bool, on_ground: bool) -> MavMessage {
    let mut base = mav::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
        custom_mode: if ardupilot {
            ardupilot_mode(mode)
        } else {
            mode
        },
        mavtype: mav::MavType::MAV_TYPE_QUADROTOR,
        autopilot: if ardupilot {
            mav::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
        } else {
            mav::MavAutopilot::MAV_AUTOPILOT_PX4
        },
        base_mode: base,
        // PX4: STANDBY disarmed; ArduPilot: STANDBY while landed (land_complete).
        system_status: if (ardupilot && on_ground) || (!ardupilot && !armed) {
            mav::MavState::MAV_STATE_STANDBY
        } else {
            mav::MavState::MAV_STATE_ACTIVE
        },
        mavlink_version: 3,
    })
}

/// Stream rates (Hz, 0 = off) the fake sends at, from its 100 Hz tick.
#[derive(Clone, Copy, Debug)]
struct Rates {
    position: f64,
    quaternion: f64,
    euler: f64,
    ext_state: f64,
    sys_status: f64,
    ekf: f64,
}

impl Rates {
    /// PX4 streams everything by default; ArduPilot SITL (default parameters) nothing until
    /// asked.
    fn initial(ardupilot: bool) -> Rates {
        if ardupilot {
            Rates {
                position: 0.0,
                quaternion: 0.0,
                euler: 0.0,
                ext_state: 0.0,
                sys_status: 0.0,
                ekf: 0.0,
            }
        } else {
            Rates {
                position: 100.0,
                quaternion: 100.0,
                euler: 0.0,
                ext_state: 5.0,
                sys_status: 5.0,
                ekf: 0.0,
            }
        }
    }
}

/// Due at tick `k` for a stream at `hz` (100 Hz tick).
fn due(k: u64, hz: f64) -> bool {
    hz > 0.0 && k.is_multiple_of(((100.0 / hz).round() as u64).max(1))
}

/// ArduPilot's EKF_STATUS_REPORT (not in the common dialect), framed by hand: MAVLink 2 from
/// 1/1, CRC_EXTRA 71.
fn ekf_status_frame(flags: u16, seq: u8) -> mavlink::MAVLinkMessageRaw {
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    let b = raw.as_mut_slice();
    b[..10].copy_from_slice(&[0xFD, 22, 0, 0, seq, 1, 1, 193, 0, 0]);
    b[10..32].fill(0);
    b[30..32].copy_from_slice(&flags.to_le_bytes());
    let crc = mavlink::calculate_crc(&b[1..32], 71);
    b[32..34].copy_from_slice(&crc.to_le_bytes());
    mavlink::MAVLinkMessageRaw::V2(raw)
}

fn statustext(severity: mav::MavSeverity, text: &str) -> MavMessage {
    MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA {
        severity,
        text: text.into(),
        id: 0,
        chunk_seq: 0,
    })
}

fn ack(cmd: mav::MavCmd, result: mav::MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
        command: cmd,
        result,
        progress: 0,
        result_param2: 0,
        target_system: 0,
        target_component: 0,
    })
}

async fn run_fake(
    conn: mavlink::AsyncConnection<MavMessage>,
    o: FakeOpts,
    log: Arc<Mutex<FakeLog>>,
    stop: CancellationToken,
) {
    let h1 = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let h2 = MavHeader {
        system_id: 2,
        component_id: 1,
        sequence: 0,
    };
    let start = Instant::now();
    let wall = |_: ()| start.elapsed().as_secs_f64();
    let dt = 0.01;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(dt / o.speed));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut t = 0.0f64; // vehicle time
    let mut boot_offset = 0.0f64;
    let mut k: u64 = 0;
    let mut veh = Vehicle {
        p: Vector3::zeros(),
        v: Vector3::zeros(),
        q: UnitQuaternion::identity(),
        armed: false,
        mode: HOLD,
        last_setpoint: -10.0,
        landed_since: None,
        refusals_left: o.refuse_offboard,
        thrust: 0.0,
    };
    let mut armed_t: Option<f64> = None;
    let ap = o.ardupilot_guid_options.is_some();
    let mut rates = Rates::initial(ap);
    let mut params: std::collections::HashMap<String, f32> = [
        ("MPC_THR_HOVER", HOVER as f32),
        ("MOT_THST_HOVER", HOVER as f32),
        ("MPC_TILTMAX_AIR", 45.0),
        ("ANGLE_MAX", 3000.0),
    ]
    .into_iter()
    .map(|(n, v)| (n.to_string(), v))
    .collect();
    if let Some(g) = o.ardupilot_guid_options {
        params.insert("GUID_OPTIONS".into(), g);
    }
    let mut seq = 0u8;
    let mut rebooted = false;
    let mut jumped = false;
    loop {
        tokio::select! {
            () = stop.cancelled() => break,
            r = conn.recv() => {
                let Ok((h, msg)) = r else { continue };
                if in_blackout(&o, armed_t, t) { continue; }
                let now = wall(());
                let mut out: Vec<MavMessage> = Vec::new();
                match msg {
                    MavMessage::HEARTBEAT(b) => {
                        log.lock().unwrap().bridge_heartbeats.push((
                            h.system_id as u8, h.component_id, b.mavtype as u8, b.autopilot as u8));
                    }
                    MavMessage::SET_ATTITUDE_TARGET(s) => {
                        log.lock().unwrap().setpoints.push((now, veh.mode, s.clone()));
                        if s.target_system == 1 {
                            veh.last_setpoint = t;
                            if veh.mode == OFFBOARD && veh.armed {
                                if let Some(q) = adp_bridge::link::frames::from_mavlink_q(s.q) {
                                    veh.q = q;
                                }
                                veh.thrust = s.thrust as f64;
                            }
                        }
                    }
                    MavMessage::COMMAND_LONG(c) => {
                        log.lock().unwrap().commands.push((now, c.clone()));
                        if c.target_system != 1 { continue; }
                        match c.command {
                            mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                                match o.interval_answer {
                                    Some(r) => out.push(ack(c.command, r)),
                                    None => {
                                        let hz = if c.param2 > 0.0 { 1e6 / c.param2 as f64 } else { 0.0 };
                                        match c.param1 as u32 {
                                            32 => rates.position = hz,
                                            31 => rates.quaternion = hz,
                                            30 => rates.euler = hz,
                                            245 => rates.ext_state = hz,
                                            1 => rates.sys_status = hz,
                                            193 if ap => rates.ekf = hz,
                                            _ => {}
                                        }
                                        out.push(ack(c.command, mav::MavResult::MAV_RESULT_ACCEPTED));
                                    }
                                }
                            }
                            mav::MavCmd::MAV_CMD_DO_SET_MODE => {
                                let m = if ap {
                                    match c.param2 as u32 {
                                        20 => OFFBOARD,
                                        9 => LAND,
                                        _ => HOLD,
                                    }
                                } else {
                                    ((c.param2 as u32) << 16) | ((c.param3 as u32) << 24)
                                };
                                let fresh = t - veh.last_setpoint < 1.0;
                                if m == OFFBOARD && (veh.refusals_left > 0 || !fresh) {
                                    veh.refusals_left = veh.refusals_left.saturating_sub(1);
                                    out.push(ack(c.command, mav::MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
                                } else {
                                    veh.mode = m;
                                    out.push(ack(c.command, mav::MavResult::MAV_RESULT_ACCEPTED));
                                    out.push(hb(ap, veh.mode, veh.armed, on_ground(&veh)));
                                }
                            }
                            mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
                                if c.param1 == 1.0 && o.refuse_arm.is_some() =>
                            {
                                out.push(ack(c.command, mav::MavResult::MAV_RESULT_FAILED));
                                let text = o.refuse_arm.unwrap_or_default();
                                out.push(statustext(mav::MavSeverity::MAV_SEVERITY_CRITICAL, text));
                            }
                            mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                                let arm = c.param1 == 1.0;
                                veh.armed = arm;
                                if arm {
                                    armed_t = Some(t);
                                    log.lock().unwrap().armed_at = Some(now);
                                }
                                out.push(ack(c.command, mav::MavResult::MAV_RESULT_ACCEPTED));
                                out.push(hb(ap, veh.mode, veh.armed, on_ground(&veh)));
                            }
                            mav::MavCmd::MAV_CMD_NAV_LAND => {
                                veh.mode = LAND;
                                out.push(ack(c.command, mav::MavResult::MAV_RESULT_ACCEPTED));
                                out.push(hb(ap, veh.mode, veh.armed, on_ground(&veh)));
                            }
                            _ => out.push(ack(c.command, mav::MavResult::MAV_RESULT_UNSUPPORTED)),
                        }
                    }
                    MavMessage::PARAM_REQUEST_READ(p) if p.target_system == 1 => {
                        let name = p.param_id.to_str().unwrap_or_default().to_string();
                        out.push(MavMessage::PARAM_VALUE(mav::PARAM_VALUE_DATA {
                            param_value: params.get(&name).copied().unwrap_or(HOVER as f32),
                            param_count: 1,
                            param_index: 0,
                            param_id: p.param_id,
                            param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
                        }));
                    }
                    MavMessage::PARAM_SET(p) if p.target_system == 1 => {
                        let name = p.param_id.to_str().unwrap_or_default().to_string();
                        log.lock().unwrap().param_sets.push((name.clone(), p.param_value));
                        params.insert(name, p.param_value);
                        out.push(MavMessage::PARAM_VALUE(mav::PARAM_VALUE_DATA {
                            param_value: p.param_value,
                            param_count: 1,
                            param_index: 0,
                            param_id: p.param_id,
                            param_type: p.param_type,
                        }));
                    }
                    #[allow(deprecated)]
                    MavMessage::REQUEST_DATA_STREAM(r) if r.target_system == 1 => {
                        let id = r.req_stream_id as u8;
                        log.lock().unwrap().data_streams.push((id, r.req_message_rate));
                        if ap {
                            let hz = (r.req_message_rate as f64).min(o.data_stream_max_hz);
                            let hz = if r.start_stop == 0 { 0.0 } else { hz };
                            match id {
                                2 => rates.sys_status = hz,
                                6 => rates.position = hz,
                                10 => rates.euler = hz,
                                12 => rates.ekf = hz,
                                _ => {}
                            }
                        }
                    }
                    _ => {}
                }
                let boot_gap = o
                    .heartbeat_gap_since_boot
                    .is_some_and(|(s0, len)| t >= s0 && t < s0 + len);
                for m in out {
                    if boot_gap && matches!(m, MavMessage::HEARTBEAT(_)) {
                        continue;
                    }
                    conn.send(&h1, &m).await.ok();
                }
            }
            _ = tick.tick() => {
                t += dt;
                k += 1;
                step(&mut veh, t, dt);
                let since_arm = armed_t.map(|a| t - a);
                let after = |x: Option<f64>| matches!((x, since_arm), (Some(x), Some(s)) if s >= x);
                if after(o.pilot_takeover_after) && veh.mode == OFFBOARD {
                    veh.mode = POSCTL;
                    if let Some(text) = o.takeover_text {
                        let m = statustext(mav::MavSeverity::MAV_SEVERITY_WARNING, text);
                        conn.send(&h1, &m).await.ok();
                    }
                }
                if after(o.pilot_disarms_after) && veh.armed && veh.mode == POSCTL {
                    veh.armed = false;
                }
                if let Some((at, d)) = o.position_jump_after
                    && after(Some(at))
                    && !jumped
                {
                    jumped = true;
                    veh.p += Vector3::new(d[0], d[1], d[2]);
                }
                if after(o.reboot_after) && !rebooted {
                    rebooted = true;
                    boot_offset = t;
                }
                let boot_ms = ((t - boot_offset) * 1000.0).round() as u32;
                if in_blackout(&o, armed_t, t) { continue; }
                let hb_gap = match (o.heartbeat_gap, since_arm) {
                    (Some((s0, len)), Some(s)) => s >= s0 && s < s0 + len,
                    _ => false,
                } || o
                    .heartbeat_gap_since_boot
                    .is_some_and(|(s0, len)| t >= s0 && t < s0 + len);
                let second = o.second_autopilot && armed_t.is_some();
                if k % 100 == 1 && !hb_gap {
                    conn.send(&h1, &hb(ap, veh.mode, veh.armed, on_ground(&veh))).await.ok();
                    if second {
                        conn.send(&h2, &hb(ap, OFFBOARD, true, false)).await.ok();
                    }
                }
                if o.die_at.is_some_and(|d| t >= d) || after(o.die_after_arm) {
                    let mut l = log.lock().unwrap();
                    l.died_at = Some(wall(()));
                    l.died = Some(Instant::now());
                    break; // drops the connection: the link closes
                }
                let ready = t >= o.ready_after;
                if due(k, rates.sys_status) && !o.no_sys_status {
                    let base = mav::MavSysStatusSensor::from_bits_retain(0x2f);
                    let prearm = if o.no_prearm_bit {
                        mav::MavSysStatusSensor::empty()
                    } else {
                        mav::MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK
                    };
                    let health = if ready { base | prearm } else { base };
                    conn.send(&h1, &MavMessage::SYS_STATUS(mav::SYS_STATUS_DATA {
                        onboard_control_sensors_present: base | prearm,
                        onboard_control_sensors_enabled: base | prearm,
                        onboard_control_sensors_health: health,
                        ..Default::default()
                    })).await.ok();
                }
                if ap && due(k, rates.ekf) {
                    seq = seq.wrapping_add(1);
                    let flags = if ready { 0x033f } else { 0x00a7 };
                    conn.send_raw(&ekf_status_frame(flags, seq)).await.ok();
                }
                if due(k, rates.ext_state) {
                    let landed = if veh.p.z >= -0.01 && veh.v.z.abs() < 0.1 {
                        mav::MavLandedState::MAV_LANDED_STATE_ON_GROUND
                    } else {
                        mav::MavLandedState::MAV_LANDED_STATE_IN_AIR
                    };
                    conn.send(&h1, &MavMessage::EXTENDED_SYS_STATE(mav::EXTENDED_SYS_STATE_DATA {
                        vtol_state: mav::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                        landed_state: landed,
                    })).await.ok();
                }
                if !k.is_multiple_of(o.position_every.max(1)) { continue; }
                let q = veh.q;
                if due(k, rates.quaternion) {
                    conn.send(&h1, &MavMessage::ATTITUDE_QUATERNION(mav::ATTITUDE_QUATERNION_DATA {
                        time_boot_ms: boot_ms,
                        q1: q.w as f32, q2: q.i as f32, q3: q.j as f32, q4: q.k as f32,
                        rollspeed: 0.0, pitchspeed: 0.0, yawspeed: 0.0,
                        repr_offset_q: [0.0; 4],
                    })).await.ok();
                }
                if due(k, rates.euler) {
                    let (roll, pitch, yaw) = q.euler_angles();
                    conn.send(&h1, &MavMessage::ATTITUDE(mav::ATTITUDE_DATA {
                        time_boot_ms: boot_ms,
                        roll: roll as f32, pitch: pitch as f32, yaw: yaw as f32,
                        ..Default::default()
                    })).await.ok();
                }
                let stopped = after(o.stop_position_after)
                    || !due(k, rates.position)
                    || (ap && !ready);
                if !stopped {
                    let nan = after(o.nan_after);
                    let f = |x: f64| if nan { f32::NAN } else { x as f32 };
                    conn.send(&h1, &MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
                        time_boot_ms: boot_ms,
                        x: f(veh.p.x), y: f(veh.p.y), z: f(veh.p.z),
                        vx: f(veh.v.x), vy: f(veh.v.y), vz: f(veh.v.z),
                    })).await.ok();
                    log.lock().unwrap().last_position_sent = wall(());
                }
                if second {
                    conn.send(&h2, &MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
                        time_boot_ms: 5, x: 1000.0, y: -1000.0, z: 50.0,
                        vx: 9.0, vy: 9.0, vz: 9.0,
                    })).await.ok();
                }
            }
        }
    }
    let mut l = log.lock().unwrap();
    l.armed = veh.armed;
    l.mode = veh.mode;
    l.p_ned = [veh.p.x, veh.p.y, veh.p.z];
}

fn on_ground(v: &Vehicle) -> bool {
    v.p.z >= -0.01 && v.v.z.abs() < 0.1
}

fn in_blackout(o: &FakeOpts, armed_t: Option<f64>, t: f64) -> bool {
    match (o.blackout, armed_t) {
        (Some((s0, len)), Some(a)) => t - a >= s0 && t - a < s0 + len,
        _ => false,
    }
}

/// Point-mass physics, NED; ideal attitude in OFFBOARD; kinematic hold / land otherwise.
fn step(v: &mut Vehicle, t: f64, dt: f64) {
    // Offboard loss → POSCTL (PX4 COM_OF_LOSS_T = 1 s).
    if v.mode == OFFBOARD && v.armed && t - v.last_setpoint > 1.0 {
        v.mode = POSCTL;
    }
    if !v.armed {
        v.v = Vector3::zeros();
        return;
    }
    match v.mode {
        OFFBOARD => {
            let max = MASS * G / HOVER;
            let f_body = Vector3::new(0.0, 0.0, -v.thrust * max);
            let a = v.q * f_body / MASS + Vector3::new(0.0, 0.0, G);
            v.v += a * dt;
            v.p += v.v * dt;
        }
        LAND => {
            v.v = Vector3::new(0.0, 0.0, 1.0);
            v.p += v.v * dt;
        }
        _ => {
            v.v = Vector3::zeros(); // hold / posctl
        }
    }
    if v.p.z > 0.0 {
        v.p.z = 0.0;
        v.v = Vector3::zeros();
    }
    if v.p.z >= -0.01 && v.mode == LAND {
        let since = *v.landed_since.get_or_insert(t);
        if t - since > 2.0 {
            v.armed = false;
        }
    } else {
        v.landed_since = None;
    }
}

/// A bound loopback socket for the bridge and its port.
pub fn bridge_socket() -> (UdpSocket, u16) {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind bridge socket");
    let port = s.local_addr().unwrap().port();
    (s, port)
}

/// A quick hover mission for the fake vehicle.
pub fn quick_config(speed: f64) -> RawConfig {
    let mut c = RawConfig {
        time_scale: speed,
        ..Default::default()
    };
    c.mission.trajectory = "hover".into();
    c.mission.altitude = 3.0;
    c.mission.climb_s = 3.0;
    c.mission.duration_s = Some(2.0);
    c.mission.hold_s = 0.5;
    c.mission.land_timeout_s = 20.0;
    c
}

/// What a foreign autopilot (another sysid, its own socket) received from the bridge.
#[derive(Clone, Debug, Default)]
pub struct ForeignLog {
    /// HEARTBEATs it sent.
    pub heartbeats_sent: u64,
    /// Datagrams it received from the bridge (anything: it must get nothing).
    pub received: u64,
}

/// A foreign autopilot on its own socket: `sysid`, PX4, **armed** in OFFBOARD, HEARTBEAT at
/// 10 Hz (vehicle time) and garbage positions, until `stop`.
async fn run_foreign(
    bridge_port: u16,
    sysid: u8,
    speed: f64,
    log: Arc<Mutex<ForeignLog>>,
    stop: CancellationToken,
) {
    let conn = mavlink::connect_async::<MavMessage>(&format!("udpout:127.0.0.1:{bridge_port}"))
        .await
        .expect("foreign socket");
    let h = MavHeader {
        system_id: sysid.into(),
        component_id: 1,
        sequence: 0,
    };
    let mut tick = tokio::time::interval(Duration::from_secs_f64(0.1 / speed));
    let mut k = 0u32;
    loop {
        tokio::select! {
            () = stop.cancelled() => break,
            r = conn.recv() => if r.is_ok() { log.lock().unwrap().received += 1 },
            _ = tick.tick() => {
                k += 1;
                conn.send(&h, &hb(false, OFFBOARD, true, false)).await.ok();
                conn.send(&h, &MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
                    time_boot_ms: k * 100, x: 500.0, y: 500.0, z: -80.0,
                    vx: 5.0, vy: 5.0, vz: 5.0,
                })).await.ok();
                log.lock().unwrap().heartbeats_sent += 1;
            }
        }
    }
}

/// Fly `cfg` against the fake vehicle; `shutdown_after` (vehicle s after arming) cancels the
/// shutdown future like Ctrl-C. Whole run under a 60 s timeout.
pub async fn fly_fake(
    cfg: RawConfig,
    opts: FakeOpts,
    shutdown_after: Option<f64>,
) -> (anyhow::Result<Summary>, FakeLog) {
    let (r, log, _) = fly_fake_full(cfg, opts, shutdown_after, None, None).await;
    (r, log)
}

/// [`fly_fake`] with a foreign autopilot (`foreign` = its sysid; see [`run_foreign`]) sending
/// from before the bridge starts, and a control task that panics `control_panic_after` vehicle
/// s after the controller engaged.
pub async fn fly_fake_full(
    mut cfg: RawConfig,
    opts: FakeOpts,
    shutdown_after: Option<f64>,
    foreign: Option<u8>,
    control_panic_after: Option<f64>,
) -> (anyhow::Result<Summary>, FakeLog, ForeignLog) {
    let (sock, port) = bridge_socket();
    cfg.time_scale = opts.speed;
    let speed = opts.speed;
    let conn = adp_bridge::transport::connect_udp_socket(sock)
        .await
        .unwrap();
    let foreign_log = Arc::new(Mutex::new(ForeignLog::default()));
    let foreign_stop = CancellationToken::new();
    let foreign_task = foreign.map(|id| {
        tokio::spawn(run_foreign(
            port,
            id,
            speed,
            foreign_log.clone(),
            foreign_stop.clone(),
        ))
    });
    if foreign.is_some() {
        // It was there first: a few of its heartbeats before the vehicle and the bridge.
        tokio::time::sleep(Duration::from_secs_f64(0.35 / speed)).await;
    }
    let fake = Fake::start(port, opts).await;
    let flog = fake.log.clone();
    let shutdown = async move {
        match shutdown_after {
            Some(s) => loop {
                let armed = flog.lock().unwrap().armed_at;
                if armed.is_some() {
                    tokio::time::sleep(Duration::from_secs_f64(s / speed)).await;
                    break;
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            },
            None => std::future::pending::<()>().await,
        }
    };
    let finish = |fake: Fake| async {
        let log = fake.stop().await;
        foreign_stop.cancel();
        if let Some(t) = foreign_task {
            t.await.ok();
        }
        let f = foreign_log.lock().unwrap().clone();
        (log, f)
    };
    let cfg = match Config::try_from(cfg) {
        Ok(c) => c,
        Err(e) => {
            let (log, f) = finish(fake).await;
            return (Err(e), log, f);
        }
    };
    let run = async {
        match control_panic_after {
            None => app::run_on(cfg, conn, shutdown).await,
            Some(after) => {
                let control = move |shared: Arc<app::state::Shared>, law, log| async move {
                    // The real control loop, until `after` vehicle s into the flight: then a panic.
                    let mut mode = shared.mode.subscribe();
                    let fly = app::control_loop::run(shared.clone(), law, log);
                    tokio::pin!(fly);
                    let flying = async {
                        while !mode.borrow_and_update().is_flying() {
                            if mode.changed().await.is_err() {
                                std::future::pending::<()>().await;
                            }
                        }
                        tokio::time::sleep(Duration::from_secs_f64(after / speed)).await;
                    };
                    tokio::select! {
                        m = &mut fly => m,
                        () = flying => panic!("injected fault in the control task"),
                    }
                };
                app::run::run_on_with(cfg, conn, shutdown, control).await
            }
        }
    };
    let r = tokio::time::timeout(Duration::from_secs(60), run)
        .await
        .expect("bridge run timed out");
    let (log, f) = finish(fake).await;
    (r, log, f)
}

/// The bridge and the fake vehicle on one thread with tokio's clock paused: time advances
/// only when both wait, so a flight takes as long as its computation, and no load on the
/// machine can make a position look stale.
pub fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap()
}

/// The bridge's `tcpout` link to a fake TCP server on `port`, retried while the fake's
/// listener comes up.
pub async fn connect_tcp(port: u16) -> adp_bridge::transport::Conn {
    for _ in 0..200 {
        if let Ok(c) = adp_bridge::transport::connect(&format!("tcpout:127.0.0.1:{port}")).await {
            return c;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    panic!("no fake vehicle on tcp {port}");
}

/// [`fly_fake`] over TCP (the fake is the server, as ArduPilot SITL): the bridge connects to
/// `tcpout:127.0.0.1:PORT`. Returns the port too. Whole run under a 60 s timeout.
pub async fn fly_fake_tcp(
    mut cfg: RawConfig,
    opts: FakeOpts,
) -> (anyhow::Result<Summary>, FakeLog, u16) {
    cfg.time_scale = opts.speed;
    let fake = Fake::start_tcp(0, opts).await;
    let port = fake.port.expect("tcp");
    cfg.connect = format!("tcpout:127.0.0.1:{port}");
    let conn = connect_tcp(port).await;
    let cfg = match Config::try_from(cfg) {
        Ok(c) => c,
        Err(e) => return (Err(e), fake.stop().await, port),
    };
    let r = tokio::time::timeout(
        Duration::from_secs(60),
        app::run_on(cfg, conn, std::future::pending::<()>()),
    )
    .await
    .expect("bridge run timed out");
    (r, fake.stop().await, port)
}

/// Tilt (rad) of a MAVLink `[w, x, y, z]` attitude.
pub fn tilt_of(q: [f32; 4]) -> f64 {
    let q = adp_bridge::link::frames::from_mavlink_q(q).unwrap();
    let z = q * Vector3::z();
    z.z.clamp(-1.0, 1.0).acos()
}

/// A fresh temp directory for one test.
pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("adp-bridge-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

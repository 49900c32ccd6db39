//! The emulated PX4 flight stack as a sans-IO state machine: feed it MAVLink messages with
//! [`Vehicle::handle_message`] (or raw datagrams with [`Vehicle::handle_datagram`]), advance
//! it with [`Vehicle::tick`], and send what they return. Time is the sim's boot clock, s.
//!
//! What it follows (see `shared/protocol.md`): HEARTBEAT §1.5; custom_mode §1.3; arming §1.4;
//! OFFBOARD entry/loss §1.1, §1.2, §8; setpoints §2; telemetry §3; what MAVSDK needs §4.
//! Wire frames are NED/FRD; the physics is ENU/FLU ([`crate::frames`]).

// PING, SET_MODE, REQUEST_AUTOPILOT_CAPABILITIES and GET_HOME_POSITION are deprecated in
// common.xml but PX4 and MAVSDK still use them.
#![allow(deprecated)]

use crate::codec::{Frame, parse_datagram};
use crate::config::{InitialMode, SimConfig};
use crate::frames::{
    enu_to_ned, flu_to_frd, frd_to_flu, q_enu_flu_from_q_ned_frd, q_ned_frd_from_q_enu_flu,
    quat_from_wxyz, quat_to_wxyz, yaw_enu_from_ned, yaw_enu_of, yaw_ned_from_enu,
};
use crate::poscontrol::{PositionController, TrajectorySetpoint};
use crate::quadrotor::{AttitudeCommand, Quadrotor};
use mavlink::dialects::common::*;
use mavlink::{MavHeader, Message};
use nalgebra::Vector3;

/// PX4's force code for COMPONENT_ARM_DISARM param2.
pub const FORCE_MAGIC: f32 = 21196.0;

/// Streamed messages: (id, name, PX4 onboard default Hz).
pub const STREAMS: [(u32, &str, f64); 9] = [
    (0, "HEARTBEAT", 1.0),
    (1, "SYS_STATUS", 5.0),
    (30, "ATTITUDE", 100.0),
    (31, "ATTITUDE_QUATERNION", 50.0),
    (32, "LOCAL_POSITION_NED", 30.0),
    (33, "GLOBAL_POSITION_INT", 50.0),
    (141, "ALTITUDE", 10.0),
    (242, "HOME_POSITION", 0.5),
    (245, "EXTENDED_SYS_STATE", 5.0),
];

/// The stream id for a message name.
pub fn stream_id(name: &str) -> Option<u32> {
    STREAMS.iter().find(|s| s.1 == name).map(|s| s.0)
}

/// PX4 navigation modes the emulation implements.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Position mode (holds position: there are no sticks).
    Posctl,
    /// Altitude mode (emulated as position hold).
    Altctl,
    /// Hold.
    AutoLoiter,
    /// Takeoff to MIS_TAKEOFF_ALT, then Hold.
    AutoTakeoff,
    /// Land, then auto-disarm.
    AutoLand,
    /// Return: fly to home at the current altitude, then land.
    AutoRtl,
    /// Offboard.
    Offboard,
}

impl Mode {
    /// PX4 (main, sub).
    pub fn main_sub(self) -> (u8, u8) {
        match self {
            Mode::Altctl => (2, 0),
            Mode::Posctl => (3, 0),
            Mode::AutoTakeoff => (4, 2),
            Mode::AutoLoiter => (4, 3),
            Mode::AutoRtl => (4, 5),
            Mode::AutoLand => (4, 6),
            Mode::Offboard => (6, 0),
        }
    }

    /// HEARTBEAT.custom_mode: main << 16 | sub << 24.
    pub fn custom_mode(self) -> u32 {
        let (m, s) = self.main_sub();
        (u32::from(m) << 16) | (u32::from(s) << 24)
    }

    /// The mode for PX4 (main, sub), if emulated.
    pub fn from_main_sub(main: u8, sub: u8) -> Option<Mode> {
        match (main, sub) {
            (2, _) => Some(Mode::Altctl),
            (3, _) => Some(Mode::Posctl),
            (4, 2) => Some(Mode::AutoTakeoff),
            (4, 3) => Some(Mode::AutoLoiter),
            (4, 5) => Some(Mode::AutoRtl),
            (4, 6) => Some(Mode::AutoLand),
            (6, _) => Some(Mode::Offboard),
            _ => None,
        }
    }

    /// Short name for logs (PX4's nav_state names).
    pub fn name(self) -> &'static str {
        match self {
            Mode::Posctl => "POSCTL",
            Mode::Altctl => "ALTCTL",
            Mode::AutoLoiter => "AUTO_LOITER",
            Mode::AutoTakeoff => "AUTO_TAKEOFF",
            Mode::AutoLand => "AUTO_LAND",
            Mode::AutoRtl => "AUTO_RTL",
            Mode::Offboard => "OFFBOARD",
        }
    }

    /// HEARTBEAT.base_mode without the armed bit (observed on PX4 SITL, protocol.md §8).
    fn base_mode(self) -> u8 {
        match self {
            Mode::Posctl | Mode::Altctl => 81,
            Mode::Offboard => 17,
            _ => 29,
        }
    }
}

/// Where an outgoing message goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    /// Back to the sender of the message being handled.
    Reply,
    /// To the configured peer and every client seen.
    All,
}

/// A message to send, with the vehicle's own header (sysid/compid from the config).
#[derive(Clone, Debug)]
pub struct Outgoing {
    /// Destination.
    pub route: Route,
    /// The message.
    pub msg: MavMessage,
    /// For a COMMAND_ACK to a command id this dialect has no enum value for: the id to put in
    /// the ACK's `command` field on the wire (`msg` then carries a placeholder command).
    pub wire_command: Option<u16>,
}

/// Traffic counters.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct VehicleStats {
    /// Valid, decoded messages received (any target).
    pub rx_messages: u64,
    /// Bad CRC, truncated, undecodable or junk.
    pub rx_malformed: u64,
    /// Addressed to another system/component (ignored).
    pub rx_foreign: u64,
    /// Unknown message ids, or known messages the emulation does not act on.
    pub rx_unknown: u64,
    /// Setpoints rejected (bad frame, mask, quaternion).
    pub rx_invalid_setpoints: u64,
    /// Accepted setpoints.
    pub rx_setpoints: u64,
    /// COMMAND_ACKs sent.
    pub commands_acked: u64,
    /// Messages produced.
    pub tx_messages: u64,
    /// Offboard-loss failsafes triggered.
    pub failsafes: u64,
}

/// One row of the truth log.
#[derive(Clone, Copy, Debug)]
pub struct TruthRow {
    /// Sim boot clock, ms.
    pub time_boot_ms: u32,
    /// Position, m, ENU.
    pub p: Vector3<f64>,
    /// Velocity, m/s, ENU.
    pub v: Vector3<f64>,
    /// Lumped disturbance δ_v, m/s², ENU.
    pub delta_v: Vector3<f64>,
    /// Attitude (roll, pitch, yaw) NED/FRD, rad.
    pub rpy_ned: (f64, f64, f64),
    /// Collective thrust, N.
    pub thrust_n: f64,
    /// Mode.
    pub mode: Mode,
    /// Armed.
    pub armed: bool,
    /// Landed.
    pub landed: bool,
}

impl TruthRow {
    /// The CSV header.
    pub const HEADER: &'static str = "time_boot_ms,x,y,z,vx,vy,vz,delta_vx,delta_vy,delta_vz,roll,pitch,yaw,thrust_n,mode,armed,landed";

    /// One CSV line (no newline).
    pub fn csv(&self) -> String {
        format!(
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{},{},{}",
            self.time_boot_ms,
            self.p.x,
            self.p.y,
            self.p.z,
            self.v.x,
            self.v.y,
            self.v.z,
            self.delta_v.x,
            self.delta_v.y,
            self.delta_v.z,
            self.rpy_ned.0,
            self.rpy_ned.1,
            self.rpy_ned.2,
            self.thrust_n,
            self.mode.name(),
            u8::from(self.armed),
            u8::from(self.landed),
        )
    }
}

#[derive(Clone, Copy, Debug)]
enum OffboardSetpoint {
    Attitude(AttitudeCommand),
    Trajectory(TrajectorySetpoint),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ParamKind {
    Real,
    Int,
}

const PARAMS: [(&str, ParamKind); 10] = [
    ("MIS_TAKEOFF_ALT", ParamKind::Real),
    ("COM_OF_LOSS_T", ParamKind::Real),
    ("COM_OBL_RC_ACT", ParamKind::Int),
    ("MPC_THR_HOVER", ParamKind::Real),
    ("COM_DISARM_LAND", ParamKind::Real),
    ("COM_DISARM_PRFLT", ParamKind::Real),
    ("MPC_TKO_SPEED", ParamKind::Real),
    ("MPC_LAND_SPEED", ParamKind::Real),
    ("MAV_SYS_ID", ParamKind::Int),
    ("MAV_TYPE", ParamKind::Int),
];

#[derive(Clone, Debug)]
struct Stream {
    id: u32,
    interval: Option<f64>,
    next: f64,
}

/// The emulated vehicle.
#[derive(Clone, Debug)]
pub struct Vehicle {
    cfg: SimConfig,
    quad: Quadrotor,
    pc: PositionController,
    armed: bool,
    mode: Mode,
    failsafe: bool,
    // PX4 parameters (live values).
    mis_takeoff_alt: f64,
    com_of_loss_t: f64,
    com_obl_rc_act: i32,
    mpc_thr_hover: f64,
    com_disarm_land: f64,
    com_disarm_prflt: f64,
    mpc_tko_speed: f64,
    mpc_land_speed: f64,
    // Offboard.
    last_setpoint: Option<f64>,
    offboard_sp: Option<OffboardSetpoint>,
    // Position modes.
    hold: TrajectorySetpoint,
    takeoff_z: f64,
    ramp_z: f64,
    // Arming / landing.
    armed_at: f64,
    has_flown: bool,
    landed_since: Option<f64>,
    was_landed: bool,
    pending_heartbeat: bool,
    next_pc: f64,
    pc_period: f64,
    streams: Vec<Stream>,
    next_stream: f64,
    stats: VehicleStats,
}

impl Vehicle {
    /// A vehicle from `cfg` (validated).
    pub fn new(cfg: SimConfig) -> Result<Self, String> {
        cfg.validate()?;
        let quad = Quadrotor::new(cfg.vehicle.clone(), &cfg.disturbance, &cfg.initial)?;
        let mut streams: Vec<Stream> = STREAMS
            .iter()
            .map(|&(id, name, hz)| {
                let hz = cfg.telemetry.get(name).copied().unwrap_or(hz);
                Stream {
                    id,
                    interval: (hz > 0.0).then(|| 1.0 / hz),
                    next: 0.0,
                }
            })
            .collect();
        // Stagger the first sends a little (PX4 streams aren't phase-locked either).
        for (k, s) in streams.iter_mut().enumerate() {
            s.next = 0.001 * k as f64;
        }
        let p = quad.state().p;
        let yaw = yaw_enu_of(&quad.state().q);
        let landed = quad.state().landed;
        let px4 = cfg.px4.clone();
        let mode = match cfg.mode {
            InitialMode::AutoLoiter => Mode::AutoLoiter,
            InitialMode::Posctl => Mode::Posctl,
            InitialMode::Offboard => Mode::Offboard,
        };
        let mut v = Vehicle {
            pc: PositionController::new(cfg.position_control.clone()),
            armed: cfg.armed,
            mode,
            failsafe: false,
            mis_takeoff_alt: px4.mis_takeoff_alt,
            com_of_loss_t: px4.com_of_loss_t,
            com_obl_rc_act: px4.com_obl_rc_act,
            mpc_thr_hover: px4.mpc_thr_hover.unwrap_or(cfg.vehicle.hover_thrust),
            com_disarm_land: px4.com_disarm_land,
            com_disarm_prflt: px4.com_disarm_prflt,
            mpc_tko_speed: px4.mpc_tko_speed,
            mpc_land_speed: px4.mpc_land_speed,
            last_setpoint: None,
            offboard_sp: None,
            hold: TrajectorySetpoint::hold(&p, yaw),
            takeoff_z: px4.mis_takeoff_alt,
            ramp_z: p.z,
            armed_at: 0.0,
            has_flown: !landed,
            landed_since: landed.then_some(0.0),
            was_landed: landed,
            pending_heartbeat: false,
            next_pc: 0.0,
            pc_period: 1.0 / cfg.position_control_rate_hz,
            streams,
            next_stream: 0.0,
            stats: VehicleStats::default(),
            quad,
            cfg,
        };
        if v.mode == Mode::Offboard && v.armed {
            // Give the client one loss timeout to start streaming.
            v.last_setpoint = Some(0.0);
        }
        Ok(v)
    }

    /// Sim time, s.
    pub fn time(&self) -> f64 {
        self.quad.state().t
    }

    /// The physics.
    pub fn quad(&self) -> &Quadrotor {
        &self.quad
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// In a failsafe-triggered mode.
    pub fn failsafe(&self) -> bool {
        self.failsafe
    }

    /// Counters.
    pub fn stats(&self) -> &VehicleStats {
        &self.stats
    }

    /// The MAVLink header the vehicle sends with.
    pub fn header(&self) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.cfg.sysid),
            component_id: self.cfg.compid,
            sequence: 0,
        }
    }

    /// The truth-log row for the current state.
    pub fn truth(&self) -> TruthRow {
        let s = self.quad.state();
        let q_ned = q_ned_frd_from_q_enu_flu(&s.q);
        TruthRow {
            time_boot_ms: self.time_boot_ms(),
            p: s.p,
            v: s.v,
            delta_v: self.quad.lumped_disturbance(),
            rpy_ned: q_ned.euler_angles(),
            thrust_n: s.thrust_n,
            mode: self.mode,
            armed: self.armed,
            landed: s.landed,
        }
    }

    fn time_boot_ms(&self) -> u32 {
        (self.time() * 1000.0).round() as u32
    }

    /// Offboard "available": the latest setpoint is younger than COM_OF_LOSS_T.
    pub fn offboard_signal(&self) -> bool {
        self.last_setpoint
            .is_some_and(|t| self.time() - t < self.com_of_loss_t)
    }

    // ------------------------------------------------------------------ time

    /// Advances the sim to `now` (s), running the flight modes and emitting due telemetry.
    pub fn tick(&mut self, now: f64) -> Vec<Outgoing> {
        let mut out = Vec::new();
        let dt = self.quad.config().dt;
        while self.time() + 0.5 * dt <= now {
            if self.time() + 1e-9 >= self.next_pc {
                self.flight_stack(&mut out);
                self.next_pc += self.pc_period;
            }
            self.quad.step();
            if self.time() + 1e-9 >= self.next_stream {
                self.emit_streams(&mut out);
            }
        }
        self.stats.tx_messages += out.len() as u64;
        out
    }

    fn emit_streams(&mut self, out: &mut Vec<Outgoing>) {
        let t = self.time();
        let mut next = f64::MAX;
        for k in 0..self.streams.len() {
            let (id, interval, due) = {
                let s = &self.streams[k];
                (s.id, s.interval, s.next)
            };
            let Some(iv) = interval else { continue };
            if t + 1e-9 >= due {
                if let Some(m) = self.message(id) {
                    out.push(Outgoing {
                        route: Route::All,
                        msg: m,
                        wire_command: None,
                    });
                }
                let mut n = due + iv;
                if n <= t {
                    n = t + iv;
                }
                self.streams[k].next = n;
            }
            next = next.min(self.streams[k].next);
        }
        self.next_stream = next;
    }

    // ------------------------------------------------------------------ flight stack

    fn flight_stack(&mut self, out: &mut Vec<Outgoing>) {
        let now = self.time();
        let landed = self.quad.state().landed;
        // Land detector, takeoff detector and auto-disarm.
        if landed && !self.was_landed {
            self.landed_since = Some(now);
            if self.armed {
                out.push(text(MavSeverity::MAV_SEVERITY_INFO, "Landing detected"));
            }
        }
        if !landed {
            self.landed_since = None;
            if self.armed && !self.has_flown {
                self.has_flown = true;
                out.push(text(MavSeverity::MAV_SEVERITY_INFO, "Takeoff detected"));
            }
        }
        self.was_landed = landed;
        if self.armed && landed {
            let since = self.landed_since.unwrap_or(now).max(self.armed_at);
            let limit = if self.has_flown {
                self.com_disarm_land
            } else {
                self.com_disarm_prflt
            };
            if limit > 0.0 && now - since >= limit {
                let why = if self.has_flown {
                    "Disarmed by landing"
                } else {
                    "Disarmed by auto preflight disarming"
                };
                self.disarm(out, why);
            }
        }
        // Offboard loss.
        if self.armed && self.mode == Mode::Offboard && !self.offboard_signal() {
            self.offboard_loss(out);
        }
        let cmd = self.mode_command();
        self.quad.set_command(cmd);
        if self.pending_heartbeat {
            self.pending_heartbeat = false;
            out.push(Outgoing {
                route: Route::All,
                msg: self.heartbeat(),
                wire_command: None,
            });
        }
    }

    fn offboard_loss(&mut self, out: &mut Vec<Outgoing>) {
        self.stats.failsafes += 1;
        out.push(text(
            MavSeverity::MAV_SEVERITY_WARNING,
            "Failsafe activated: no offboard signal",
        ));
        match self.com_obl_rc_act {
            6 | 7 => {
                self.disarm(out, "Failsafe: disarming");
                return;
            }
            3 => self.set_mode(Mode::AutoRtl, out),
            4 => self.set_mode(Mode::AutoLand, out),
            5 => self.set_mode(Mode::AutoLoiter, out),
            1 | 2 => self.set_mode(Mode::Altctl, out),
            _ => self.set_mode(Mode::Posctl, out),
        }
        self.failsafe = true;
    }

    fn mode_command(&mut self) -> AttitudeCommand {
        let s = *self.quad.state();
        let yaw = yaw_enu_of(&s.q);
        if !self.armed {
            self.pc.reset();
            return AttitudeCommand {
                q: s.q,
                thrust: 0.0,
                body_rates: None,
            };
        }
        let idle = AttitudeCommand {
            q: crate::frames::level_with_yaw(yaw),
            thrust: 0.0,
            body_rates: None,
        };
        let sp = match self.mode {
            Mode::Offboard => match self.offboard_sp {
                Some(OffboardSetpoint::Attitude(c)) => return c,
                Some(OffboardSetpoint::Trajectory(sp)) => sp,
                None => self.hold,
            },
            Mode::Posctl | Mode::Altctl | Mode::AutoLoiter => self.hold,
            Mode::AutoTakeoff => {
                self.ramp_z =
                    (self.ramp_z + self.mpc_tko_speed * self.pc_period).min(self.takeoff_z);
                let mut sp = self.hold;
                sp.pos[2] = Some(self.ramp_z);
                if s.p.z >= self.takeoff_z - 0.5 {
                    self.hold.pos[2] = Some(self.takeoff_z);
                    self.mode = Mode::AutoLoiter;
                    self.pending_heartbeat = true;
                }
                sp
            }
            Mode::AutoLand => {
                if s.landed {
                    self.pc.reset();
                    return idle;
                }
                let mut sp = self.hold;
                sp.pos[2] = None;
                sp.vel[2] = Some(-self.mpc_land_speed);
                sp
            }
            Mode::AutoRtl => {
                let home: Vector3<f64> = Vector3::zeros();
                let d = ((s.p.x - home.x).powi(2) + (s.p.y - home.y).powi(2)).sqrt();
                let mut sp = self.hold;
                sp.pos[0] = Some(home.x);
                sp.pos[1] = Some(home.y);
                if d < 1.0 {
                    sp.pos[2] = None;
                    sp.vel[2] = Some(if s.landed { 0.0 } else { -self.mpc_land_speed });
                    if s.landed {
                        self.pc.reset();
                        return idle;
                    }
                }
                sp
            }
        };
        // On the ground and not asked to climb: stay at idle (PX4's ground-contact logic).
        let wants_up = sp.pos[2].is_some_and(|z| z > s.p.z + 0.15)
            || sp.vel[2].is_some_and(|vz| vz > 0.1)
            || sp.acc[2].is_some_and(|az| az > 0.1);
        if s.landed && !wants_up {
            self.pc.reset();
            return idle;
        }
        self.pc.update(
            &s,
            &sp,
            self.mpc_thr_hover,
            self.quad.config(),
            self.pc_period,
        )
    }

    fn set_mode(&mut self, mode: Mode, out: &mut Vec<Outgoing>) {
        let s = *self.quad.state();
        let yaw = yaw_enu_of(&s.q);
        if mode != self.mode || mode == Mode::AutoTakeoff {
            self.pc_hold_here(&s.p, yaw);
            match mode {
                Mode::AutoTakeoff => {
                    self.ramp_z = s.p.z;
                }
                Mode::AutoRtl => {}
                _ => {}
            }
        }
        self.failsafe = false;
        let changed = mode != self.mode;
        self.mode = mode;
        if changed {
            out.push(Outgoing {
                route: Route::All,
                msg: self.heartbeat(),
                wire_command: None,
            });
        }
    }

    fn pc_hold_here(&mut self, p: &Vector3<f64>, yaw: f64) {
        self.hold = TrajectorySetpoint::hold(p, yaw);
    }

    fn disarm(&mut self, out: &mut Vec<Outgoing>, why: &str) {
        if !self.armed {
            return;
        }
        self.armed = false;
        self.failsafe = false;
        self.pc.reset();
        out.push(text(MavSeverity::MAV_SEVERITY_INFO, why));
        out.push(Outgoing {
            route: Route::All,
            msg: self.heartbeat(),
            wire_command: None,
        });
    }

    // ------------------------------------------------------------------ input

    /// Handles one datagram: every frame in it, after advancing the sim to `now`.
    pub fn handle_datagram(&mut self, now: f64, buf: &[u8]) -> Vec<Outgoing> {
        let mut out = self.tick(now);
        for f in parse_datagram(buf) {
            match f {
                Frame::Message(h, m, _) => out.extend(self.handle_message(now, &h, &m)),
                Frame::Unknown { .. } => self.stats.rx_unknown += 1,
                Frame::Malformed => self.stats.rx_malformed += 1,
                Frame::UnknownCommand {
                    header,
                    command,
                    target_system,
                    target_component,
                } => {
                    self.stats.rx_messages += 1;
                    let ours = (target_system == 0 || target_system == self.cfg.sysid)
                        && (target_component == 0 || target_component == self.cfg.compid);
                    if !ours {
                        self.stats.rx_foreign += 1;
                        continue;
                    }
                    // PX4 answers every command it has no handler for with UNSUPPORTED.
                    let mut a = ack(
                        &header,
                        MavCmd::MAV_CMD_USER_1,
                        MavResult::MAV_RESULT_UNSUPPORTED,
                    );
                    a.wire_command = Some(command);
                    self.stats.commands_acked += 1;
                    self.stats.tx_messages += 1;
                    out.push(a);
                }
            }
        }
        out
    }

    /// Handles one message after advancing the sim to `now`.
    pub fn handle_message(
        &mut self,
        now: f64,
        header: &MavHeader,
        msg: &MavMessage,
    ) -> Vec<Outgoing> {
        let mut out = self.tick(now);
        let before = out.len();
        self.stats.rx_messages += 1;
        let own =
            header.system_id == u32::from(self.cfg.sysid) && header.component_id == self.cfg.compid;
        let ts = msg.target_system_id();
        let tc = msg.target_component_id();
        let foreign = own
            || ts.is_some_and(|t| t != 0 && t != self.cfg.sysid)
            || (ts.is_some_and(|t| t != 0) && tc.is_some_and(|c| c != 0 && c != self.cfg.compid));
        if foreign {
            self.stats.rx_foreign += 1;
            return out;
        }
        match msg {
            MavMessage::HEARTBEAT(_) => {}
            MavMessage::COMMAND_LONG(c) => {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.handle_command(header, c.command, p, &mut out);
            }
            MavMessage::COMMAND_INT(c) => {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.handle_command(header, c.command, p, &mut out);
            }
            MavMessage::SET_ATTITUDE_TARGET(m) => self.handle_attitude_target(m, &mut out),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                self.handle_position_target(m, &mut out)
            }
            MavMessage::SET_MODE(m) => {
                let main = ((m.custom_mode >> 16) & 0xFF) as u8;
                let sub = ((m.custom_mode >> 24) & 0xFF) as u8;
                let _ = self.try_mode(main, sub, &mut out);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..PARAMS.len() {
                    out.push(self.param_value(i));
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let idx = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|i| *i < PARAMS.len())
                } else {
                    param_index(&r.param_id)
                };
                if let Some(i) = idx {
                    out.push(self.param_value(i));
                }
            }
            MavMessage::PARAM_SET(s) => {
                if let Some(i) = param_index(&s.param_id) {
                    let v = match PARAMS[i].1 {
                        ParamKind::Real => f64::from(s.param_value),
                        ParamKind::Int => f64::from(s.param_value.to_bits() as i32),
                    };
                    self.set_param(i, v);
                    let mut pv = self.param_value(i);
                    pv.route = Route::All;
                    out.push(pv);
                }
            }
            MavMessage::PING(p) => {
                if p.target_system == 0 && p.target_component == 0 {
                    out.push(reply(MavMessage::PING(PING_DATA {
                        time_usec: p.time_usec,
                        seq: p.seq,
                        target_system: header.system_id as u8,
                        target_component: header.component_id,
                    })));
                }
            }
            MavMessage::TIMESYNC(t) => {
                if t.tc1 == 0 {
                    out.push(reply(MavMessage::TIMESYNC(TIMESYNC_DATA {
                        tc1: (self.time() * 1e9) as i64,
                        ts1: t.ts1,
                        target_system: header.system_id as u8,
                        target_component: header.component_id,
                    })));
                }
            }
            _ => self.stats.rx_unknown += 1,
        }
        self.stats.tx_messages += (out.len() - before) as u64;
        out
    }

    fn handle_command(&mut self, h: &MavHeader, cmd: MavCmd, p: [f32; 7], out: &mut Vec<Outgoing>) {
        use MavResult::*;
        let result = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.cmd_arm(p[0], p[1], out),
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if (p[0] as u32) & 1 == 0 {
                    MAV_RESULT_UNSUPPORTED
                } else {
                    self.try_mode(p[1] as u8, p[2] as u8, out)
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                let alt = f64::from(p[6]);
                let home = self.cfg.home.alt_m;
                self.takeoff_z = if alt.is_finite() && alt > home + 0.5 {
                    alt - home
                } else {
                    self.mis_takeoff_alt
                };
                if self.armed || self.quad.state().landed {
                    let t = self.takeoff_z;
                    self.set_mode(Mode::AutoTakeoff, out);
                    self.takeoff_z = t;
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_TEMPORARILY_REJECTED
                }
            }
            MavCmd::MAV_CMD_NAV_LAND => {
                self.set_mode(Mode::AutoLand, out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                self.set_mode(Mode::AutoRtl, out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let us = p[1];
                match self.streams.iter_mut().find(|s| s.id == id) {
                    Some(s) => {
                        let default = STREAMS.iter().find(|x| x.0 == id).map_or(1.0, |x| x.2);
                        s.interval = if us < 0.0 {
                            None
                        } else if us == 0.0 {
                            Some(1.0 / default)
                        } else {
                            Some(f64::from(us) * 1e-6)
                        };
                        s.next = self.quad.state().t;
                        self.next_stream = self.next_stream.min(s.next);
                        MAV_RESULT_ACCEPTED
                    }
                    None => MAV_RESULT_DENIED,
                }
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0] as u32;
                match self.message(id) {
                    Some(m) => {
                        out.push(ack(h, cmd, MAV_RESULT_ACCEPTED));
                        self.stats.commands_acked += 1;
                        out.push(reply(m));
                        return;
                    }
                    None => MAV_RESULT_DENIED,
                }
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                out.push(ack(h, cmd, MAV_RESULT_ACCEPTED));
                self.stats.commands_acked += 1;
                if let Some(m) = self.message(148) {
                    out.push(reply(m));
                }
                return;
            }
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                out.push(ack(h, cmd, MAV_RESULT_ACCEPTED));
                self.stats.commands_acked += 1;
                if let Some(m) = self.message(242) {
                    out.push(reply(m));
                }
                return;
            }
            _ => MAV_RESULT_UNSUPPORTED,
        };
        self.stats.commands_acked += 1;
        out.push(ack(h, cmd, result));
    }

    fn cmd_arm(&mut self, p1: f32, p2: f32, out: &mut Vec<Outgoing>) -> MavResult {
        use MavResult::*;
        let force = p2 == FORCE_MAGIC;
        let landed = self.quad.state().landed;
        if p1 == 1.0 {
            if self.armed {
                return MAV_RESULT_ACCEPTED;
            }
            if !force && self.mode == Mode::Offboard && !self.offboard_signal() {
                out.push(text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Arming denied: offboard signal lost",
                ));
                return MAV_RESULT_TEMPORARILY_REJECTED;
            }
            self.armed = true;
            self.armed_at = self.time();
            self.has_flown = !landed;
            self.failsafe = false;
            let s = *self.quad.state();
            if self.mode != Mode::AutoTakeoff {
                self.pc_hold_here(&s.p, yaw_enu_of(&s.q));
            }
            self.pc.reset();
            out.push(text(
                MavSeverity::MAV_SEVERITY_INFO,
                "Armed by external command",
            ));
            out.push(Outgoing {
                route: Route::All,
                msg: self.heartbeat(),
                wire_command: None,
            });
            MAV_RESULT_ACCEPTED
        } else if p1 == 0.0 {
            if !self.armed {
                return MAV_RESULT_ACCEPTED;
            }
            if !force && !landed {
                out.push(text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Disarming denied: not landed",
                ));
                return MAV_RESULT_TEMPORARILY_REJECTED;
            }
            self.disarm(out, "Disarmed by external command");
            MAV_RESULT_ACCEPTED
        } else {
            out.push(text(
                MavSeverity::MAV_SEVERITY_ERROR,
                "Unsupported ARM_DISARM param",
            ));
            MAV_RESULT_UNSUPPORTED
        }
    }

    fn try_mode(&mut self, main: u8, sub: u8, out: &mut Vec<Outgoing>) -> MavResult {
        let Some(mode) = Mode::from_main_sub(main, sub) else {
            out.push(text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Mode not available in this simulator",
            ));
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        };
        if mode == Mode::Offboard && self.armed && !self.offboard_signal() {
            out.push(text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Switching to Offboard is currently not available",
            ));
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        if mode == Mode::AutoTakeoff {
            self.takeoff_z = self.mis_takeoff_alt;
        }
        self.set_mode(mode, out);
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn handle_attitude_target(&mut self, m: &SET_ATTITUDE_TARGET_DATA, out: &mut Vec<Outgoing>) {
        let mask = m.type_mask.bits();
        let att_ignore = mask & 128 != 0;
        let rates_used = mask & 1 == 0 && mask & 2 == 0;
        let thrust = if mask & 32 != 0 {
            Some(-f64::from(m.thrust_body[2]))
        } else if mask & 64 == 0 {
            Some(f64::from(m.thrust))
        } else {
            None
        };
        let q = if att_ignore {
            None
        } else {
            match quat_from_wxyz(m.q) {
                Some(q) => Some(q_enu_flu_from_q_ned_frd(&q)),
                None => {
                    self.stats.rx_invalid_setpoints += 1;
                    out.push(text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Attitude setpoint: invalid quaternion",
                    ));
                    return;
                }
            }
        };
        let rates = (att_ignore && rates_used).then(|| {
            frd_to_flu(&Vector3::new(
                f64::from(m.body_roll_rate),
                f64::from(m.body_pitch_rate),
                f64::from(if mask & 4 == 0 { m.body_yaw_rate } else { 0.0 }),
            ))
        });
        if (q.is_none() && rates.is_none() && thrust.is_none())
            || thrust.is_some_and(|t| !t.is_finite())
            || rates.is_some_and(|r| !r.iter().all(|x| x.is_finite()))
        {
            self.stats.rx_invalid_setpoints += 1;
            return;
        }
        let prev = match self.offboard_sp {
            Some(OffboardSetpoint::Attitude(c)) => Some(c),
            _ => None,
        };
        let cmd = AttitudeCommand {
            q: q.or(prev.map(|c| c.q)).unwrap_or(self.quad.state().q),
            thrust: thrust
                .or(prev.map(|c| c.thrust))
                .unwrap_or(self.mpc_thr_hover)
                .clamp(0.0, 1.0),
            body_rates: rates,
        };
        self.accept_setpoint(OffboardSetpoint::Attitude(cmd));
    }

    fn handle_position_target(
        &mut self,
        m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
        out: &mut Vec<Outgoing>,
    ) {
        let frame = m.coordinate_frame as u32;
        if frame != 1 && frame != 8 {
            self.stats.rx_invalid_setpoints += 1;
            out.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "SET_POSITION_TARGET_LOCAL_NED coordinate frame unsupported",
            ));
            return;
        }
        let mask = m.type_mask.bits();
        let ign = |bit: u16| mask & bit != 0;
        if ign(512) && !(ign(64) && ign(128) && ign(256)) {
            self.stats.rx_invalid_setpoints += 1;
            out.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "SET_POSITION_TARGET_LOCAL_NED force setpoint unsupported",
            ));
            return;
        }
        let pick = |bit: u16, v: f32| (!ign(bit) && v.is_finite()).then_some(f64::from(v));
        let pos_ned = [pick(1, m.x), pick(2, m.y), pick(4, m.z)];
        let vel_ned = [pick(8, m.vx), pick(16, m.vy), pick(32, m.vz)];
        let acc_ned = [pick(64, m.afx), pick(128, m.afy), pick(256, m.afz)];
        let yaw_ned = pick(1024, m.yaw);
        let yaw_rate_ned = pick(2048, m.yaw_rate);
        let none3 = |a: &[Option<f64>; 3]| a.iter().all(Option::is_none);
        if none3(&pos_ned)
            && none3(&vel_ned)
            && none3(&acc_ned)
            && yaw_ned.is_none()
            && yaw_rate_ned.is_none()
        {
            self.stats.rx_invalid_setpoints += 1;
            out.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "SET_POSITION_TARGET_LOCAL_NED invalid",
            ));
            return;
        }
        // NED (north, east, down) → ENU (east, north, up), per axis.
        let to_enu = |a: [Option<f64>; 3]| [a[1], a[0], a[2].map(|d| -d)];
        let mut pos = to_enu(pos_ned);
        let mut vel = to_enu(vel_ned);
        let mut acc = to_enu(acc_ned);
        if frame == 8 {
            // MAV_FRAME_BODY_NED: x forward, y right, z down, relative to the vehicle's heading
            // and (for positions) its current position.
            let s = self.quad.state();
            let yaw = yaw_enu_of(&s.q);
            let (c, sn) = (yaw.cos(), yaw.sin());
            let rot = |a: [Option<f64>; 3], add: Option<&Vector3<f64>>| {
                // body-NED (fwd, right) → ENU: fwd → (c, s), right → (s, −c).
                let (f, r) = (a[1], a[0]); // to_enu swapped them: a[0] = right, a[1] = fwd
                let (x, y) = match (f, r) {
                    (None, None) => (None, None),
                    (f, r) => {
                        let (f, r) = (f.unwrap_or(0.0), r.unwrap_or(0.0));
                        (Some(f * c + r * sn), Some(f * sn - r * c))
                    }
                };
                let z = a[2];
                match add {
                    Some(p) => [x.map(|x| x + p.x), y.map(|y| y + p.y), z.map(|z| z + p.z)],
                    None => [x, y, z],
                }
            };
            let p = s.p;
            pos = rot(pos, Some(&p));
            vel = rot(vel, None);
            acc = rot(acc, None);
        }
        let sp = TrajectorySetpoint {
            pos,
            vel,
            acc,
            yaw: yaw_ned.map(yaw_enu_from_ned),
            yaw_rate: yaw_rate_ned.map(|r| -r),
        };
        self.accept_setpoint(OffboardSetpoint::Trajectory(sp));
    }

    fn accept_setpoint(&mut self, sp: OffboardSetpoint) {
        self.stats.rx_setpoints += 1;
        self.last_setpoint = Some(self.time());
        // PX4 only *uses* setpoints in OFFBOARD; the stream is proof-of-life either way.
        // We store the latest so it takes effect the moment OFFBOARD is entered.
        self.offboard_sp = Some(sp);
    }

    // ------------------------------------------------------------------ params

    fn param_get(&self, i: usize) -> f64 {
        match i {
            0 => self.mis_takeoff_alt,
            1 => self.com_of_loss_t,
            2 => f64::from(self.com_obl_rc_act),
            3 => self.mpc_thr_hover,
            4 => self.com_disarm_land,
            5 => self.com_disarm_prflt,
            6 => self.mpc_tko_speed,
            7 => self.mpc_land_speed,
            8 => f64::from(self.cfg.sysid),
            _ => 2.0,
        }
    }

    fn set_param(&mut self, i: usize, v: f64) {
        if !v.is_finite() {
            return;
        }
        match i {
            0 => self.mis_takeoff_alt = v.clamp(-10.0, 1000.0),
            1 => self.com_of_loss_t = v.clamp(0.0, 60.0),
            2 => self.com_obl_rc_act = (v as i32).clamp(0, 7),
            3 => self.mpc_thr_hover = v.clamp(0.05, 1.0),
            4 => self.com_disarm_land = v.clamp(-1.0, 20.0),
            5 => self.com_disarm_prflt = v.clamp(-1.0, 20.0),
            6 => self.mpc_tko_speed = v.clamp(0.1, 5.0),
            7 => self.mpc_land_speed = v.clamp(0.1, 5.0),
            _ => {} // read-only here
        }
    }

    fn param_value(&self, i: usize) -> Outgoing {
        let (name, kind) = PARAMS[i];
        let v = self.param_get(i);
        let (value, ty) = match kind {
            ParamKind::Real => (v as f32, MavParamType::MAV_PARAM_TYPE_REAL32),
            // PX4 encodes integers bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
            ParamKind::Int => (
                f32::from_bits(v as i32 as u32),
                MavParamType::MAV_PARAM_TYPE_INT32,
            ),
        };
        reply(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: value,
            param_count: PARAMS.len() as u16,
            param_index: i as u16,
            param_id: name.into(),
            param_type: ty,
        }))
    }

    // ------------------------------------------------------------------ output

    /// HEARTBEAT as PX4 sends it.
    pub fn heartbeat(&self) -> MavMessage {
        let mut base = self.mode.base_mode();
        if self.armed {
            base |= 128;
        }
        let status = if !self.armed {
            MavState::MAV_STATE_STANDBY
        } else if self.failsafe {
            MavState::MAV_STATE_CRITICAL
        } else {
            MavState::MAV_STATE_ACTIVE
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode.custom_mode(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::from_bits_retain(base),
            system_status: status,
            mavlink_version: 3,
        })
    }

    /// The message with id `id` built from the current state, if the vehicle produces it.
    pub fn message(&self, id: u32) -> Option<MavMessage> {
        let s = self.quad.state();
        let t_ms = self.time_boot_ms();
        let p_ned = enu_to_ned(&s.p);
        let v_ned = enu_to_ned(&s.v);
        let q_ned = q_ned_frd_from_q_enu_flu(&s.q);
        let w_frd = flu_to_frd(&s.omega);
        let home = &self.cfg.home;
        Some(match id {
            0 => self.heartbeat(),
            1 => {
                let bits = MavSysStatusSensor::from_bits_retain(1 | 2 | 4 | 8 | 32 | 268_435_456);
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: bits,
                    onboard_control_sensors_enabled: bits,
                    onboard_control_sensors_health: bits,
                    load: 200,
                    voltage_battery: 16_200,
                    current_battery: if self.armed { 1000 } else { 50 },
                    battery_remaining: 100,
                    ..Default::default()
                })
            }
            30 => {
                let (roll, pitch, yaw) = q_ned.euler_angles();
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: t_ms,
                    roll: roll as f32,
                    pitch: pitch as f32,
                    yaw: yaw as f32,
                    rollspeed: w_frd.x as f32,
                    pitchspeed: w_frd.y as f32,
                    yawspeed: w_frd.z as f32,
                })
            }
            31 => {
                let [q1, q2, q3, q4] = quat_to_wxyz(&q_ned);
                MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: t_ms,
                    q1,
                    q2,
                    q3,
                    q4,
                    rollspeed: w_frd.x as f32,
                    pitchspeed: w_frd.y as f32,
                    yawspeed: w_frd.z as f32,
                    repr_offset_q: [0.0; 4],
                })
            }
            32 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: p_ned.x as f32,
                y: p_ned.y as f32,
                z: p_ned.z as f32,
                vx: v_ned.x as f32,
                vy: v_ned.y as f32,
                vz: v_ned.z as f32,
            }),
            33 => {
                let (lat, lon) = self.lat_lon();
                let hdg = yaw_ned_from_enu(yaw_enu_of(&s.q))
                    .to_degrees()
                    .rem_euclid(360.0);
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: t_ms,
                    lat,
                    lon,
                    alt: ((home.alt_m + s.p.z) * 1000.0).round() as i32,
                    relative_alt: (s.p.z * 1000.0).round() as i32,
                    vx: (v_ned.x * 100.0).round() as i16,
                    vy: (v_ned.y * 100.0).round() as i16,
                    vz: (v_ned.z * 100.0).round() as i16,
                    hdg: ((hdg * 100.0).round() as u16) % 36_000,
                })
            }
            141 => MavMessage::ALTITUDE(ALTITUDE_DATA {
                time_usec: (self.time() * 1e6) as u64,
                altitude_monotonic: s.p.z as f32,
                altitude_amsl: (home.alt_m + s.p.z) as f32,
                altitude_local: s.p.z as f32,
                altitude_relative: s.p.z as f32,
                altitude_terrain: f32::NAN,
                bottom_clearance: s.p.z as f32,
            }),
            242 => MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                latitude: (home.lat_deg * 1e7).round() as i32,
                longitude: (home.lon_deg * 1e7).round() as i32,
                altitude: (home.alt_m * 1000.0).round() as i32,
                x: 0.0,
                y: 0.0,
                z: 0.0,
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: 0.0,
                approach_y: 0.0,
                approach_z: 0.0,
                time_usec: (self.time() * 1e6) as u64,
            }),
            245 => {
                let landed_state = if s.landed {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                } else if self.mode == Mode::AutoTakeoff {
                    MavLandedState::MAV_LANDED_STATE_TAKEOFF
                } else if self.mode == Mode::AutoLand {
                    MavLandedState::MAV_LANDED_STATE_LANDING
                } else {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                };
                MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state,
                })
            }
            148 => MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: MavProtocolCapability::from_bits_retain(
                    1 | 4 | 8 | 16 | 64 | 128 | 256 | 8192,
                ),
                uid: 0x5349_4D00_0000_0001 + u64::from(self.cfg.sysid),
                flight_sw_version: 0x010F_00FF,
                middleware_sw_version: 0x010F_00FF,
                os_sw_version: 0,
                board_version: 0,
                vendor_id: 0,
                product_id: 0,
                ..Default::default()
            }),
            _ => return None,
        })
    }

    fn lat_lon(&self) -> (i32, i32) {
        const R: f64 = 6_371_000.0;
        let s = self.quad.state();
        let h = &self.cfg.home;
        let lat = h.lat_deg + (s.p.y / R).to_degrees();
        let lon = h.lon_deg + (s.p.x / (R * h.lat_deg.to_radians().cos())).to_degrees();
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    }
}

fn reply(msg: MavMessage) -> Outgoing {
    Outgoing {
        route: Route::Reply,
        msg,
        wire_command: None,
    }
}

fn ack(h: &MavHeader, cmd: MavCmd, result: MavResult) -> Outgoing {
    reply(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: cmd,
        result,
        progress: 0,
        result_param2: 0,
        target_system: h.system_id as u8,
        target_component: h.component_id,
    }))
}

fn text(severity: MavSeverity, s: &str) -> Outgoing {
    Outgoing {
        route: Route::All,
        msg: MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: s.into(),
            id: 0,
            chunk_seq: 0,
        }),
        wire_command: None,
    }
}

fn param_index(id: &mavlink::types::CharArray<16>) -> Option<usize> {
    let bytes: &[u8; 16] = id;
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    let name = std::str::from_utf8(&bytes[..end]).ok()?;
    PARAMS.iter().position(|p| p.0 == name)
}

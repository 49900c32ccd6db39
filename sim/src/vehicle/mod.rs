//! The emulated PX4 flight stack as a sans-IO state machine: feed it MAVLink messages with
//! [`Vehicle::handle_message`] (or raw datagrams with [`Vehicle::handle_datagram`]), advance
//! it with [`Vehicle::tick`], and send what they return. Time is the sim's boot clock, s.
//!
//! What it follows (see `shared/protocol.md`): HEARTBEAT §1.5; custom_mode §1.3; arming §1.4;
//! OFFBOARD entry/loss §1.1, §1.2, §8; setpoints §2; telemetry §3; what MAVSDK needs §4.
//! Wire frames are NED/FRD; the physics is ENU/FLU ([`crate::frames`]).
//!
//! One concern per file:
//! * this file: the state, the clock ([`Vehicle::tick`]) and the input dispatch;
//! * [`modes`]: PX4's navigation modes, arming, the land detector and the failsafes;
//! * `commands`: COMMAND_LONG / COMMAND_INT;
//! * `setpoints`: SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED;
//! * `manual`: MANUAL_CONTROL in Position/Altitude mode and its loss failsafe;
//! * `mission`: the mission protocol (mission, geofence and rally plans) and the fence;
//! * `navigator`: AUTO.MISSION, Return, DO_REPOSITION, DO_ORBIT and the geofence monitor;
//! * `ftp`: MAVLink FTP, answered at once so clients fall back;
//! * `params`: the PARAM protocol and the parameter table;
//! * `telemetry`: HEARTBEAT, the streamed messages and their rates;
//! * `truth`: the truth-log row.

// PING, SET_MODE, REQUEST_AUTOPILOT_CAPABILITIES and GET_HOME_POSITION are deprecated in
// common.xml but PX4 and MAVSDK still use them.
#![allow(deprecated)]

mod commands;
mod ftp;
mod manual;
mod mission;
pub mod modes;
mod navigator;
mod params;
mod setpoints;
mod telemetry;
mod truth;

pub use crate::streams::{STREAMS, stream_id};
pub use modes::Mode;
pub use truth::{TruthLog, TruthRow};

use crate::codec::{Frame, parse_datagram};
use crate::config::{InitialMode, SimConfig};
use crate::error::SimError;
use crate::frames::yaw_enu_of;
use crate::poscontrol::{PositionController, TrajectorySetpoint};
use crate::quadrotor::Quadrotor;
use commands::Command;
use manual::Manual;
use mavlink::dialects::common::*;
use mavlink::{MavHeader, Message};
use mission::Plans;
use navigator::Nav;
use params::Params;
use setpoints::OffboardSetpoint;
use telemetry::Stream;

/// PX4's force code for COMPONENT_ARM_DISARM param2.
pub const FORCE_MAGIC: f32 = 21196.0;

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

impl Outgoing {
    /// `msg` back to the sender of the message being handled.
    pub fn reply(msg: MavMessage) -> Self {
        Outgoing {
            route: Route::Reply,
            msg,
            wire_command: None,
        }
    }

    /// `msg` to the peer and every client seen.
    pub fn all(msg: MavMessage) -> Self {
        Outgoing {
            route: Route::All,
            msg,
            wire_command: None,
        }
    }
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

/// The emulated vehicle.
#[derive(Clone, Debug)]
pub struct Vehicle {
    cfg: SimConfig,
    quad: Quadrotor,
    pc: PositionController,
    armed: bool,
    mode: Mode,
    failsafe: bool,
    /// PX4 parameters (live values).
    params: Params,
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
    /// Stored mission, geofence and rally plans, and the transfer in progress.
    plans: Plans,
    /// Mission progress, RTL, reposition, orbit, geofence state.
    nav: Nav,
    /// MANUAL_CONTROL sticks.
    manual: Manual,
    /// What the reported position adds to the true one: the emulated resets so far (m, ENU).
    est_offset: nalgebra::Vector3<f64>,
    /// ODOMETRY's reset counter.
    reset_counter: u8,
    /// Emulated resets applied (`cfg.estimator_resets`).
    resets_done: usize,
    /// When the vehicle first armed (s), for the scheduled resets.
    first_armed_at: Option<f64>,
}

impl Vehicle {
    /// A vehicle from `cfg` (validated).
    pub fn new(cfg: SimConfig) -> Result<Self, SimError> {
        cfg.validate()?;
        let quad = Quadrotor::new(cfg.vehicle.clone(), &cfg.disturbance, &cfg.initial)?;
        let streams = telemetry::streams(&cfg);
        let p = quad.state().p;
        let yaw = yaw_enu_of(&quad.state().q);
        let landed = quad.state().landed;
        let mode = match cfg.mode {
            InitialMode::AutoLoiter => Mode::AutoLoiter,
            InitialMode::Posctl => Mode::Posctl,
            InitialMode::Offboard => Mode::Offboard,
        };
        let params = Params::new(&cfg);
        let mut v = Vehicle {
            pc: PositionController::new(cfg.position_control.clone()),
            armed: cfg.armed,
            mode,
            failsafe: false,
            last_setpoint: None,
            offboard_sp: None,
            hold: TrajectorySetpoint::hold(&p, yaw),
            takeoff_z: cfg.px4.mis_takeoff_alt,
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
            plans: Plans::default(),
            nav: Nav::at_home(nalgebra::Vector3::new(p.x, p.y, 0.0)),
            manual: Manual::default(),
            est_offset: nalgebra::Vector3::zeros(),
            reset_counter: 0,
            resets_done: 0,
            first_armed_at: cfg.armed.then_some(0.0),
            params,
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
        TruthRow::of(self)
    }

    fn time_boot_ms(&self) -> u32 {
        (self.time() * 1000.0).round() as u32
    }

    /// Offboard "available": the latest setpoint is younger than COM_OF_LOSS_T.
    pub fn offboard_signal(&self) -> bool {
        self.last_setpoint
            .is_some_and(|t| self.time() - t < self.params.get(params::Param::ComOfLossT))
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
            if self.resets_done < self.cfg.estimator_resets.len() {
                self.estimator_reset();
            }
            if self.time() + 1e-9 >= self.next_stream {
                self.emit_streams(&mut out);
            }
        }
        self.stats.tx_messages += out.len() as u64;
        out
    }

    /// The next scheduled estimator reset, when it is due: the reported position jumps.
    fn estimator_reset(&mut self) {
        if self.armed {
            self.first_armed_at.get_or_insert(self.time());
        }
        let (Some(t0), Some(r)) = (
            self.first_armed_at,
            self.cfg.estimator_resets.get(self.resets_done),
        ) else {
            return;
        };
        if self.time() - t0 + 1e-9 >= r.after_arm_s {
            self.est_offset += nalgebra::Vector3::from(r.shift);
            if r.counter {
                self.reset_counter = self.reset_counter.wrapping_add(1);
            }
            self.resets_done += 1;
        }
    }

    /// What the reported position adds to the true one (m, ENU): the emulated resets so far.
    pub fn estimate_offset(&self) -> nalgebra::Vector3<f64> {
        self.est_offset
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
                    if !self.addressed_to_us(target_system, target_component) {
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
                Frame::UnknownMissionItem {
                    header,
                    seq,
                    target_system,
                    target_component,
                    mission_type,
                } => {
                    self.stats.rx_messages += 1;
                    if !self.addressed_to_us(target_system, target_component) {
                        self.stats.rx_foreign += 1;
                        continue;
                    }
                    let before = out.len();
                    self.unknown_mission_item(&header, seq, mission_type, &mut out);
                    self.stats.tx_messages += (out.len() - before) as u64;
                }
            }
        }
        out
    }

    /// A target (system, component) pair that means us (0 = broadcast).
    fn addressed_to_us(&self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.cfg.sysid)
            && (component == 0 || component == self.cfg.compid)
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
                self.handle_command(header, &Command::from_long(c), &mut out)
            }
            MavMessage::COMMAND_INT(c) => {
                self.handle_command(header, &Command::from_int(c), &mut out)
            }
            MavMessage::MANUAL_CONTROL(m) => self.handle_manual_control(m, &mut out),
            MavMessage::FILE_TRANSFER_PROTOCOL(m) => self.handle_ftp(header, m, &mut out),
            m if self.handle_mission_message(header, m, &mut out) => {}
            MavMessage::SET_ATTITUDE_TARGET(m) => self.handle_attitude_target(m, &mut out),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                self.handle_position_target(m, &mut out)
            }
            MavMessage::SET_MODE(m) => {
                let (main, sub) = modes::split_custom_mode(m.custom_mode);
                let _ = self.try_mode(main, sub, &mut out);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => self.param_list(&mut out),
            MavMessage::PARAM_REQUEST_READ(r) => self.param_read(r, &mut out),
            MavMessage::PARAM_SET(s) => self.param_set(s, &mut out),
            MavMessage::PING(p) => {
                if p.target_system == 0 && p.target_component == 0 {
                    out.push(Outgoing::reply(MavMessage::PING(PING_DATA {
                        time_usec: p.time_usec,
                        seq: p.seq,
                        target_system: header.system_id as u8,
                        target_component: header.component_id,
                    })));
                }
            }
            MavMessage::TIMESYNC(t) => {
                if t.tc1 == 0 {
                    out.push(Outgoing::reply(MavMessage::TIMESYNC(TIMESYNC_DATA {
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
}

/// A COMMAND_ACK for `cmd` back to the requester `h`.
fn ack(h: &MavHeader, cmd: MavCmd, result: MavResult) -> Outgoing {
    Outgoing::reply(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: cmd,
        result,
        progress: 0,
        result_param2: 0,
        target_system: h.system_id as u8,
        target_component: h.component_id,
    }))
}

/// A STATUSTEXT to everyone.
fn text(severity: MavSeverity, s: &str) -> Outgoing {
    Outgoing::all(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: s.into(),
        id: 0,
        chunk_seq: 0,
    }))
}

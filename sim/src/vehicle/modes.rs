//! PX4's navigation modes as the emulation implements them, mode changes, arming and
//! disarming, the land/takeoff detector with auto-disarm, the offboard-loss failsafe, and the
//! setpoint each mode hands to the position controller.

use super::params::Param;
use super::setpoints::OffboardSetpoint;
use super::{Outgoing, Vehicle, text};
use crate::frames::yaw_enu_of;
use crate::poscontrol::TrajectorySetpoint;
use crate::quadrotor::AttitudeCommand;
use mavlink::dialects::common::{MavModeFlag, MavResult, MavSeverity};

/// PX4's custom main and sub modes (PX4: src/modules/commander/px4_custom_mode.h).
pub mod px4 {
    /// Altitude mode.
    pub const MAIN_ALTCTL: u8 = 2;
    /// Position mode.
    pub const MAIN_POSCTL: u8 = 3;
    /// Auto modes (the sub mode says which).
    pub const MAIN_AUTO: u8 = 4;
    /// Offboard.
    pub const MAIN_OFFBOARD: u8 = 6;
    /// AUTO sub mode: takeoff.
    pub const AUTO_TAKEOFF: u8 = 2;
    /// AUTO sub mode: loiter (Hold).
    pub const AUTO_LOITER: u8 = 3;
    /// AUTO sub mode: mission.
    pub const AUTO_MISSION: u8 = 4;
    /// AUTO sub mode: return.
    pub const AUTO_RTL: u8 = 5;
    /// AUTO sub mode: land.
    pub const AUTO_LAND: u8 = 6;
    /// POSCTL sub mode: orbit (DO_ORBIT).
    pub const POSCTL_ORBIT: u8 = 1;
}

/// PX4 navigation modes the emulation implements.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Position mode: MANUAL_CONTROL sticks command velocities; without them it holds.
    Posctl,
    /// Altitude mode (emulated as Position mode).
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
    /// Mission: the uploaded mission, item by item.
    AutoMission,
    /// Orbit (DO_ORBIT): circles a point.
    Orbit,
}

/// (main, sub) of a HEARTBEAT / SET_MODE custom_mode (main << 16 | sub << 24).
pub fn split_custom_mode(custom_mode: u32) -> (u8, u8) {
    (
        ((custom_mode >> 16) & 0xFF) as u8,
        ((custom_mode >> 24) & 0xFF) as u8,
    )
}

impl Mode {
    /// PX4 (main, sub).
    pub fn main_sub(self) -> (u8, u8) {
        use px4::*;
        match self {
            Mode::Altctl => (MAIN_ALTCTL, 0),
            Mode::Posctl => (MAIN_POSCTL, 0),
            Mode::AutoTakeoff => (MAIN_AUTO, AUTO_TAKEOFF),
            Mode::AutoLoiter => (MAIN_AUTO, AUTO_LOITER),
            Mode::AutoRtl => (MAIN_AUTO, AUTO_RTL),
            Mode::AutoLand => (MAIN_AUTO, AUTO_LAND),
            Mode::AutoMission => (MAIN_AUTO, AUTO_MISSION),
            Mode::Offboard => (MAIN_OFFBOARD, 0),
            Mode::Orbit => (MAIN_POSCTL, POSCTL_ORBIT),
        }
    }

    /// HEARTBEAT.custom_mode: main << 16 | sub << 24.
    pub fn custom_mode(self) -> u32 {
        let (m, s) = self.main_sub();
        (u32::from(m) << 16) | (u32::from(s) << 24)
    }

    /// The mode for PX4 (main, sub), if emulated.
    pub fn from_main_sub(main: u8, sub: u8) -> Option<Mode> {
        use px4::*;
        match (main, sub) {
            (MAIN_ALTCTL, _) => Some(Mode::Altctl),
            (MAIN_POSCTL, _) => Some(Mode::Posctl),
            (MAIN_AUTO, AUTO_TAKEOFF) => Some(Mode::AutoTakeoff),
            (MAIN_AUTO, AUTO_LOITER) => Some(Mode::AutoLoiter),
            (MAIN_AUTO, AUTO_RTL) => Some(Mode::AutoRtl),
            (MAIN_AUTO, AUTO_LAND) => Some(Mode::AutoLand),
            (MAIN_AUTO, AUTO_MISSION) => Some(Mode::AutoMission),
            (MAIN_OFFBOARD, _) => Some(Mode::Offboard),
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
            Mode::AutoMission => "AUTO_MISSION",
            Mode::Offboard => "OFFBOARD",
            Mode::Orbit => "ORBIT",
        }
    }

    /// HEARTBEAT.base_mode without the armed bit (observed on PX4 SITL, protocol.md §8:
    /// AUTO.* 29, OFFBOARD and ORBIT 17, POSCTL/ALTCTL 81).
    pub(super) fn base_mode(self) -> MavModeFlag {
        let common = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        match self {
            Mode::Posctl | Mode::Altctl => common | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
            Mode::Offboard | Mode::Orbit => common,
            Mode::AutoLoiter
            | Mode::AutoTakeoff
            | Mode::AutoLand
            | Mode::AutoRtl
            | Mode::AutoMission => {
                common
                    | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
            }
        }
    }
}

impl Vehicle {
    /// One pass of the flight stack (at the position-controller rate): land detector,
    /// auto-disarm, failsafes, then the current mode's command to the physics.
    pub(super) fn flight_stack(&mut self, out: &mut Vec<Outgoing>) {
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
                self.params.get(Param::ComDisarmLand)
            } else {
                self.params.get(Param::ComDisarmPrflt)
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
        // Offboard loss, manual-control loss, geofence.
        if self.armed && self.mode == Mode::Offboard && !self.offboard_signal() {
            self.offboard_loss(out);
        }
        self.manual_loss_check(out);
        self.geofence_monitor(out);
        self.mission_transfer_timeouts(out);
        let cmd = self.mode_command(out);
        self.quad.set_command(cmd);
        if self.pending_heartbeat {
            self.pending_heartbeat = false;
            out.push(Outgoing::all(self.heartbeat()));
        }
    }

    fn offboard_loss(&mut self, out: &mut Vec<Outgoing>) {
        self.stats.failsafes += 1;
        out.push(text(
            MavSeverity::MAV_SEVERITY_WARNING,
            "Failsafe activated: no offboard signal",
        ));
        match self.params.get(Param::ComOblRcAct) as i32 {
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
        self.pending_heartbeat = true;
    }

    fn mode_command(&mut self, out: &mut Vec<Outgoing>) -> AttitudeCommand {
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
            Mode::Posctl | Mode::Altctl => self.manual_setpoint(),
            Mode::AutoLoiter => self.loiter_setpoint(),
            Mode::AutoTakeoff => {
                self.ramp_z = (self.ramp_z + self.params.get(Param::MpcTkoSpeed) * self.pc_period)
                    .min(self.takeoff_z);
                let mut sp = self.hold;
                sp.pos[2] = Some(self.ramp_z);
                // PX4 calls the takeoff done NAV_MC_ALT_RAD below the target and climbs the
                // rest in Hold.
                if s.p.z >= self.takeoff_z - self.params.get(Param::NavMcAltRad) {
                    self.hold.pos[2] = Some(self.takeoff_z);
                    self.mode = Mode::AutoLoiter;
                    self.pending_heartbeat = true;
                }
                sp
            }
            Mode::AutoLand => {
                let mut sp = self.hold;
                sp.pos[2] = None;
                sp.vel[2] = Some(-self.descent_speed(s.p.z));
                sp
            }
            Mode::AutoRtl => self.rtl_setpoint(),
            Mode::AutoMission => self.mission_setpoint(out),
            Mode::Orbit => self.orbit_setpoint(),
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
            self.params.get(Param::MpcThrHover),
            self.quad.config(),
            self.pc_period,
        )
    }

    pub(super) fn set_mode(&mut self, mode: Mode, out: &mut Vec<Outgoing>) {
        let s = *self.quad.state();
        let yaw = yaw_enu_of(&s.q);
        if mode != self.mode || mode == Mode::AutoTakeoff {
            self.hold = TrajectorySetpoint::hold(&s.p, yaw);
            if mode == Mode::AutoTakeoff {
                self.ramp_z = s.p.z;
            }
        }
        self.failsafe = false;
        let changed = mode != self.mode;
        self.navigator_mode_change(self.mode, mode);
        self.mode = mode;
        if changed {
            out.push(Outgoing::all(self.heartbeat()));
        }
    }

    pub(super) fn disarm(&mut self, out: &mut Vec<Outgoing>, why: &str) {
        if !self.armed {
            return;
        }
        self.armed = false;
        self.failsafe = false;
        self.pc.reset();
        // PX4 leaves an auto mode for Hold once disarmed (after an auto landing, say).
        if matches!(
            self.mode,
            Mode::AutoLand | Mode::AutoRtl | Mode::AutoMission | Mode::AutoTakeoff
        ) {
            self.navigator_mode_change(self.mode, Mode::AutoLoiter);
            self.mode = Mode::AutoLoiter;
        }
        out.push(text(MavSeverity::MAV_SEVERITY_INFO, why));
        out.push(Outgoing::all(self.heartbeat()));
    }

    /// COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 21196 forces.
    pub(super) fn cmd_arm(&mut self, p1: f32, p2: f32, out: &mut Vec<Outgoing>) -> MavResult {
        use MavResult::*;
        let force = p2 == super::FORCE_MAGIC;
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
            if !force && matches!(self.mode, Mode::Posctl | Mode::Altctl) && !self.manual_fresh() {
                out.push(text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Arming denied: manual control lost",
                ));
                return MAV_RESULT_TEMPORARILY_REJECTED;
            }
            if !force && self.mode == Mode::AutoMission && !self.nav.valid {
                out.push(text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Arming denied: no valid mission",
                ));
                return MAV_RESULT_TEMPORARILY_REJECTED;
            }
            self.armed = true;
            self.armed_at = self.time();
            self.has_flown = !landed;
            if landed {
                // PX4 (COM_HOME_EN): home is where the vehicle arms on the ground.
                self.nav.home = self.quad.state().p;
                self.pending_heartbeat = true;
            }
            self.failsafe = false;
            let s = *self.quad.state();
            if self.mode != Mode::AutoTakeoff {
                self.hold = TrajectorySetpoint::hold(&s.p, yaw_enu_of(&s.q));
            }
            self.pc.reset();
            out.push(text(
                MavSeverity::MAV_SEVERITY_INFO,
                "Armed by external command",
            ));
            out.push(Outgoing::all(self.heartbeat()));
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

    /// A mode change asked for by DO_SET_MODE or SET_MODE.
    pub(super) fn try_mode(&mut self, main: u8, sub: u8, out: &mut Vec<Outgoing>) -> MavResult {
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
        // PX4 always allows a mode change while disarmed (arming is then refused).
        if mode == Mode::AutoMission && self.armed && !self.nav.valid {
            out.push(text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Switching to Mission is currently not available: no valid mission",
            ));
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        if mode == Mode::AutoTakeoff {
            self.takeoff_z = self.params.get(Param::MisTakeoffAlt);
        }
        self.set_mode(mode, out);
        MavResult::MAV_RESULT_ACCEPTED
    }
}

//! COMMAND_LONG / COMMAND_INT: every command gets exactly one COMMAND_ACK back to the
//! requester (PX4 answers commands it has no handler for with UNSUPPORTED).

use super::modes::Mode;
use super::params::Param;
use super::{Outgoing, Vehicle, ack, text};
use crate::geo::east_north_of;
use mavlink::dialects::common::*;
use mavlink::{MavHeader, MessageData};

/// A command from COMMAND_LONG or COMMAND_INT, with params 5/6 kept at full precision.
#[derive(Clone, Copy, Debug)]
pub(super) struct Command {
    pub id: MavCmd,
    /// param1…param4, param7.
    pub p: [f32; 4],
    pub z: f32,
    /// param5/param6: COMMAND_LONG's floats, or COMMAND_INT's integers (latitude/longitude
    /// × 1e7 in a global frame).
    pub x: f64,
    pub y: f64,
    /// COMMAND_INT's frame (None for COMMAND_LONG).
    pub frame: Option<MavFrame>,
}

impl Command {
    pub fn from_long(c: &COMMAND_LONG_DATA) -> Self {
        Command {
            id: c.command,
            p: [c.param1, c.param2, c.param3, c.param4],
            z: c.param7,
            x: f64::from(c.param5),
            y: f64::from(c.param6),
            frame: None,
        }
    }

    pub fn from_int(c: &COMMAND_INT_DATA) -> Self {
        Command {
            id: c.command,
            p: [c.param1, c.param2, c.param3, c.param4],
            z: c.z,
            x: f64::from(c.x),
            y: f64::from(c.y),
            frame: Some(c.frame),
        }
    }

    /// Latitude/longitude (deg) in params 5/6, if given (0/0, NaN and INT32_MAX mean
    /// "unchanged").
    fn lat_lon(&self) -> Option<(f64, f64)> {
        let (lat, lon) = match self.frame {
            Some(_) if self.x == f64::from(i32::MAX) || self.y == f64::from(i32::MAX) => {
                return None;
            }
            Some(_) => (self.x * 1e-7, self.y * 1e-7),
            None => (self.x, self.y),
        };
        (lat.is_finite() && lon.is_finite() && !(lat == 0.0 && lon == 0.0)).then_some((lat, lon))
    }

    /// The altitude in param7 as local height (m, ENU z): AMSL above the origin `origin_alt`
    /// unless a RELATIVE_ALT frame (above the home position at `home_z`).
    fn height(&self, origin_alt: f64, home_z: f64) -> Option<f64> {
        let z = f64::from(self.z);
        let relative = matches!(
            self.frame,
            Some(
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                    | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            )
        );
        z.is_finite()
            .then_some(if relative { z + home_z } else { z - origin_alt })
    }
}

impl Vehicle {
    /// The local ENU target of a positional command (None components: keep the vehicle's).
    fn command_target(&self, c: &Command) -> [Option<f64>; 3] {
        let home = &self.cfg.home;
        let (e, n) = match c.lat_lon() {
            Some((lat, lon)) => {
                let (e, n) = east_north_of(home, lat, lon);
                (Some(e), Some(n))
            }
            None => (None, None),
        };
        [e, n, c.height(home.alt_m, self.nav.home.z)]
    }

    pub(super) fn handle_command(&mut self, h: &MavHeader, c: &Command, out: &mut Vec<Outgoing>) {
        use MavResult::*;
        let cmd = c.id;
        let p = c.p;
        let result = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.cmd_arm(p[0], p[1], out),
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits();
                if (p[0] as u32) & u32::from(custom) == 0 {
                    MAV_RESULT_UNSUPPORTED
                } else {
                    self.try_mode(p[1] as u8, p[2] as u8, out)
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                let alt = f64::from(c.z);
                let home = self.cfg.home.alt_m;
                self.takeoff_z = if alt.is_finite() && alt > home + 0.5 {
                    alt - home
                } else {
                    self.params.get(Param::MisTakeoffAlt)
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
            MavCmd::MAV_CMD_MISSION_START => self.mission_start(p[0], out),
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => {
                if p[0].is_finite() && p[0] >= 0.0 {
                    self.set_mission_current(p[0] as u16, out)
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_DO_REPOSITION => {
                let target = self.command_target(c);
                self.reposition(target, f64::from(p[0]), p[3], out)
            }
            MavCmd::MAV_CMD_DO_ORBIT => {
                let target = self.command_target(c);
                self.orbit(target, p[0], p[1], p[2], out)
            }
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                // param2: speed m/s (−1: default), as in a mission.
                let v = f64::from(p[1]);
                self.change_speed((v.is_finite() && v > 0.0).then_some(v));
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => self.set_message_interval(p[0], p[1]),
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                // PX4 answers MESSAGE_INTERVAL (−1: not streamed) and then the ACK.
                out.push(Outgoing::reply(self.message_interval(p[0])));
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => match self.message(p[0] as u32) {
                Some(m) => {
                    out.push(ack(h, cmd, MAV_RESULT_ACCEPTED));
                    self.stats.commands_acked += 1;
                    out.push(Outgoing::reply(m));
                    return;
                }
                None => MAV_RESULT_DENIED,
            },
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                out.push(ack(h, cmd, MAV_RESULT_ACCEPTED));
                self.stats.commands_acked += 1;
                if let Some(m) = self.message(AUTOPILOT_VERSION_DATA::ID) {
                    out.push(Outgoing::reply(m));
                }
                return;
            }
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                out.push(ack(h, cmd, MAV_RESULT_ACCEPTED));
                self.stats.commands_acked += 1;
                if let Some(m) = self.message(HOME_POSITION_DATA::ID) {
                    out.push(Outgoing::reply(m));
                }
                return;
            }
            _ => MAV_RESULT_UNSUPPORTED,
        };
        self.stats.commands_acked += 1;
        out.push(ack(h, cmd, result));
    }

    /// MAV_CMD_MISSION_START: AUTO.MISSION from item `first` (when given), if the mission
    /// is valid.
    fn mission_start(&mut self, first: f32, out: &mut Vec<Outgoing>) -> MavResult {
        if !self.nav.valid {
            out.push(text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Mission start denied! No valid mission",
            ));
            return MavResult::MAV_RESULT_DENIED;
        }
        if first.is_finite() && first > 0.0 && (first as usize) < self.plans.mission.len() {
            let _ = self.set_mission_current(first as u16, out);
        }
        self.set_mode(Mode::AutoMission, out);
        MavResult::MAV_RESULT_ACCEPTED
    }
}

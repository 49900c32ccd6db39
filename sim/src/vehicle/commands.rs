//! COMMAND_LONG / COMMAND_INT: every command gets exactly one COMMAND_ACK back to the
//! requester (PX4 answers commands it has no handler for with UNSUPPORTED).

use super::modes::Mode;
use super::params::Param;
use super::{Outgoing, Vehicle, ack};
use mavlink::dialects::common::*;
use mavlink::{MavHeader, MessageData};

impl Vehicle {
    pub(super) fn handle_command(
        &mut self,
        h: &MavHeader,
        cmd: MavCmd,
        p: [f32; 7],
        out: &mut Vec<Outgoing>,
    ) {
        use MavResult::*;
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
                let alt = f64::from(p[6]);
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
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => self.set_message_interval(p[0], p[1]),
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
}

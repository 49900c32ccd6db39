//! MANUAL_CONTROL (a joystick over MAVLink, PX4's COM_RC_IN_MODE 1) in Position and Altitude
//! modes: the sticks command velocities like PX4's position mode, centred sticks hold the
//! position; arming in those modes needs a live stick stream; losing it in flight is PX4's
//! manual-control-loss failsafe (Hold for COM_FAIL_ACT_T, then NAV_RCL_ACT).
//!
//! Sticks (MAVLink MANUAL_CONTROL): x pitch (+ forward), y roll (+ right), r yaw (+ right),
//! each −1000…1000; z throttle 0…1000 with 500 the centre (hold altitude). Forward/right map
//! linearly to ±MPC_VEL_MANUAL, throttle to +MPC_Z_VEL_MAX_UP / −MPC_Z_VEL_MAX_DN, yaw to
//! ±MPC_MAN_Y_MAX; PX4's stick expo is not modelled.

use super::modes::Mode;
use super::params::Param;
use super::{Outgoing, Vehicle, text};
use crate::frames::yaw_enu_of;
use crate::poscontrol::TrajectorySetpoint;
use mavlink::dialects::common::{MANUAL_CONTROL_DATA, MavSeverity};

/// Stick deflection below which an axis counts as centred (PX4's MPC_HOLD_DZ).
const DEADZONE: f64 = 0.1;

/// The latest stick positions, normalised: x, y, r in −1…1; z in 0…1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Sticks {
    x: f64,
    y: f64,
    z: f64,
    r: f64,
    at: f64,
}

impl Sticks {
    fn deflected(&self) -> bool {
        self.x.abs() > DEADZONE
            || self.y.abs() > DEADZONE
            || (2.0 * (self.z - 0.5)).abs() > DEADZONE
            || self.r.abs() > DEADZONE
    }
}

/// Manual-control state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Manual {
    sticks: Option<Sticks>,
    /// In the loss failsafe since (s): Hold, then NAV_RCL_ACT.
    lost_at: Option<f64>,
    escalated: bool,
}

impl Vehicle {
    /// MANUAL_CONTROL from a ground station or joystick.
    pub(super) fn handle_manual_control(
        &mut self,
        m: &MANUAL_CONTROL_DATA,
        out: &mut Vec<Outgoing>,
    ) {
        let norm = |v: i16| (f64::from(v) / 1000.0).clamp(-1.0, 1.0);
        let sticks = Sticks {
            x: norm(m.x),
            y: norm(m.y),
            z: (f64::from(m.z) / 1000.0).clamp(0.0, 1.0),
            r: norm(m.r),
            at: self.time(),
        };
        self.manual.sticks = Some(sticks);
        // Sticks moved while the loss failsafe holds: the pilot takes over again.
        if self.manual.lost_at.is_some() && sticks.deflected() && self.armed {
            self.manual = Manual {
                sticks: Some(sticks),
                ..Manual::default()
            };
            if self.mode == Mode::AutoLoiter {
                out.push(text(
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Manual control regained: Position mode",
                ));
                self.set_mode(Mode::Posctl, out);
            }
        }
    }

    /// A stick stream younger than COM_RC_LOSS_T.
    pub(super) fn manual_fresh(&self) -> bool {
        self.manual
            .sticks
            .is_some_and(|s| self.time() - s.at < self.params.get(Param::ComRcLossT))
    }

    /// The manual-control-loss failsafe (from the flight stack).
    pub(super) fn manual_loss_check(&mut self, out: &mut Vec<Outgoing>) {
        let now = self.time();
        let manual_mode = matches!(self.mode, Mode::Posctl | Mode::Altctl);
        if self.armed
            && manual_mode
            && self.manual.sticks.is_some()
            && !self.manual_fresh()
            && self.manual.lost_at.is_none()
        {
            self.stats.failsafes += 1;
            out.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Failsafe activated: manual control lost",
            ));
            self.set_mode(Mode::AutoLoiter, out);
            self.failsafe = true;
            self.pending_heartbeat = true;
            self.manual.lost_at = Some(now);
            self.manual.escalated = false;
        }
        let Some(lost) = self.manual.lost_at else {
            return;
        };
        if !self.armed || self.mode != Mode::AutoLoiter || !self.failsafe {
            // Disarmed, or someone commanded another mode: the failsafe is over.
            self.manual.lost_at = None;
            return;
        }
        if !self.manual.escalated && now - lost >= self.params.get(Param::ComFailActT) {
            self.manual.escalated = true;
            match self.params.get(Param::NavRclAct) as i32 {
                2 => self.set_mode(Mode::AutoRtl, out),
                3 => self.set_mode(Mode::AutoLand, out),
                5 | 6 => self.disarm(out, "Failsafe: disarming"),
                _ => {}
            }
            self.failsafe = self.armed;
            self.pending_heartbeat = true;
        }
    }

    /// Position/Altitude mode's setpoint: velocities from the sticks, or hold.
    pub(super) fn manual_setpoint(&mut self) -> TrajectorySetpoint {
        let s = *self.quad.state();
        let Some(st) = self.manual.sticks.filter(|_| self.manual_fresh()) else {
            return self.hold;
        };
        let vmax = self.params.get(Param::MpcVelManual);
        let yaw = yaw_enu_of(&s.q);
        let mut sp = self.hold;
        let horizontal = st.x.abs() > DEADZONE || st.y.abs() > DEADZONE;
        if horizontal {
            // Forward along the heading, right 90° clockwise of it (ENU).
            let (c, sn) = (yaw.cos(), yaw.sin());
            let vx = vmax * (st.x * c + st.y * sn);
            let vy = vmax * (st.x * sn - st.y * c);
            sp.pos[0] = None;
            sp.pos[1] = None;
            sp.vel[0] = Some(vx);
            sp.vel[1] = Some(vy);
            self.hold.pos[0] = Some(s.p.x);
            self.hold.pos[1] = Some(s.p.y);
        }
        let climb = 2.0 * (st.z - 0.5);
        if climb.abs() > DEADZONE {
            let vz = if climb > 0.0 {
                climb * self.params.get(Param::MpcZVelMaxUp)
            } else {
                climb * self.params.get(Param::MpcZVelMaxDn)
            };
            sp.pos[2] = None;
            sp.vel[2] = Some(vz);
            self.hold.pos[2] = Some(s.p.z);
        }
        if st.r.abs() > DEADZONE {
            sp.yaw = None;
            sp.yaw_rate = Some(-st.r * self.params.get(Param::MpcManYMax).to_radians());
            self.hold.yaw = Some(yaw);
        }
        sp
    }
}

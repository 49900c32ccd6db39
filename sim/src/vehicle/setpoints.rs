//! Offboard setpoints: SET_ATTITUDE_TARGET (82) and SET_POSITION_TARGET_LOCAL_NED (84), per
//! type_mask, converted from NED/FRD to the physics' ENU/FLU. PX4 only *uses* setpoints in
//! OFFBOARD; every valid one is proof of life for the offboard-loss rule either way.

use super::{Outgoing, Vehicle, text};
use crate::frames::{
    frd_to_flu, q_enu_flu_from_q_ned_frd, quat_from_wxyz, yaw_enu_from_ned, yaw_enu_of,
};
use crate::poscontrol::TrajectorySetpoint;
use crate::quadrotor::AttitudeCommand;
use mavlink::dialects::common::*;
use nalgebra::Vector3;

/// The latest offboard setpoint.
#[derive(Clone, Copy, Debug)]
pub(super) enum OffboardSetpoint {
    Attitude(AttitudeCommand),
    Trajectory(TrajectorySetpoint),
}

impl Vehicle {
    pub(super) fn handle_attitude_target(
        &mut self,
        m: &SET_ATTITUDE_TARGET_DATA,
        out: &mut Vec<Outgoing>,
    ) {
        type T = AttitudeTargetTypemask;
        let mask = m.type_mask;
        let att_ignore = mask.contains(T::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE);
        let rates_used = !mask.contains(T::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE)
            && !mask.contains(T::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE);
        let thrust = if mask.contains(T::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET) {
            Some(-f64::from(m.thrust_body[2]))
        } else if !mask.contains(T::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) {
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
        let yaw_rate_used = !mask.contains(T::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE);
        let rates = (att_ignore && rates_used).then(|| {
            frd_to_flu(&Vector3::new(
                f64::from(m.body_roll_rate),
                f64::from(m.body_pitch_rate),
                f64::from(if yaw_rate_used { m.body_yaw_rate } else { 0.0 }),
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
                .unwrap_or(self.params.get(super::params::Param::MpcThrHover))
                .clamp(0.0, 1.0),
            body_rates: rates,
        };
        self.accept_setpoint(OffboardSetpoint::Attitude(cmd));
    }

    /// SET_POSITION_TARGET_LOCAL_NED: the used fields, in the local or the body frame, as a
    /// trajectory setpoint. Refused (and counted) when PX4 would refuse it.
    pub(super) fn handle_position_target(
        &mut self,
        m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
        out: &mut Vec<Outgoing>,
    ) {
        if let Some(why) = unsupported_position_target(m) {
            self.reject_setpoint(why, out);
            return;
        }
        let ned = NedTarget::of(m);
        if ned.is_empty() {
            self.reject_setpoint("SET_POSITION_TARGET_LOCAL_NED invalid", out);
            return;
        }
        let body = m.coordinate_frame == MavFrame::MAV_FRAME_BODY_NED;
        let sp = self.trajectory_setpoint(ned, body);
        self.accept_setpoint(OffboardSetpoint::Trajectory(sp));
    }

    /// Counts a refused setpoint and says why (as PX4 does, a warning).
    fn reject_setpoint(&mut self, why: &'static str, out: &mut Vec<Outgoing>) {
        self.stats.rx_invalid_setpoints += 1;
        out.push(text(MavSeverity::MAV_SEVERITY_WARNING, why));
    }

    /// `ned` in the physics' ENU; `body`: given in MAV_FRAME_BODY_NED (x forward, y right,
    /// z down), relative to the vehicle's heading and (for positions) its current position.
    fn trajectory_setpoint(&self, ned: NedTarget, body: bool) -> TrajectorySetpoint {
        let mut pos = ned_to_enu(ned.pos);
        let mut vel = ned_to_enu(ned.vel);
        let mut acc = ned_to_enu(ned.acc);
        if body {
            let s = self.quad.state();
            let yaw = yaw_enu_of(&s.q);
            pos = body_to_enu(pos, yaw, Some(&s.p));
            vel = body_to_enu(vel, yaw, None);
            acc = body_to_enu(acc, yaw, None);
        }
        TrajectorySetpoint {
            pos,
            vel,
            acc,
            yaw: ned.yaw.map(yaw_enu_from_ned),
            yaw_rate: ned.yaw_rate.map(|r| -r),
        }
    }

    fn accept_setpoint(&mut self, sp: OffboardSetpoint) {
        self.stats.rx_setpoints += 1;
        self.last_setpoint = Some(self.time());
        // PX4 only *uses* setpoints in OFFBOARD; the stream is proof-of-life either way.
        // We store the latest so it takes effect the moment OFFBOARD is entered.
        self.offboard_sp = Some(sp);
    }
}

/// Why PX4 refuses `m` whatever its values (the frame, or a force setpoint), if it does.
fn unsupported_position_target(m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Option<&'static str> {
    type T = PositionTargetTypemask;
    let body = m.coordinate_frame == MavFrame::MAV_FRAME_BODY_NED;
    if m.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED && !body {
        return Some("SET_POSITION_TARGET_LOCAL_NED coordinate frame unsupported");
    }
    let mask = m.type_mask;
    let acc_ignored = mask.contains(T::POSITION_TARGET_TYPEMASK_AX_IGNORE)
        && mask.contains(T::POSITION_TARGET_TYPEMASK_AY_IGNORE)
        && mask.contains(T::POSITION_TARGET_TYPEMASK_AZ_IGNORE);
    if mask.contains(T::POSITION_TARGET_TYPEMASK_FORCE_SET) && !acc_ignored {
        return Some("SET_POSITION_TARGET_LOCAL_NED force setpoint unsupported");
    }
    None
}

/// The fields of a SET_POSITION_TARGET_LOCAL_NED that its type_mask uses and that are finite
/// (`None` otherwise), still NED.
#[derive(Clone, Copy, Debug)]
struct NedTarget {
    pos: [Option<f64>; 3],
    vel: [Option<f64>; 3],
    acc: [Option<f64>; 3],
    yaw: Option<f64>,
    yaw_rate: Option<f64>,
}

impl NedTarget {
    /// The used fields of `m`.
    fn of(m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Self {
        type T = PositionTargetTypemask;
        let pick =
            |bit: T, v: f32| (!m.type_mask.contains(bit) && v.is_finite()).then_some(f64::from(v));
        NedTarget {
            pos: [
                pick(T::POSITION_TARGET_TYPEMASK_X_IGNORE, m.x),
                pick(T::POSITION_TARGET_TYPEMASK_Y_IGNORE, m.y),
                pick(T::POSITION_TARGET_TYPEMASK_Z_IGNORE, m.z),
            ],
            vel: [
                pick(T::POSITION_TARGET_TYPEMASK_VX_IGNORE, m.vx),
                pick(T::POSITION_TARGET_TYPEMASK_VY_IGNORE, m.vy),
                pick(T::POSITION_TARGET_TYPEMASK_VZ_IGNORE, m.vz),
            ],
            acc: [
                pick(T::POSITION_TARGET_TYPEMASK_AX_IGNORE, m.afx),
                pick(T::POSITION_TARGET_TYPEMASK_AY_IGNORE, m.afy),
                pick(T::POSITION_TARGET_TYPEMASK_AZ_IGNORE, m.afz),
            ],
            yaw: pick(T::POSITION_TARGET_TYPEMASK_YAW_IGNORE, m.yaw),
            yaw_rate: pick(T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, m.yaw_rate),
        }
    }

    /// Nothing to fly: every field ignored or not finite.
    fn is_empty(&self) -> bool {
        let none3 = |a: &[Option<f64>; 3]| a.iter().all(Option::is_none);
        none3(&self.pos)
            && none3(&self.vel)
            && none3(&self.acc)
            && self.yaw.is_none()
            && self.yaw_rate.is_none()
    }
}

/// NED (north, east, down) → ENU (east, north, up), per axis.
fn ned_to_enu(a: [Option<f64>; 3]) -> [Option<f64>; 3] {
    [a[1], a[0], a[2].map(|d| -d)]
}

/// A body-frame vector already passed through [`ned_to_enu`] (so `a[0]` is right, `a[1]`
/// forward, `a[2]` up) turned to ENU for heading `yaw` (rad, ENU), plus `origin` when given.
/// A missing forward or right component counts as 0 when the other is set.
fn body_to_enu(a: [Option<f64>; 3], yaw: f64, origin: Option<&Vector3<f64>>) -> [Option<f64>; 3] {
    // body-NED (fwd, right) → ENU: fwd → (c, s), right → (s, −c).
    let (c, sn) = (yaw.cos(), yaw.sin());
    let (f, r) = (a[1], a[0]);
    let (x, y) = match (f, r) {
        (None, None) => (None, None),
        (f, r) => {
            let (f, r) = (f.unwrap_or(0.0), r.unwrap_or(0.0));
            (Some(f * c + r * sn), Some(f * sn - r * c))
        }
    };
    let z = a[2];
    match origin {
        Some(p) => [x.map(|x| x + p.x), y.map(|y| y + p.y), z.map(|z| z + p.z)],
        None => [x, y, z],
    }
}

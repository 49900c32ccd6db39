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

    pub(super) fn handle_position_target(
        &mut self,
        m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
        out: &mut Vec<Outgoing>,
    ) {
        type T = PositionTargetTypemask;
        let body = m.coordinate_frame == MavFrame::MAV_FRAME_BODY_NED;
        if m.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED && !body {
            self.stats.rx_invalid_setpoints += 1;
            out.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "SET_POSITION_TARGET_LOCAL_NED coordinate frame unsupported",
            ));
            return;
        }
        let mask = m.type_mask;
        let ign = |bit: T| mask.contains(bit);
        let acc_ignored = ign(T::POSITION_TARGET_TYPEMASK_AX_IGNORE)
            && ign(T::POSITION_TARGET_TYPEMASK_AY_IGNORE)
            && ign(T::POSITION_TARGET_TYPEMASK_AZ_IGNORE);
        if ign(T::POSITION_TARGET_TYPEMASK_FORCE_SET) && !acc_ignored {
            self.stats.rx_invalid_setpoints += 1;
            out.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "SET_POSITION_TARGET_LOCAL_NED force setpoint unsupported",
            ));
            return;
        }
        let pick = |bit: T, v: f32| (!ign(bit) && v.is_finite()).then_some(f64::from(v));
        let pos_ned = [
            pick(T::POSITION_TARGET_TYPEMASK_X_IGNORE, m.x),
            pick(T::POSITION_TARGET_TYPEMASK_Y_IGNORE, m.y),
            pick(T::POSITION_TARGET_TYPEMASK_Z_IGNORE, m.z),
        ];
        let vel_ned = [
            pick(T::POSITION_TARGET_TYPEMASK_VX_IGNORE, m.vx),
            pick(T::POSITION_TARGET_TYPEMASK_VY_IGNORE, m.vy),
            pick(T::POSITION_TARGET_TYPEMASK_VZ_IGNORE, m.vz),
        ];
        let acc_ned = [
            pick(T::POSITION_TARGET_TYPEMASK_AX_IGNORE, m.afx),
            pick(T::POSITION_TARGET_TYPEMASK_AY_IGNORE, m.afy),
            pick(T::POSITION_TARGET_TYPEMASK_AZ_IGNORE, m.afz),
        ];
        let yaw_ned = pick(T::POSITION_TARGET_TYPEMASK_YAW_IGNORE, m.yaw);
        let yaw_rate_ned = pick(T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, m.yaw_rate);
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
        if body {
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
}

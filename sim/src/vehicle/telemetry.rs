//! What the vehicle says unasked and on request: HEARTBEAT as PX4 sends it, the streamed
//! messages at PX4's onboard-link rates ([`crate::streams`]), their SET_MESSAGE_INTERVAL
//! overrides, and the one-shot messages REQUEST_MESSAGE can ask for.

use super::{Outgoing, Vehicle};
use crate::config::SimConfig;
use crate::frames::{
    enu_to_ned, flu_to_frd, q_ned_frd_from_q_enu_flu, quat_to_wxyz, yaw_enu_of, yaw_ned_from_enu,
};
use crate::streams::{STREAMS, default_hz};
use mavlink::MessageData;
use mavlink::dialects::common::*;

/// One streamed message's schedule.
#[derive(Clone, Debug)]
pub(super) struct Stream {
    id: u32,
    /// Seconds between sends (`None` = off).
    interval: Option<f64>,
    next: f64,
}

/// The streams at their configured rates, first sends staggered by 1 ms (PX4 streams are not
/// phase-locked either).
pub(super) fn streams(cfg: &SimConfig) -> Vec<Stream> {
    STREAMS
        .iter()
        .enumerate()
        .map(|(k, &(id, name, hz))| {
            let hz = cfg.telemetry.get(name).copied().unwrap_or(hz);
            Stream {
                id,
                interval: (hz > 0.0).then(|| 1.0 / hz),
                next: 0.001 * k as f64,
            }
        })
        .collect()
}

/// SYS_STATUS sensor bits present, enabled and healthy (what MAVSDK's `health_all_ok` needs,
/// protocol.md §4.3; PX4 SITL sets gyro, accel, mag, baro and GPS).
fn sensors() -> MavSysStatusSensor {
    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
}

/// AUTOPILOT_VERSION.capabilities.
fn capabilities() -> MavProtocolCapability {
    type C = MavProtocolCapability;
    C::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
        | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | C::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | C::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | C::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
}

impl Vehicle {
    pub(super) fn emit_streams(&mut self, out: &mut Vec<Outgoing>) {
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
                    out.push(Outgoing::all(m));
                }
                // PX4 repeats the last MISSION_ITEM_REACHED with each MISSION_CURRENT.
                if id == MISSION_CURRENT_DATA::ID
                    && let Some(m) = self.reached_repeat()
                {
                    out.push(Outgoing::all(m));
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

    /// MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval µs (0 default, −1 off).
    pub(super) fn set_message_interval(&mut self, id: f32, us: f32) -> MavResult {
        let id = id as u32;
        let now = self.quad.state().t;
        match self.streams.iter_mut().find(|s| s.id == id) {
            Some(s) => {
                let default = default_hz(id).unwrap_or(1.0);
                s.interval = if us < 0.0 {
                    None
                } else if us == 0.0 {
                    (default > 0.0).then(|| 1.0 / default)
                } else {
                    Some(f64::from(us) * 1e-6)
                };
                s.next = now;
                self.next_stream = self.next_stream.min(s.next);
                MavResult::MAV_RESULT_ACCEPTED
            }
            None => MavResult::MAV_RESULT_DENIED,
        }
    }

    /// MESSAGE_INTERVAL for message `id` (the answer to MAV_CMD_GET_MESSAGE_INTERVAL):
    /// the current interval in µs, −1 when not streamed.
    pub(super) fn message_interval(&self, id: f32) -> MavMessage {
        let id = if id.is_finite() && (0.0..=65535.0).contains(&id) {
            id as u32
        } else {
            u32::MAX
        };
        let interval_us = self
            .streams
            .iter()
            .find(|s| s.id == id)
            .and_then(|s| s.interval)
            .map_or(-1, |iv| (iv * 1e6).round() as i32);
        MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
            interval_us,
            message_id: id.min(65535) as u16,
        })
    }

    /// HEARTBEAT as PX4 sends it.
    pub fn heartbeat(&self) -> MavMessage {
        let mut base = self.mode.base_mode();
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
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
            base_mode: base,
            system_status: status,
            mavlink_version: 3,
        })
    }

    /// The message with id `id` built from the current state, if the vehicle produces it.
    pub fn message(&self, id: u32) -> Option<MavMessage> {
        let s = self.quad.state();
        let t_ms = self.time_boot_ms();
        // The estimate: the true position plus the emulated resets' shift.
        let p_est = s.p + self.est_offset;
        let p_ned = enu_to_ned(&p_est);
        let v_ned = enu_to_ned(&s.v);
        let q_ned = q_ned_frd_from_q_enu_flu(&s.q);
        let w_frd = flu_to_frd(&s.omega);
        let home = &self.cfg.home;
        Some(match id {
            HEARTBEAT_DATA::ID => self.heartbeat(),
            SYS_STATUS_DATA::ID => MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                onboard_control_sensors_present: sensors(),
                onboard_control_sensors_enabled: sensors(),
                // PX4 reports the pre-arm checks passing in `health` only (MAVSDK's
                // is_armable reads that bit).
                onboard_control_sensors_health: sensors()
                    | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK,
                load: 200,
                voltage_battery: 16_200,
                current_battery: if self.armed { 1000 } else { 50 },
                battery_remaining: 100,
                ..Default::default()
            }),
            ATTITUDE_DATA::ID => {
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
            ATTITUDE_QUATERNION_DATA::ID => {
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
            LOCAL_POSITION_NED_DATA::ID => {
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: t_ms,
                    x: p_ned.x as f32,
                    y: p_ned.y as f32,
                    z: p_ned.z as f32,
                    vx: v_ned.x as f32,
                    vy: v_ned.y as f32,
                    vz: v_ned.z as f32,
                })
            }
            GLOBAL_POSITION_INT_DATA::ID => {
                let (lat, lon) = self.lat_lon_of(&p_est);
                let hdg = yaw_ned_from_enu(yaw_enu_of(&s.q))
                    .to_degrees()
                    .rem_euclid(360.0);
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: t_ms,
                    lat,
                    lon,
                    alt: ((home.alt_m + p_est.z) * 1000.0).round() as i32,
                    relative_alt: ((p_est.z - self.nav.home.z) * 1000.0).round() as i32,
                    vx: (v_ned.x * 100.0).round() as i16,
                    vy: (v_ned.y * 100.0).round() as i16,
                    vz: (v_ned.z * 100.0).round() as i16,
                    hdg: ((hdg * 100.0).round() as u16) % 36_000,
                })
            }
            ODOMETRY_DATA::ID => {
                // As PX4 sends it: position in local NED, velocity in body FRD, the EKF's
                // reset counter.
                let [qw, qx, qy, qz] = quat_to_wxyz(&q_ned);
                let v_frd = q_ned.inverse_transform_vector(&v_ned);
                MavMessage::ODOMETRY(ODOMETRY_DATA {
                    time_usec: u64::from(t_ms) * 1000,
                    x: p_ned.x as f32,
                    y: p_ned.y as f32,
                    z: p_ned.z as f32,
                    q: [qw, qx, qy, qz],
                    vx: v_frd.x as f32,
                    vy: v_frd.y as f32,
                    vz: v_frd.z as f32,
                    rollspeed: w_frd.x as f32,
                    pitchspeed: w_frd.y as f32,
                    yawspeed: w_frd.z as f32,
                    pose_covariance: [f32::NAN; 21],
                    velocity_covariance: [f32::NAN; 21],
                    frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                    child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                    reset_counter: self.reset_counter,
                    estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_NAIVE,
                    quality: 100,
                })
            }
            MISSION_CURRENT_DATA::ID => self.mission_current(),
            GPS_RAW_INT_DATA::ID => {
                // A healthy simulated receiver: 3D fix, PX4 SITL's accuracies.
                let (lat, lon) = self.lat_lon();
                let speed = s.v.xy().norm();
                let cog = yaw_ned_from_enu(s.v.y.atan2(s.v.x))
                    .to_degrees()
                    .rem_euclid(360.0);
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: (self.time() * 1e6) as u64,
                    lat,
                    lon,
                    alt: ((home.alt_m + s.p.z) * 1000.0).round() as i32,
                    eph: 70,
                    epv: 100,
                    vel: (speed * 100.0).round().min(65_534.0) as u16,
                    cog: if speed > 0.2 {
                        ((cog * 100.0).round() as u16) % 36_000
                    } else {
                        u16::MAX
                    },
                    fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
                    satellites_visible: 12,
                    alt_ellipsoid: ((home.alt_m + s.p.z) * 1000.0).round() as i32,
                    h_acc: 300,
                    v_acc: 500,
                    vel_acc: 200,
                    hdg_acc: 0,
                    yaw: 0,
                })
            }
            ALTITUDE_DATA::ID => MavMessage::ALTITUDE(ALTITUDE_DATA {
                time_usec: (self.time() * 1e6) as u64,
                altitude_monotonic: s.p.z as f32,
                altitude_amsl: (home.alt_m + s.p.z) as f32,
                altitude_local: s.p.z as f32,
                altitude_relative: (s.p.z - self.nav.home.z) as f32,
                altitude_terrain: f32::NAN,
                bottom_clearance: s.p.z as f32,
            }),
            HOME_POSITION_DATA::ID => {
                let h = self.nav.home;
                let (lat, lon) = crate::geo::lat_lon_of(home, &h);
                let h_ned = enu_to_ned(&h);
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: (lat * 1e7).round() as i32,
                    longitude: (lon * 1e7).round() as i32,
                    altitude: ((home.alt_m + h.z) * 1000.0).round() as i32,
                    x: h_ned.x as f32,
                    y: h_ned.y as f32,
                    z: h_ned.z as f32,
                    q: [1.0, 0.0, 0.0, 0.0],
                    approach_x: 0.0,
                    approach_y: 0.0,
                    approach_z: 0.0,
                    time_usec: (self.time() * 1e6) as u64,
                })
            }
            EXTENDED_SYS_STATE_DATA::ID => {
                use super::Mode;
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
            AUTOPILOT_VERSION_DATA::ID => MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: capabilities(),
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

    /// The vehicle's latitude and longitude, 1e-7 deg (flat earth around home).
    pub(super) fn lat_lon(&self) -> (i32, i32) {
        self.lat_lon_of(&self.quad.state().p)
    }

    /// The latitude and longitude of `p` (ENU), 1e-7 deg.
    fn lat_lon_of(&self, p: &nalgebra::Vector3<f64>) -> (i32, i32) {
        let (lat, lon) = crate::geo::lat_lon_of(&self.cfg.home, p);
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    }
}

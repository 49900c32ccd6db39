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
use nalgebra::{UnitQuaternion, Vector3};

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

/// AUTOPILOT_VERSION of system `sysid`: a fixed software version (1.15.0, release) and the
/// capabilities the emulation has.
fn autopilot_version(sysid: u8) -> MavMessage {
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: capabilities(),
        uid: 0x5349_4D00_0000_0001 + u64::from(sysid),
        flight_sw_version: 0x010F_00FF,
        middleware_sw_version: 0x010F_00FF,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        ..Default::default()
    })
}

/// The estimator's view of the vehicle, as the streamed messages report it.
struct Estimate {
    /// Time since boot, ms.
    t_ms: u32,
    /// Estimated position, m, ENU (the truth plus the emulated resets' shift).
    p_enu: Vector3<f64>,
    /// The same in NED.
    p_ned: Vector3<f64>,
    /// Velocity, m/s, NED.
    v_ned: Vector3<f64>,
    /// Attitude, body FRD → NED.
    q_ned: UnitQuaternion<f64>,
    /// Body rates, FRD, rad/s.
    w_frd: Vector3<f64>,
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
        Some(match id {
            HEARTBEAT_DATA::ID => self.heartbeat(),
            SYS_STATUS_DATA::ID => self.sys_status(),
            ATTITUDE_DATA::ID => self.attitude(),
            ATTITUDE_QUATERNION_DATA::ID => self.attitude_quaternion(),
            LOCAL_POSITION_NED_DATA::ID => self.local_position_ned(),
            GLOBAL_POSITION_INT_DATA::ID => self.global_position_int(),
            ODOMETRY_DATA::ID => self.odometry(),
            MISSION_CURRENT_DATA::ID => self.mission_current(),
            GPS_RAW_INT_DATA::ID => self.gps_raw_int(),
            ALTITUDE_DATA::ID => self.altitude(),
            HOME_POSITION_DATA::ID => self.home_position(),
            EXTENDED_SYS_STATE_DATA::ID => self.extended_sys_state(),
            AUTOPILOT_VERSION_DATA::ID => autopilot_version(self.cfg.sysid),
            _ => return None,
        })
    }

    /// What the estimator reports now: the true state, the position shifted by the emulated
    /// resets, in NED/FRD.
    fn estimate(&self) -> Estimate {
        let s = self.quad.state();
        let p_enu = s.p + self.est_offset;
        Estimate {
            t_ms: self.time_boot_ms(),
            p_enu,
            p_ned: enu_to_ned(&p_enu),
            v_ned: enu_to_ned(&s.v),
            q_ned: q_ned_frd_from_q_enu_flu(&s.q),
            w_frd: flu_to_frd(&s.omega),
        }
    }

    /// SYS_STATUS: every sensor healthy, a full battery.
    fn sys_status(&self) -> MavMessage {
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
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
        })
    }

    /// ATTITUDE: Euler angles (NED/FRD) and body rates.
    fn attitude(&self) -> MavMessage {
        let e = self.estimate();
        let (roll, pitch, yaw) = e.q_ned.euler_angles();
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: e.t_ms,
            roll: roll as f32,
            pitch: pitch as f32,
            yaw: yaw as f32,
            rollspeed: e.w_frd.x as f32,
            pitchspeed: e.w_frd.y as f32,
            yawspeed: e.w_frd.z as f32,
        })
    }

    /// ATTITUDE_QUATERNION: the attitude (NED/FRD) and body rates.
    fn attitude_quaternion(&self) -> MavMessage {
        let e = self.estimate();
        let [q1, q2, q3, q4] = quat_to_wxyz(&e.q_ned);
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: e.t_ms,
            q1,
            q2,
            q3,
            q4,
            rollspeed: e.w_frd.x as f32,
            pitchspeed: e.w_frd.y as f32,
            yawspeed: e.w_frd.z as f32,
            repr_offset_q: [0.0; 4],
        })
    }

    /// LOCAL_POSITION_NED: the estimated position and the velocity.
    fn local_position_ned(&self) -> MavMessage {
        let e = self.estimate();
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: e.t_ms,
            x: e.p_ned.x as f32,
            y: e.p_ned.y as f32,
            z: e.p_ned.z as f32,
            vx: e.v_ned.x as f32,
            vy: e.v_ned.y as f32,
            vz: e.v_ned.z as f32,
        })
    }

    /// GLOBAL_POSITION_INT: the estimated position as latitude, longitude and altitudes, the
    /// velocity and the heading.
    fn global_position_int(&self) -> MavMessage {
        let e = self.estimate();
        let (lat, lon) = self.lat_lon_of(&e.p_enu);
        let hdg = yaw_ned_from_enu(yaw_enu_of(&self.quad.state().q))
            .to_degrees()
            .rem_euclid(360.0);
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: e.t_ms,
            lat,
            lon,
            alt: ((self.cfg.home.alt_m + e.p_enu.z) * 1000.0).round() as i32,
            relative_alt: ((e.p_enu.z - self.nav.home.z) * 1000.0).round() as i32,
            vx: (e.v_ned.x * 100.0).round() as i16,
            vy: (e.v_ned.y * 100.0).round() as i16,
            vz: (e.v_ned.z * 100.0).round() as i16,
            hdg: ((hdg * 100.0).round() as u16) % 36_000,
        })
    }

    /// ODOMETRY as PX4 sends it: position in local NED, velocity in body FRD, the EKF's reset
    /// counter.
    fn odometry(&self) -> MavMessage {
        let e = self.estimate();
        let [qw, qx, qy, qz] = quat_to_wxyz(&e.q_ned);
        let v_frd = e.q_ned.inverse_transform_vector(&e.v_ned);
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: u64::from(e.t_ms) * 1000,
            x: e.p_ned.x as f32,
            y: e.p_ned.y as f32,
            z: e.p_ned.z as f32,
            q: [qw, qx, qy, qz],
            vx: v_frd.x as f32,
            vy: v_frd.y as f32,
            vz: v_frd.z as f32,
            rollspeed: e.w_frd.x as f32,
            pitchspeed: e.w_frd.y as f32,
            yawspeed: e.w_frd.z as f32,
            pose_covariance: [f32::NAN; 21],
            velocity_covariance: [f32::NAN; 21],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            reset_counter: self.reset_counter,
            estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_NAIVE,
            quality: 100,
        })
    }

    /// GPS_RAW_INT from a healthy simulated receiver: 3D fix, PX4 SITL's accuracies, the true
    /// position (the receiver knows nothing of estimator resets).
    fn gps_raw_int(&self) -> MavMessage {
        let s = self.quad.state();
        let alt_mm = ((self.cfg.home.alt_m + s.p.z) * 1000.0).round() as i32;
        let (lat, lon) = self.lat_lon();
        let speed = s.v.xy().norm();
        let cog = yaw_ned_from_enu(s.v.y.atan2(s.v.x))
            .to_degrees()
            .rem_euclid(360.0);
        MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            time_usec: (self.time() * 1e6) as u64,
            lat,
            lon,
            alt: alt_mm,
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
            alt_ellipsoid: alt_mm,
            h_acc: 300,
            v_acc: 500,
            vel_acc: 200,
            hdg_acc: 0,
            yaw: 0,
        })
    }

    /// ALTITUDE: the true height, above home and AMSL.
    fn altitude(&self) -> MavMessage {
        let z = self.quad.state().p.z;
        MavMessage::ALTITUDE(ALTITUDE_DATA {
            time_usec: (self.time() * 1e6) as u64,
            altitude_monotonic: z as f32,
            altitude_amsl: (self.cfg.home.alt_m + z) as f32,
            altitude_local: z as f32,
            altitude_relative: (z - self.nav.home.z) as f32,
            altitude_terrain: f32::NAN,
            bottom_clearance: z as f32,
        })
    }

    /// HOME_POSITION: where home is, global and local.
    fn home_position(&self) -> MavMessage {
        let origin = &self.cfg.home;
        let h = self.nav.home;
        let (lat, lon) = crate::geo::lat_lon_of(origin, &h);
        let h_ned = enu_to_ned(&h);
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: (lat * 1e7).round() as i32,
            longitude: (lon * 1e7).round() as i32,
            altitude: ((origin.alt_m + h.z) * 1000.0).round() as i32,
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

    /// EXTENDED_SYS_STATE: on the ground, taking off, landing or in the air.
    fn extended_sys_state(&self) -> MavMessage {
        use super::Mode;
        let landed_state = if self.quad.state().landed {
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

    /// The vehicle's latitude and longitude, 1e-7 deg (flat earth around home).
    pub(super) fn lat_lon(&self) -> (i32, i32) {
        self.lat_lon_of(&self.quad.state().p)
    }

    /// The latitude and longitude of `p` (ENU), 1e-7 deg.
    fn lat_lon_of(&self, p: &Vector3<f64>) -> (i32, i32) {
        let (lat, lon) = crate::geo::lat_lon_of(&self.cfg.home, p);
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    }
}

//! MAVLink messages in and out: telemetry decoded from `MavMessage` into the controller's frames
//! (ENU/FLU, via `frames`: the app never sees NED), and builders for what the bridge sends
//! (which convert back). Pure functions, no IO.

use mavlink::dialects::common::{self as mav, MavCmd, MavMessage};
use mavlink::{MavHeader, MessageData};
use nalgebra::UnitQuaternion;

use super::Mode;
use super::frames;
use crate::control::{MeasuredState, Vec3};

/// Our component id: MAV_COMP_ID_ONBOARD_COMPUTER.
pub const OUR_COMPID: u8 = mav::MavComponent::MAV_COMP_ID_ONBOARD_COMPUTER as u8;
/// MAV_COMP_ID_AUTOPILOT1.
pub const AUTOPILOT_COMPID: u8 = mav::MavComponent::MAV_COMP_ID_AUTOPILOT1 as u8;
/// Message ids we request rates for.
pub const MSG_LOCAL_POSITION_NED: u32 = mav::LOCAL_POSITION_NED_DATA::ID;
/// ATTITUDE_QUATERNION.
pub const MSG_ATTITUDE_QUATERNION: u32 = mav::ATTITUDE_QUATERNION_DATA::ID;
/// EXTENDED_SYS_STATE (landed state).
pub const MSG_EXTENDED_SYS_STATE: u32 = mav::EXTENDED_SYS_STATE_DATA::ID;
/// SYS_STATUS (sensor health, the pre-arm bit).
pub const MSG_SYS_STATUS: u32 = mav::SYS_STATUS_DATA::ID;
/// ODOMETRY (331): PX4's estimate with its `reset_counter` (asked for on PX4 only).
pub const MSG_ODOMETRY: u32 = mav::ODOMETRY_DATA::ID;
/// ArduPilot's EKF_STATUS_REPORT (not in `common`: [`super::extra`]).
pub const MSG_EKF_STATUS_REPORT: u32 = super::extra::EKF_STATUS_REPORT_ID;

/// Landed state from EXTENDED_SYS_STATE.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Landed {
    /// Unknown / not reported.
    Undefined,
    /// On the ground.
    OnGround,
    /// Flying (in air, taking off or landing).
    InAir,
}

/// A measured attitude: the controller's body FLU → world ENU, its heading, and the MAVLink
/// quaternion it came from (for the flight log, which records MAVLink's frames).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attitude {
    /// Body FLU → world ENU.
    pub q_enu_flu: UnitQuaternion<f64>,
    /// Heading: ENU yaw of the body x axis (rad from East, CCW), [`frames::yaw_of_enu_flu`].
    pub yaw_enu: f64,
    /// As received: `[w, x, y, z]` body FRD → NED.
    pub q_ned_frd: [f32; 4],
}

/// Which message an [`Attitude`] came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttitudeSource {
    /// ATTITUDE_QUATERNION (requested).
    Quaternion,
    /// ATTITUDE (Euler angles): what ArduPilot's stream groups carry (EXTRA1) when the
    /// quaternion's rate request is refused.
    Euler,
}

impl Attitude {
    /// From ATTITUDE's Euler angles (body FRD relative to NED, ZYX); `None` if not finite.
    pub fn from_euler(roll: f32, pitch: f32, yaw: f32) -> Option<Self> {
        let q = frames::q_ned_frd_from_euler(roll, pitch, yaw)?;
        Self::from_mavlink(frames::to_mavlink_q(&q))
    }

    /// From MAVLink's `[w, x, y, z]` body FRD → NED; `None` if not a finite unit quaternion.
    pub fn from_mavlink(q_ned_frd: [f32; 4]) -> Option<Self> {
        let q_enu_flu = frames::q_enu_flu_from_ned_frd(&frames::from_mavlink_q(q_ned_frd)?);
        Some(Attitude {
            yaw_enu: frames::yaw_of_enu_flu(&q_enu_flu),
            q_enu_flu,
            q_ned_frd,
        })
    }
}

/// Telemetry the bridge uses, in the controller's frames (ENU/FLU) and units.
#[derive(Clone, Debug, PartialEq)]
pub enum Telemetry {
    /// HEARTBEAT.
    Heartbeat {
        /// Which autopilot (INVALID = not an autopilot).
        autopilot: mav::MavAutopilot,
        /// MAV_TYPE.
        mavtype: mav::MavType,
        /// base_mode flags.
        base_mode: mav::MavModeFlag,
        /// custom_mode (PX4: main << 16 | sub << 24; ArduPilot: mode number).
        custom_mode: u32,
        /// MAV_STATE.
        system_status: mav::MavState,
    },
    /// LOCAL_POSITION_NED, as ENU position and velocity.
    Position {
        /// Vehicle boot time, ms.
        time_boot_ms: u32,
        /// Position and velocity, ENU (m, m/s).
        state: MeasuredState,
    },
    /// ODOMETRY: only what the bridge uses of it, the estimator's reset counter (its position
    /// flies from LOCAL_POSITION_NED; the two come from the same estimator update on PX4).
    Odometry {
        /// Vehicle boot time, ms (from `time_usec`).
        time_boot_ms: u32,
        /// Incremented by the estimator on every reset (position, velocity or heading).
        reset_counter: u8,
    },
    /// ATTITUDE_QUATERNION (dropped if not a finite unit quaternion) or ATTITUDE (Euler;
    /// dropped if not finite).
    Attitude {
        /// Vehicle boot time, ms.
        time_boot_ms: u32,
        /// The attitude.
        attitude: Attitude,
        /// Which message.
        source: AttitudeSource,
    },
    /// SYS_STATUS's sensor bitmasks.
    SysStatus(super::health::SensorBits),
    /// COMMAND_ACK.
    CommandAck {
        /// The command answered.
        command: MavCmd,
        /// The answer.
        result: mav::MavResult,
        /// Whom it answers: `(target_system, target_component)` (MAVLink 2 extension fields;
        /// `(0, 0)`: not said, as in a MAVLink 1 frame).
        target: (u8, u8),
    },
    /// PARAM_VALUE.
    ParamValue {
        /// Parameter name.
        name: String,
        /// Value (as float; integer params arrive byte-wise, see `param_as_int`).
        value: f32,
        /// Its type.
        param_type: mav::MavParamType,
    },
    /// EXTENDED_SYS_STATE.
    ExtendedSysState {
        /// Landed state.
        landed: Landed,
    },
    /// STATUSTEXT.
    StatusText {
        /// Severity.
        severity: mav::MavSeverity,
        /// Text.
        text: String,
    },
    /// TIMESYNC: a request (`tc1 = 0`) or the answer to one (`tc1` = the answerer's clock, ns;
    /// `ts1` echoes the requester's).
    TimeSync {
        /// The answerer's time (ns), 0 in a request.
        tc1: i64,
        /// The requester's time (ns).
        ts1: i64,
    },
}

impl Telemetry {
    /// Armed flag of a HEARTBEAT.
    pub fn armed(&self) -> Option<bool> {
        match self {
            Telemetry::Heartbeat { base_mode, .. } => {
                Some(base_mode.contains(mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))
            }
            _ => None,
        }
    }
}

/// NED (m or m/s, f32 as MAVLink sends) → ENU.
fn enu(x: f32, y: f32, z: f32) -> Vec3 {
    frames::enu_from_ned(&Vec3::new(x as f64, y as f64, z as f64))
}

/// Decode what the bridge uses; `None` for everything else.
pub fn decode(msg: &MavMessage) -> Option<Telemetry> {
    Some(match msg {
        MavMessage::HEARTBEAT(h) => Telemetry::Heartbeat {
            autopilot: h.autopilot,
            mavtype: h.mavtype,
            base_mode: h.base_mode,
            custom_mode: h.custom_mode,
            system_status: h.system_status,
        },
        MavMessage::LOCAL_POSITION_NED(p) => Telemetry::Position {
            time_boot_ms: p.time_boot_ms,
            state: MeasuredState {
                p: enu(p.x, p.y, p.z),
                v: enu(p.vx, p.vy, p.vz),
            },
        },
        MavMessage::ODOMETRY(o) => Telemetry::Odometry {
            time_boot_ms: (o.time_usec / 1000) as u32,
            reset_counter: o.reset_counter,
        },
        MavMessage::ATTITUDE_QUATERNION(a) => Telemetry::Attitude {
            time_boot_ms: a.time_boot_ms,
            attitude: Attitude::from_mavlink([a.q1, a.q2, a.q3, a.q4])?,
            source: AttitudeSource::Quaternion,
        },
        MavMessage::ATTITUDE(a) => Telemetry::Attitude {
            time_boot_ms: a.time_boot_ms,
            attitude: Attitude::from_euler(a.roll, a.pitch, a.yaw)?,
            source: AttitudeSource::Euler,
        },
        MavMessage::SYS_STATUS(s) => Telemetry::SysStatus(super::health::SensorBits {
            present: s.onboard_control_sensors_present.bits(),
            enabled: s.onboard_control_sensors_enabled.bits(),
            health: s.onboard_control_sensors_health.bits(),
        }),
        MavMessage::COMMAND_ACK(a) => Telemetry::CommandAck {
            command: a.command,
            result: a.result,
            target: (a.target_system, a.target_component),
        },
        MavMessage::PARAM_VALUE(p) => Telemetry::ParamValue {
            name: char_array_str(&p.param_id),
            value: p.param_value,
            param_type: p.param_type,
        },
        MavMessage::EXTENDED_SYS_STATE(s) => Telemetry::ExtendedSysState {
            landed: match s.landed_state {
                mav::MavLandedState::MAV_LANDED_STATE_ON_GROUND => Landed::OnGround,
                mav::MavLandedState::MAV_LANDED_STATE_IN_AIR
                | mav::MavLandedState::MAV_LANDED_STATE_TAKEOFF
                | mav::MavLandedState::MAV_LANDED_STATE_LANDING => Landed::InAir,
                _ => Landed::Undefined,
            },
        },
        MavMessage::STATUSTEXT(s) => Telemetry::StatusText {
            severity: s.severity,
            text: char_array_str(&s.text),
        },
        MavMessage::TIMESYNC(t) => Telemetry::TimeSync {
            tc1: t.tc1,
            ts1: t.ts1,
        },
        _ => return None,
    })
}

fn char_array_str<const N: usize>(c: &mavlink::types::CharArray<N>) -> String {
    let bytes: &[u8] = &c[..];
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// Integer parameter value: PX4 sends ints byte-wise in the float (`param_type` ≤ 8, i.e. not
/// REAL32/REAL64); ArduPilot sends them as float values. Returns the integer either way.
pub fn param_as_int(value: f32, param_type: mav::MavParamType, bytewise: bool) -> i64 {
    use mav::MavParamType::{MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_REAL64};
    if matches!(param_type, MAV_PARAM_TYPE_REAL32 | MAV_PARAM_TYPE_REAL64) || !bytewise {
        value.round() as i64
    } else {
        i32::from_le_bytes(value.to_le_bytes()) as i64
    }
}

/// The header we send with: the vehicle's sysid is not ours to take; we use `our_sysid`
/// (normally the vehicle's, as a companion does) and compid 191.
pub fn header(our_sysid: u8) -> MavHeader {
    MavHeader {
        system_id: our_sysid as _,
        component_id: OUR_COMPID,
        sequence: 0,
    }
}

/// A TIMESYNC request to `target` stamped `ts1_ns` (our clock): PX4 and ArduPilot answer with
/// their own clock in `tc1` and `ts1` echoed, which gives the round trip.
pub fn timesync_request(target: u8, ts1_ns: i64) -> MavMessage {
    MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
        tc1: 0,
        ts1: ts1_ns,
        target_system: target,
        target_component: AUTOPILOT_COMPID,
    })
}

/// Our 1 Hz HEARTBEAT: type ONBOARD_CONTROLLER (18), autopilot INVALID (8).
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: mav::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: mav::MavModeFlag::empty(),
        system_status: mav::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// Every command the bridge sends, as one COMMAND_LONG each ([`Command::message`]).
///
/// Parameters are valid for PX4 and ArduPilot alike: every parameter a command does not use is
/// **0**, never NaN. ArduPilot reads some "unused" parameters (SET_MESSAGE_INTERVAL's 3–6 must
/// be 0 or it answers DENIED), and its SITL traps the floating-point exception a NaN raises in
/// a comparison ("Floating point exception – aborting"). NaN appears only where the MAVLink
/// spec gives it a meaning and the autopilot that receives the command takes it: NAV_LAND's
/// yaw (param 4, "NaN: the current heading mode") and position (5–7, the current position),
/// sent to PX4 only (ArduPilot lands by mode: [`super::Profile::land_command`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// MAV_CMD_SET_MESSAGE_INTERVAL: stream message `id` at `hz`, to the flight stack's
    /// default target.
    SetMessageInterval {
        /// Message id.
        id: u32,
        /// Rate (Hz, > 0).
        hz: f64,
    },
    /// MAV_CMD_DO_SET_MODE with the custom-mode flag: param 2 = main mode (PX4) or mode number
    /// (ArduPilot), param 3 = sub mode.
    SetMode(Mode),
    /// MAV_CMD_COMPONENT_ARM_DISARM: arm (`true`) or disarm, never forced.
    Arm(bool),
    /// MAV_CMD_NAV_LAND at the current position, keeping the heading (PX4).
    Land,
}

impl Command {
    /// Its MAV_CMD.
    pub fn id(&self) -> MavCmd {
        match self {
            Command::SetMessageInterval { .. } => MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            Command::SetMode(_) => MavCmd::MAV_CMD_DO_SET_MODE,
            Command::Arm(_) => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            Command::Land => MavCmd::MAV_CMD_NAV_LAND,
        }
    }

    /// Its seven parameters (see the type's docs for the rule on unused ones).
    pub fn params(&self) -> [f32; 7] {
        match *self {
            Command::SetMessageInterval { id, hz } => {
                let interval_us = (1e6 / hz).round() as f32;
                [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0]
            }
            Command::SetMode(m) => [
                mav::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
                m.main as f32,
                m.sub as f32,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            Command::Arm(arm) => [f32::from(u8::from(arm)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Command::Land => [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        }
    }

    /// The COMMAND_LONG to (`target`, compid 1), first transmission.
    pub fn message(&self, target: u8) -> MavMessage {
        let p = self.params();
        MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: self.id(),
            target_system: target,
            target_component: AUTOPILOT_COMPID,
            confirmation: 0,
        })
    }
}

/// PARAM_REQUEST_READ by name.
pub fn param_request_read(target: u8, name: &str) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(mav::PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: target,
        target_component: AUTOPILOT_COMPID,
        param_id: name.into(),
    })
}

/// PARAM_SET `name` = `value` as `param_type` (the type the vehicle reported; ArduPilot
/// sends every parameter as a float value whatever its type, so an integer goes as its
/// float value). The vehicle answers with a PARAM_VALUE echo.
pub fn param_set(target: u8, name: &str, value: f32, param_type: mav::MavParamType) -> MavMessage {
    MavMessage::PARAM_SET(mav::PARAM_SET_DATA {
        param_value: value,
        target_system: target,
        target_component: AUTOPILOT_COMPID,
        param_id: name.into(),
        param_type,
    })
}

/// A MAVLink stream group (MAV_DATA_STREAM) and what ArduPilot Copter puts in it that the
/// bridge reads (ArduCopter/GCS_Mavlink.cpp, `STREAM_*_msgs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DataStream {
    /// EXTENDED_STATUS (2): SYS_STATUS, GPS_RAW_INT, …
    ExtendedStatus,
    /// POSITION (6): GLOBAL_POSITION_INT, LOCAL_POSITION_NED.
    Position,
    /// EXTRA1 (10): ATTITUDE (Euler; no ATTITUDE_QUATERNION in any group), …
    Extra1,
    /// EXTRA3 (12): EKF_STATUS_REPORT, …
    Extra3,
}

impl DataStream {
    /// MAV_DATA_STREAM id.
    pub fn id(self) -> u8 {
        match self {
            DataStream::ExtendedStatus => 2,
            DataStream::Position => 6,
            DataStream::Extra1 => 10,
            DataStream::Extra3 => 12,
        }
    }
}

/// REQUEST_DATA_STREAM: start `stream` at `hz` (whole Hz, at least 1). MAVLink deprecated
/// the stream groups for SET_MESSAGE_INTERVAL, but ArduPilot still honours them (they are
/// its MAVx_ rate parameters) and PX4 ignores them: the fallback for a refused rate request.
/// It has no answer: the caller measures what arrives.
#[allow(deprecated)]
pub fn request_data_stream(target: u8, stream: DataStream, hz: f64) -> MavMessage {
    use mav::MavDataStream as S;
    MavMessage::REQUEST_DATA_STREAM(mav::REQUEST_DATA_STREAM_DATA {
        req_message_rate: hz.round().clamp(1.0, u16::MAX as f64) as u16,
        target_system: target,
        target_component: AUTOPILOT_COMPID,
        req_stream_id: match stream {
            DataStream::ExtendedStatus => S::MAV_DATA_STREAM_EXTENDED_STATUS,
            DataStream::Position => S::MAV_DATA_STREAM_POSITION,
            DataStream::Extra1 => S::MAV_DATA_STREAM_EXTRA1,
            DataStream::Extra3 => S::MAV_DATA_STREAM_EXTRA3,
        },
        start_stop: 1,
    })
}

/// The MAVLink attitude (`[w, x, y, z]` body FRD → NED) of a controller attitude (body FLU →
/// world ENU), canonical sign: what [`set_attitude_target`] sends.
pub fn mavlink_attitude(q_enu_flu: &UnitQuaternion<f64>) -> [f32; 4] {
    frames::to_mavlink_q(&frames::q_ned_frd_from_enu_flu(q_enu_flu))
}

/// SET_ATTITUDE_TARGET: attitude `q` = `[w, x, y, z]` body FRD → NED ([`mavlink_attitude`])
/// and normalized thrust; body rates ignored (type_mask 7), thrust_body unused.
pub fn set_attitude_target(target: u8, time_boot_ms: u32, q: [f32; 4], thrust: f32) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(mav::SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q,
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust,
        target_system: target,
        target_component: AUTOPILOT_COMPID,
        type_mask: mav::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | mav::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | mav::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        thrust_body: [0.0; 3],
    })
}

#[cfg(test)]
mod tests {
    use super::super::Profile;
    use super::*;

    #[test]
    fn heartbeat_is_an_onboard_controller() {
        let MavMessage::HEARTBEAT(h) = heartbeat() else {
            panic!()
        };
        assert_eq!(h.mavtype as u8, 18);
        assert_eq!(h.autopilot as u8, 8);
        assert_eq!(header(1).component_id, 191);
    }

    #[test]
    fn px4_offboard_set_mode_encoding() {
        let MavMessage::COMMAND_LONG(c) = Command::SetMode(Mode { main: 6, sub: 0 }).message(1)
        else {
            panic!()
        };
        assert_eq!(c.command as u32, 176);
        assert_eq!((c.param1, c.param2, c.param3), (1.0, 6.0, 0.0));
        assert_eq!((c.target_system, c.target_component), (1, 1));
    }

    #[test]
    fn message_interval_in_microseconds() {
        let MavMessage::COMMAND_LONG(c) =
            Command::SetMessageInterval { id: 32, hz: 100.0 }.message(1)
        else {
            panic!()
        };
        assert_eq!(c.command as u32, 511);
        assert_eq!((c.param1, c.param2), (32.0, 10_000.0));
    }

    /// Every command either profile sends, with its exact parameters (`NAN` where NaN is
    /// sent). Rows come from the profiles' own choices (the supervisor sends exactly these).
    fn command_table() -> Vec<(Profile, Command, [f32; 7])> {
        use super::super::{ardupilot, px4};
        const N: f32 = f32::NAN;
        let mut t = Vec::new();
        for p in [Profile::Px4, Profile::Ardupilot] {
            for (id, hz, us) in [
                (MSG_LOCAL_POSITION_NED, 100.0, 10_000.0),
                (MSG_ATTITUDE_QUATERNION, 100.0, 10_000.0),
                (MSG_EXTENDED_SYS_STATE, 5.0, 200_000.0),
            ] {
                let c = Command::SetMessageInterval { id, hz };
                t.push((p, c, [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0]));
            }
            for m in [p.offboard(), p.hold(), p.land()] {
                let c = Command::SetMode(m);
                t.push((p, c, [1.0, m.main as f32, m.sub as f32, 0.0, 0.0, 0.0, 0.0]));
            }
            t.push((p, Command::Arm(true), [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
            t.push((p, Command::Arm(false), [0.0; 7]));
            let land = match p {
                Profile::Px4 => [0.0, 0.0, 0.0, N, N, N, N],
                Profile::Ardupilot => [1.0, ardupilot::LAND.main as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
            };
            t.push((p, p.land_command(), land));
        }
        assert_eq!(px4::OFFBOARD, Profile::Px4.offboard());
        t
    }

    /// Where the MAVLink spec gives NaN a meaning, and which autopilots are sent it there.
    fn nan_allowed(p: Profile, c: MavCmd, param: usize) -> bool {
        // NAV_LAND: yaw (4) "NaN to use the current system yaw heading mode"; position (5–7)
        // optional, NaN = the current one. PX4 lands at the current position on it.
        c == MavCmd::MAV_CMD_NAV_LAND && param >= 3 && p == Profile::Px4
    }

    fn variant(c: &Command) -> usize {
        // No wildcard: a new command must get a number here, and then a row in the table.
        match c {
            Command::SetMessageInterval { .. } => 0,
            Command::SetMode(_) => 1,
            Command::Arm(_) => 2,
            Command::Land => 3,
        }
    }

    #[test]
    fn every_command_is_valid_for_both_autopilots() {
        let table = command_table();
        let mut seen = [false; 4];
        for (profile, cmd, want) in &table {
            seen[variant(cmd)] = true;
            let MavMessage::COMMAND_LONG(c) = cmd.message(7) else {
                panic!("{cmd:?} is not a COMMAND_LONG")
            };
            assert_eq!(c.command, cmd.id());
            assert_eq!((c.target_system, c.target_component), (7, AUTOPILOT_COMPID));
            assert_eq!(c.confirmation, 0, "{cmd:?}: first transmission");
            let got = [
                c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
            ];
            for (i, (g, w)) in got.iter().zip(want).enumerate() {
                let what = format!("{profile:?} {cmd:?} param{}", i + 1);
                assert!(!g.is_infinite(), "{what}: ±inf");
                if g.is_nan() {
                    assert!(nan_allowed(*profile, c.command, i), "{what}: NaN");
                    assert!(w.is_nan(), "{what}: NaN, want {w}");
                } else {
                    assert_eq!(g, w, "{what}");
                }
            }
            if *profile == Profile::Ardupilot {
                assert!(
                    got.iter().all(|g| g.is_finite()),
                    "{cmd:?}: NaN to ArduPilot"
                );
            }
            if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL {
                // ArduPilot: DENIED unless 3–6 are 0 (GCS_Common.cpp); 7 = default target.
                assert_eq!(&got[2..], &[0.0; 5], "{cmd:?}");
            }
        }
        assert!(seen.iter().all(|s| *s), "every command variant has a row");
    }

    #[test]
    fn attitude_target_mask_and_fields() {
        let MavMessage::SET_ATTITUDE_TARGET(s) =
            set_attitude_target(1, 42, [1.0, 0.0, 0.0, 0.0], 0.5)
        else {
            panic!()
        };
        assert_eq!(s.type_mask.bits(), 7);
        assert_eq!(s.thrust, 0.5);
        assert_eq!(s.time_boot_ms, 42);
    }

    #[test]
    fn decode_roundtrip_of_key_messages() {
        let m = MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
            time_boot_ms: 7,
            x: 1.0,
            y: 2.0,
            z: -3.0,
            vx: 0.1,
            vy: 0.2,
            vz: -0.3,
        });
        let Some(Telemetry::Position {
            time_boot_ms,
            state,
        }) = decode(&m)
        else {
            panic!()
        };
        assert_eq!(time_boot_ms, 7);
        // NED (1 N, 2 E, −3 D) is ENU (2 E, 1 N, 3 U); the app never sees NED.
        assert_eq!(state.p, Vec3::new(2.0, 1.0, 3.0));
        assert_eq!(
            state.v,
            Vec3::new(0.2f32 as f64, 0.1f32 as f64, 0.3f32 as f64)
        );
        // A level attitude facing North: ENU yaw π/2.
        let q = MavMessage::ATTITUDE_QUATERNION(mav::ATTITUDE_QUATERNION_DATA {
            q1: 1.0,
            ..Default::default()
        });
        let Some(Telemetry::Attitude { attitude, .. }) = decode(&q) else {
            panic!()
        };
        assert!((attitude.yaw_enu - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(mavlink_attitude(&attitude.q_enu_flu), [1.0, 0.0, 0.0, 0.0]);
        // Not a unit quaternion: dropped.
        let bad = MavMessage::ATTITUDE_QUATERNION(mav::ATTITUDE_QUATERNION_DATA::default());
        assert_eq!(decode(&bad), None);
        let pv = MavMessage::PARAM_VALUE(mav::PARAM_VALUE_DATA {
            param_value: 0.5,
            param_count: 1,
            param_index: 0,
            param_id: "MPC_THR_HOVER".into(),
            param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        assert_eq!(
            decode(&pv),
            Some(Telemetry::ParamValue {
                name: "MPC_THR_HOVER".into(),
                value: 0.5,
                param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32
            })
        );
        let od = MavMessage::ODOMETRY(mav::ODOMETRY_DATA {
            time_usec: 12_345_678,
            reset_counter: 3,
            ..Default::default()
        });
        assert_eq!(
            decode(&od),
            Some(Telemetry::Odometry {
                time_boot_ms: 12_345,
                reset_counter: 3
            })
        );
    }

    #[test]
    fn integer_params() {
        let bytewise = f32::from_le_bytes(8i32.to_le_bytes());
        use mav::MavParamType::{MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32};
        assert_eq!(param_as_int(bytewise, MAV_PARAM_TYPE_INT32, true), 8);
        assert_eq!(param_as_int(8.0, MAV_PARAM_TYPE_INT32, false), 8);
        assert_eq!(param_as_int(8.0, MAV_PARAM_TYPE_REAL32, true), 8);
    }
}

//! The telemetry streams the emulated vehicle sends unasked, with PX4's rates on its onboard
//! (offboard-API) link. Shared by the config (which validates rate overrides by name) and the
//! vehicle (which schedules them); depends on nothing else in the crate.

/// Streamed messages: (MAVLink message id, name, PX4 onboard-link default rate in Hz).
/// ODOMETRY is off unless asked for (SET_MESSAGE_INTERVAL or `[sim.telemetry]`).
pub const STREAMS: [(u32, &str, f64); 12] = [
    (0, "HEARTBEAT", 1.0),
    (1, "SYS_STATUS", 5.0),
    (24, "GPS_RAW_INT", 10.0),
    (30, "ATTITUDE", 100.0),
    (31, "ATTITUDE_QUATERNION", 50.0),
    (32, "LOCAL_POSITION_NED", 30.0),
    (33, "GLOBAL_POSITION_INT", 50.0),
    (42, "MISSION_CURRENT", 1.0),
    (141, "ALTITUDE", 10.0),
    (242, "HOME_POSITION", 0.5),
    (245, "EXTENDED_SYS_STATE", 5.0),
    (331, "ODOMETRY", 0.0),
];

/// The message id of a streamed message, by name.
pub fn stream_id(name: &str) -> Option<u32> {
    STREAMS.iter().find(|s| s.1 == name).map(|s| s.0)
}

/// The default rate of a streamed message, Hz (`None` for ids that are not streamed).
pub fn default_hz(id: u32) -> Option<f64> {
    STREAMS.iter().find(|s| s.0 == id).map(|s| s.2)
}

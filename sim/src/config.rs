//! Simulator configuration: the vehicle model, its initial state, the disturbance, and the
//! PX4 parameters the emulation uses. Loaded from TOML (`configs/sim.toml`); every table
//! rejects unknown keys so a typo is an error that names the key.

use crate::disturbance::Disturbance;
use crate::error::SimError;
use crate::poscontrol::PosControlParams;
use crate::quadrotor::{AttitudeModelKind, InitialState, QuadConfig};
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;

/// The PX4 parameters the emulation reads (names as in PX4; exposed over the PARAM protocol).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct Px4Params {
    /// Takeoff altitude above home, m.
    pub mis_takeoff_alt: f64,
    /// Offboard setpoint timeout, s.
    pub com_of_loss_t: f64,
    /// Offboard-loss action: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold,
    /// 6 Terminate, 7 Disarm.
    pub com_obl_rc_act: i32,
    /// Hover thrust the position controller assumes (normalized). Defaults to the vehicle's
    /// true hover thrust (`vehicle.hover_thrust`) when not given.
    pub mpc_thr_hover: Option<f64>,
    /// Auto-disarm delay after landing, s.
    pub com_disarm_land: f64,
    /// Auto-disarm delay after arming without takeoff, s.
    pub com_disarm_prflt: f64,
    /// Takeoff climb rate, m/s.
    pub mpc_tko_speed: f64,
    /// Landing descent rate, m/s.
    pub mpc_land_speed: f64,
}

impl Default for Px4Params {
    fn default() -> Self {
        Px4Params {
            mis_takeoff_alt: 2.5,
            com_of_loss_t: 1.0,
            com_obl_rc_act: 0,
            mpc_thr_hover: None,
            com_disarm_land: 2.0,
            com_disarm_prflt: 10.0,
            mpc_tko_speed: 1.5,
            mpc_land_speed: 0.7,
        }
    }
}

/// Home position (GLOBAL_POSITION_INT / HOME_POSITION origin). PX4 SITL's default: Zurich.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Home {
    /// Latitude, deg.
    pub lat_deg: f64,
    /// Longitude, deg.
    pub lon_deg: f64,
    /// Altitude AMSL, m.
    pub alt_m: f64,
}

impl Default for Home {
    fn default() -> Self {
        Home {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 488.0,
        }
    }
}

/// Initial flight-stack state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum InitialMode {
    /// Hold (PX4's boot mode).
    #[default]
    AutoLoiter,
    /// Position mode.
    Posctl,
    /// Offboard (only useful with `armed = true` and a stream arriving at once; otherwise the
    /// offboard-loss failsafe fires after COM_OF_LOSS_T).
    Offboard,
}

/// The attitude model a simulator flies unless told otherwise: PX4 SITL's inner loop as identified
/// from outside (`scripts/px4_identify.py`, [`crate::quadrotor::Px4InnerLoop`]).
pub const REALISTIC_ATTITUDE: AttitudeModelKind = AttitudeModelKind::Px4;

/// `[sim.vehicle]` with `attitude` defaulting to [`REALISTIC_ATTITUDE`] (the rest of the table
/// defaults as [`QuadConfig`] does), so a config that leaves it out flies the realistic model.
fn vehicle_table<'de, D: Deserializer<'de>>(d: D) -> Result<QuadConfig, D::Error> {
    let mut t = toml::Table::deserialize(d)?;
    t.entry("attitude")
        .or_insert_with(|| toml::Value::String(REALISTIC_ATTITUDE.name().into()));
    toml::Value::Table(t)
        .try_into()
        .map_err(serde::de::Error::custom)
}

fn realistic_vehicle() -> QuadConfig {
    QuadConfig {
        attitude: REALISTIC_ATTITUDE,
        ..QuadConfig::default()
    }
}

/// Everything the simulated vehicle needs (no IO settings). [`SimConfig::default`] is a
/// realistic vehicle (the PX4-like attitude model, a light wind); [`SimConfig::ideal`] the
/// paper's idealisation (attitude reached instantly, no wind).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// MAVLink system id (MAV_SYS_ID).
    pub sysid: u8,
    /// MAVLink component id (MAV_COMP_ID).
    pub compid: u8,
    /// The airframe model.
    #[serde(default = "realistic_vehicle", deserialize_with = "vehicle_table")]
    pub vehicle: QuadConfig,
    /// Initial state (ENU).
    pub initial: InitialState,
    /// Start armed (useful with an airborne initial state).
    pub armed: bool,
    /// Initial mode.
    pub mode: InitialMode,
    /// Disturbance d(t).
    pub disturbance: Disturbance,
    /// Home position.
    pub home: Home,
    /// PX4 parameters.
    pub px4: Px4Params,
    /// The internal position controller's gains (PX4 MPC_* defaults).
    pub position_control: PosControlParams,
    /// Rate of the internal position controller, Hz (PX4 runs it at the estimator rate).
    pub position_control_rate_hz: f64,
    /// Telemetry rate overrides, message name → Hz (0 = off), e.g. `ATTITUDE = 50`.
    pub telemetry: BTreeMap<String, f64>,
    /// Emulated estimator resets (scheduled faults), in time order.
    pub estimator_resets: Vec<EstimatorReset>,
}

/// An emulated estimator reset (`[[sim.estimator_resets]]`): the position the vehicle
/// *reports* (LOCAL_POSITION_NED, ODOMETRY, GLOBAL_POSITION_INT) jumps by `shift` and stays
/// shifted; the true state (physics, truth log) does not move, as after an EKF reset to a
/// glitching GPS.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorReset {
    /// When: seconds after arming (the first arming).
    pub after_arm_s: f64,
    /// The jump of the reported position, m, ENU.
    pub shift: [f64; 3],
    /// ODOMETRY's `reset_counter` is incremented with it (as PX4's EKF2 does); `false`: the
    /// jump alone, as an autopilot that streams only LOCAL_POSITION_NED shows it.
    #[serde(default = "yes")]
    pub counter: bool,
}

fn yes() -> bool {
    true
}

impl Default for SimConfig {
    /// A realistic vehicle: [`REALISTIC_ATTITUDE`], [`Disturbance::light_wind`].
    fn default() -> Self {
        SimConfig {
            vehicle: realistic_vehicle(),
            disturbance: Disturbance::light_wind(),
            ..SimConfig::ideal()
        }
    }
}

impl SimConfig {
    /// The paper's idealisation: the commanded attitude is reached at once, no disturbance.
    pub fn ideal() -> Self {
        SimConfig {
            sysid: 1,
            compid: 1,
            vehicle: QuadConfig::default(),
            initial: InitialState::default(),
            armed: false,
            mode: InitialMode::AutoLoiter,
            disturbance: Disturbance::None,
            home: Home::default(),
            px4: Px4Params::default(),
            position_control: PosControlParams::default(),
            position_control_rate_hz: 250.0,
            telemetry: BTreeMap::new(),
            estimator_resets: Vec::new(),
        }
    }

    /// The paper's Section IV.A scenario as a running vehicle: Table 1 airframe and wind,
    /// ideal attitude, airborne at p(0) = [−5, 3, 2] m ENU at rest, armed, holding in POSCTL —
    /// ready for a client to stream setpoints and switch to OFFBOARD.
    pub fn paper() -> Self {
        let mut c = SimConfig {
            disturbance: Disturbance::Table1,
            armed: true,
            mode: InitialMode::Posctl,
            ..SimConfig::ideal()
        };
        c.initial.position = [-5.0, 3.0, 2.0];
        c
    }

    /// Parses a TOML document; errors name the offending key.
    pub fn from_toml(text: &str) -> Result<Self, SimError> {
        let cfg: SimConfig = toml::from_str(text).map_err(|e| SimError::Toml(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks values that serde can't. Errors carry the key's path inside this table
    /// (`vehicle.tau …`, `position_control.xy_p …`).
    pub fn validate(&self) -> Result<(), SimError> {
        self.vehicle.validate()?;
        self.position_control.validate()?;
        self.disturbance.validate()?;
        let i = &self.initial;
        if !(i.position.iter().chain(&i.velocity).all(|x| x.is_finite()) && i.yaw.is_finite()) {
            return Err(SimError::invalid(
                "initial",
                "position, velocity and yaw must be finite",
            ));
        }
        if self.sysid == 0 {
            return Err(SimError::invalid("sysid", "must be 1..=255"));
        }
        let p = &self.px4;
        if !(p.com_of_loss_t.is_finite() && (0.0..=60.0).contains(&p.com_of_loss_t)) {
            return Err(SimError::invalid(
                "px4.COM_OF_LOSS_T",
                format!("must be in 0..60 s, got {}", p.com_of_loss_t),
            ));
        }
        if !(0..=7).contains(&p.com_obl_rc_act) {
            return Err(SimError::invalid(
                "px4.COM_OBL_RC_ACT",
                format!("must be 0..7, got {}", p.com_obl_rc_act),
            ));
        }
        if let Some(h) = p.mpc_thr_hover
            && !(h > 0.0 && h <= 1.0)
        {
            return Err(SimError::invalid(
                "px4.MPC_THR_HOVER",
                format!("must be in (0, 1], got {h}"),
            ));
        }
        if !(self.position_control_rate_hz >= 10.0 && self.position_control_rate_hz <= 1000.0) {
            return Err(SimError::invalid(
                "position_control_rate_hz",
                "must be in 10..1000",
            ));
        }
        let mut last = 0.0;
        for (k, r) in self.estimator_resets.iter().enumerate() {
            let key = format!("estimator_resets[{k}]");
            if !(r.after_arm_s.is_finite() && r.after_arm_s >= last) {
                return Err(SimError::invalid(
                    format!("{key}.after_arm_s"),
                    format!(
                        "must be finite, >= 0 and in time order, got {}",
                        r.after_arm_s
                    ),
                ));
            }
            last = r.after_arm_s;
            if !r.shift.iter().all(|x| x.is_finite()) {
                return Err(SimError::invalid(format!("{key}.shift"), "must be finite"));
            }
        }
        for (name, hz) in &self.telemetry {
            if crate::streams::stream_id(name).is_none() {
                return Err(SimError::invalid(
                    format!("telemetry.{name}:"),
                    format!(
                        "not a streamed message (expected one of {})",
                        crate::streams::STREAMS.map(|s| s.1).join(", ")
                    ),
                ));
            }
            if !(hz.is_finite() && *hz >= 0.0) {
                return Err(SimError::invalid(
                    format!("telemetry.{name}"),
                    "must be >= 0 Hz",
                ));
            }
        }
        Ok(())
    }
}

/// The `[server]` table of a config file (the UDP shell's settings).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerSection {
    /// Local UDP address (PX4 SITL: 127.0.0.1:14580).
    pub bind: SocketAddr,
    /// Telemetry destination from the start (PX4 SITL: 127.0.0.1:14540).
    pub peer: SocketAddr,
    /// Sim clock speed relative to the wall clock.
    pub speed: f64,
    /// Truth-log CSV path.
    pub log: Option<PathBuf>,
    /// Truth-log rows per sim second.
    pub log_rate_hz: f64,
}

impl Default for ServerSection {
    fn default() -> Self {
        ServerSection {
            bind: SocketAddr::from(([127, 0, 0, 1], 14580)),
            peer: SocketAddr::from(([127, 0, 0, 1], 14540)),
            speed: 1.0,
            log: None,
            log_rate_hz: 50.0,
        }
    }
}

/// A whole config file (`configs/sim.toml`): `[server]` and `[sim]` with its sub-tables.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FileConfig {
    /// The UDP shell.
    pub server: ServerSection,
    /// The vehicle.
    pub sim: SimConfig,
}

impl FileConfig {
    /// Parses and validates a TOML document; errors name the offending key.
    pub fn parse(text: &str) -> Result<Self, SimError> {
        let cfg: FileConfig = toml::from_str(text).map_err(|e| SimError::Toml(e.to_string()))?;
        cfg.sim.validate().map_err(|e| e.within("sim"))?;
        if !(cfg.server.speed.is_finite() && cfg.server.speed > 0.0) {
            return Err(SimError::invalid(
                "server.speed",
                format!("must be > 0, got {}", cfg.server.speed),
            ));
        }
        if !(cfg.server.log_rate_hz.is_finite() && cfg.server.log_rate_hz > 0.0) {
            return Err(SimError::invalid("server.log_rate_hz", "must be > 0"));
        }
        Ok(cfg)
    }

    /// [`FileConfig::parse`] with the error as text (kept for callers that match on the
    /// message).
    pub fn from_toml(text: &str) -> Result<Self, String> {
        Self::parse(text).map_err(|e| e.to_string())
    }

    /// Reads and parses a config file; errors name the file (and the key).
    pub fn load(path: &std::path::Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::File {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text).map_err(|e| SimError::File {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every message the vehicle, position-control and disturbance checks can give, byte for
    /// byte, with the key path a config file sees (`sim.` + table + field).
    const FILE_MESSAGES: &[(&str, &str)] = &[
        (
            "[sim.position_control]\nxy_p = -1.0",
            "sim.position_control.xy_p must be > 0, got -1",
        ),
        (
            "[sim.position_control]\nz_vel_i = -0.1",
            "sim.position_control.z_vel_i must be >= 0, got -0.1",
        ),
        (
            "[sim.position_control]\ntilt_max_deg = 120.0",
            "sim.position_control.tilt_max_deg must be in (0, 90) deg, got 120",
        ),
        (
            "[sim.position_control]\nthr_min = 0.9\nthr_max = 0.5",
            "sim.position_control.thr_min and thr_max must satisfy 0 <= thr_min < thr_max <= 1, \
             got 0.9 and 0.5",
        ),
        (
            "[sim.disturbance]\nkind = \"constant\"\nforce = [nan, 0.0, 0.0]",
            "sim.disturbance.force must be finite, got [NaN, 0.0, 0.0]",
        ),
        (
            "[sim.disturbance]\nkind = \"gusts\"\nseed = 1\nrms = 1.0\nmax_freq_hz = 0.01",
            "sim.disturbance.max_freq_hz must be > 0.05 Hz (the lowest gust component), got 0.01",
        ),
        (
            "[sim.disturbance]\nkind = \"gusts\"\nseed = 1\nrms = -1.0\nmax_freq_hz = 1.0",
            "sim.disturbance.rms must be >= 0 N, got -1",
        ),
        (
            "[sim.disturbance]\nkind = \"gusts\"\nseed = 1\nrms = 1.0\nmax_freq_hz = 1.0\n\
             mean = [0.0, inf, 0.0]",
            "sim.disturbance.mean must be finite, got [0.0, inf, 0.0]",
        ),
        (
            "[sim.vehicle]\ntau = 0.0",
            "sim.vehicle.tau must be > 0 s, got 0",
        ),
        (
            "[sim.vehicle]\nhover_thrust = 1.5",
            "sim.vehicle.hover_thrust must be in (0, 1], got 1.5",
        ),
        (
            "[sim.vehicle]\ndt = 0.1",
            "sim.vehicle.dt must be in (0, 0.02] s, got 0.1",
        ),
        (
            "[sim.vehicle.params]\nmass = -1.0",
            "sim.vehicle.params.mass must be > 0 kg, got -1",
        ),
        (
            "[sim.vehicle.params]\ngravity = 0.0",
            "sim.vehicle.params.gravity must be > 0 m/s², got 0",
        ),
        (
            "[sim.vehicle.params]\ndrag = [-1.0, 0.0, 0.0]",
            "sim.vehicle.params.drag must be >= 0 on every axis, got [-1.0, 0.0, 0.0]",
        ),
        (
            "[sim.vehicle.px4]\nwn = 0.0",
            "sim.vehicle.px4.wn and px4.zeta must be > 0, got 0 and 1.01",
        ),
        (
            "[sim.vehicle.px4]\ndelay_s = 2.0",
            "sim.vehicle.px4.delay_s must be in [0, 1] s, got 2",
        ),
        (
            "[sim.vehicle.px4]\nthrust_tau_s = -0.5",
            "sim.vehicle.px4.thrust_tau_s must be in [0, 1] s, got -0.5",
        ),
        (
            "[sim.vehicle.fast_pd]\natt_kd = [1.0, 0.0, 1.0]",
            "sim.vehicle.fast_pd.att_kp and att_kd must be > 0 on every axis",
        ),
        (
            "[sim.vehicle.fast_pd]\nmotor_tau_s = 1.5",
            "sim.vehicle.fast_pd.motor_tau_s must be in [0, 1] s, got 1.5",
        ),
        (
            "[sim.vehicle.rigid_body]\nrate_p = [1.0, 1.0, 0.0]",
            "sim.vehicle.rigid_body.inertia, att_p, rate_max and rate_p must be > 0 on every axis",
        ),
        (
            "[sim.vehicle.rigid_body]\nrate_i_limit = -1.0",
            "sim.vehicle.rigid_body.arm_length and yaw_moment_coeff must be > 0, \
             rate_i_limit >= 0",
        ),
        ("[sim]\nsysid = 0", "sim.sysid must be 1..=255"),
        ("[server]\nspeed = 0.0", "server.speed must be > 0, got 0"),
    ];

    #[test]
    fn file_config_messages_name_the_full_key_path() {
        for (toml, want) in FILE_MESSAGES {
            assert_eq!(FileConfig::from_toml(toml).unwrap_err(), *want, "{toml:?}");
        }
    }

    #[test]
    fn sim_config_messages_name_the_key_inside_the_table() {
        for (toml, want) in FILE_MESSAGES {
            let Some(toml) = toml.strip_prefix("[sim.") else {
                continue;
            };
            let want = want.strip_prefix("sim.").unwrap();
            let e = SimConfig::from_toml(&format!("[{toml}")).unwrap_err();
            assert_eq!(e.to_string(), want, "{toml:?}");
        }
    }

    #[test]
    fn load_names_the_file_then_the_key() {
        let path = std::env::temp_dir().join(format!("adp-sim-bad-{}.toml", std::process::id()));
        std::fs::write(&path, "[sim.vehicle]\ntau = 0.0\n").unwrap();
        let e = FileConfig::load(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(
            e,
            format!("{}: sim.vehicle.tau must be > 0 s, got 0", path.display())
        );
    }
}

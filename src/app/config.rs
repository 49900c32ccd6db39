//! Daemon configuration in two forms: [`RawConfig`] as written (`configs/bridge.toml`, serde,
//! unknown keys rejected, every key optional with the defaults below, then CLI overrides), and
//! [`Config`], the only form the daemon runs on, made once by `Config::try_from(raw)`: every
//! range checked, the trajectory named or its waypoint file parsed, the plan checked against the
//! geofence where it does not depend on the start, the flight-log path writable, the signing key
//! read. So no input error can surface after the first command is sent.
//!
//! Durations are **vehicle time**. The daemon divides every wall-clock timeout by
//! `time_scale` (the vehicle clock's rate relative to the wall clock: 1 for a real vehicle or
//! SITL in real time, N for `adp-sim --speed N`), so the same config works at any sim speed.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use super::trajectory::TrajectorySpec;
use crate::control::{AllocationLimits, ControllerConfig, flight};
use crate::link::signing::SigningKey;
use crate::link::{Profile, budget};
use crate::offline::flightlog::FlightLog;

/// What to do at the end of the trajectory, or on Ctrl-C / SIGTERM in flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum EndAction {
    /// Command the autopilot to land (PX4 NAV_LAND → AUTO_LAND), wait for landed + disarmed.
    #[default]
    Land,
    /// Command the autopilot's position hold (PX4 AUTO_LOITER) and leave it flying.
    Hold,
}

/// When `adp-bridge serve` flies the mission (`adp-bridge fly` always flies at once: running it
/// is the trigger).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StartMode {
    /// Idle (never arm) until a trigger: SIGUSR1, or COMMAND_LONG MAV_CMD_MISSION_START
    /// addressed to the bridge (its sysid, compid 191); back to idle after each mission.
    #[default]
    OnCommand,
    /// Fly once as soon as the autopilot is first ready after the service starts, then idle
    /// for triggers as `on_command` does.
    AtBoot,
}

/// How control steps are triggered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StepTrigger {
    /// One step per fresh LOCAL_POSITION_NED, dt from its `time_boot_ms` (default).
    #[default]
    OnPosition,
    /// Steps at `control.rate_hz` on the latest (non-stale) state.
    FixedRate,
}

/// How telemetry rates are asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RateRequest {
    /// SET_MESSAGE_INTERVAL per message (the MAVLink way); ArduPilot's stream groups where it
    /// is refused.
    #[default]
    MessageInterval,
    /// ArduPilot only: its stream groups (REQUEST_DATA_STREAM, what the MAVx_ rate parameters
    /// set) and nothing else, e.g. on a link whose rates a GCS manages. The attitude then
    /// comes from ATTITUDE (Euler), the landed state from HEARTBEAT.system_status.
    StreamGroups,
}

/// Link and timing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// LOCAL_POSITION_NED / ATTITUDE_QUATERNION rate requested with SET_MESSAGE_INTERVAL (Hz).
    pub telemetry_rate_hz: f64,
    /// `message_interval` (default) or `stream_groups` (ArduPilot only).
    pub rate_request: RateRequest,
    /// `true`: a refused or unanswered rate request for the position or the attitude ends the
    /// flight. `false` (default): ArduPilot is asked for the stream group instead
    /// (REQUEST_DATA_STREAM), PX4 keeps its default rates; either way the position rate is
    /// measured before OFFBOARD and too slow a stream is refused.
    pub require_rate_ack: bool,
    /// How long to wait for the vehicle to be ready to arm (s): ArduPilot's EKF using an
    /// absolute position (≈ 40 s after a SITL boot), a position stream, the pre-arm checks.
    pub ready_timeout_s: f64,
    /// TCP / serial: when the link dies, open it again (backoff 0.5 s doubling to 8 s, for up
    /// to `connect_timeout_s`): before take-off the pre-flight starts over; in flight it is a
    /// heartbeat loss (controller stopped, the shutdown action once the vehicle is back).
    /// `false`: a dead link ends the run at once, named.
    pub reconnect: bool,
    /// No fresh position for this long (ms) → stop the controller and command hold.
    pub stale_telemetry_ms: f64,
    /// No autopilot HEARTBEAT for this long (ms) → link lost.
    pub heartbeat_timeout_ms: f64,
    /// How long to wait for the first HEARTBEAT, or for it to come back after a loss (s).
    pub connect_timeout_s: f64,
    /// Without `target_sysid`: listen this long (s) after the first autopilot HEARTBEAT before
    /// locking onto the one autopilot heard (at least twice); several → refuse, naming them
    /// (`link::discovery`).
    pub discovery_s: f64,
    /// Per-attempt wait for a COMMAND_ACK / PARAM_VALUE / mode or arming confirmation (ms).
    pub command_timeout_ms: f64,
    /// Attempts per command before the flight is aborted.
    pub command_retries: u32,
    /// Setpoint stream before requesting OFFBOARD (s); PX4 wants > 1 s.
    pub setpoint_warmup_s: f64,
    /// Clamp of the step period taken from vehicle timestamps (ms), PX4-style.
    pub dt_min_ms: f64,
    /// Upper clamp (ms); also capped by `controller.dt_max`. 100: a 10 Hz position link steps
    /// at its own period.
    pub dt_max_ms: f64,
    /// Our system id; default: the vehicle's (a companion on the same system), compid 191.
    pub our_sysid: Option<u8>,
    /// MAVLink 2 signing key file (64 hex characters); default: `$ADP_MAVLINK_SIGNING_KEY`
    /// if set, else no signing. See `link::signing` (fails closed on a bad key).
    pub signing_key_file: Option<PathBuf>,
    /// Drop unsigned input (the vehicle must sign); requires a key.
    pub require_signing: bool,
    /// The link's capacity each way (bytes/s) for the link budget (`link::budget`); default:
    /// a serial link's baud ÷ 10, UDP and TCP unlimited (set it for a radio behind them).
    pub bytes_per_s: Option<f64>,
    /// Share of a limited link's capacity the budget keeps free, in [0, 0.9).
    pub budget_margin: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            telemetry_rate_hz: flight::DEFAULT_TELEMETRY_RATE_HZ,
            rate_request: RateRequest::MessageInterval,
            require_rate_ack: false,
            ready_timeout_s: 120.0,
            reconnect: false,
            stale_telemetry_ms: 200.0,
            heartbeat_timeout_ms: 3000.0,
            connect_timeout_s: 30.0,
            discovery_s: 1.5,
            command_timeout_ms: 1000.0,
            command_retries: 5,
            setpoint_warmup_s: 1.2,
            dt_min_ms: 0.5,
            dt_max_ms: 100.0,
            our_sysid: None,
            signing_key_file: None,
            require_signing: false,
            bytes_per_s: None,
            budget_margin: 0.2,
        }
    }
}

/// Vehicle model used by the allocation and the thrust normalization.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Mass (kg).
    pub mass_kg: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Normalized hover thrust (0..1); omit to read MPC_THR_HOVER (PX4) / MOT_THST_HOVER
    /// (ArduPilot) from the vehicle, falling back to `hover_thrust_fallback`.
    pub hover_thrust: Option<f64>,
    /// Used when the parameter cannot be read.
    pub hover_thrust_fallback: f64,
    /// Tilt limit (deg); the bridge flies with the smaller of it and the vehicle's own
    /// (PX4 MPC_TILTMAX_AIR, default 45°; ArduPilot ANGLE_MAX, default 30°).
    pub max_tilt_deg: f64,
    /// Collective thrust limits (N); the upper one is also capped by full scale m·g/hover.
    pub min_thrust_n: f64,
    /// Upper limit (N); omit for full scale.
    pub max_thrust_n: Option<f64>,
    /// Time constant of the motors' response to a thrust command (s): the observer is told
    /// the thrust through this first-order lag (`control::inner_loop`). PX4 SIH: 0.05
    /// (`configs/px4-sih-identified.json`).
    pub thrust_tau_s: f64,
    /// Effective lag of the autopilot's attitude loop (s): dead time + 2ζ/ω_n of its step
    /// response. Used to bound the observer's bandwidth when it has to be told the commanded
    /// attitude (`control.observer_input = "command"`), and the feed-forward lead
    /// (`control.lead_s`). PX4 SIH: 2ζ/ω_n = 0.20 (`configs/px4-sih-identified.json`).
    pub attitude_lag_s: f64,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            mass_kg: flight::DEFAULT_MASS_KG,
            gravity: flight::DEFAULT_GRAVITY,
            hover_thrust: None,
            hover_thrust_fallback: 0.5,
            max_tilt_deg: 45.0,
            min_thrust_n: 0.0,
            max_thrust_n: None,
            thrust_tau_s: flight::DEFAULT_THRUST_TAU_S,
            attitude_lag_s: flight::DEFAULT_ATTITUDE_LAG_S,
        }
    }
}

/// ArduPilot specifics.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArdupilotConfig {
    /// Set GUID_OPTIONS bit 3 (SET_ATTITUDE_TARGET thrust as thrust) with PARAM_SET when it is
    /// missing, and check the vehicle's echo (`--set-guid-options`); `false` (default): refuse
    /// to fly without it, saying how to set it.
    pub set_guid_options: bool,
}

/// The mission.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionConfig {
    /// `paper`, `hover`, `circle`, `figure8`, or a waypoint file (CSV `x,y,z[,t]` or TOML).
    pub trajectory: String,
    /// Altitude of `paper`/`hover`/`circle`/`figure8` (m, ENU z above the start).
    pub altitude: f64,
    /// Length of the trajectory part (s); default: the trajectory's own, else 20 s.
    pub duration_s: Option<f64>,
    /// Climb from the ground to the trajectory's start (s).
    pub climb_s: f64,
    /// Smooth stop and hover on our controller at the end, before `end` (s).
    pub hold_s: f64,
    /// End of mission: `land` or `hold`.
    pub end: EndAction,
    /// Ctrl-C / SIGTERM in flight: `land` or `hold`.
    pub on_shutdown: EndAction,
    /// Landing (touchdown + disarm) must finish within this (s).
    pub land_timeout_s: f64,
    /// Stale telemetry in flight stops the controller and commands HOLD; if fresh telemetry
    /// comes back within this (s) the flight resumes: OFFBOARD again, the plan rejoined from
    /// where the vehicle holds. Else the end action (`end`), as soon as the link allows. 0 =
    /// never resume.
    pub resume_within_s: f64,
    /// After a hand-over (the vehicle left the bridge's mode in flight: the autopilot's
    /// failsafe, a pilot, a ground station), keep watching it — nothing commanded — until it
    /// disarms, or this long (vehicle s): the summary's last line is then its real final
    /// state. 0 = do not watch.
    pub handover_watch_s: f64,
    /// Length of the transfer back onto the plan after a gap (s).
    pub rejoin_s: f64,
    /// Resumes allowed per flight; the next gap ends it with the end action.
    pub max_resumes: u32,
    /// Heading: omit to keep the heading at take-off; else rad, ENU (from East, CCW).
    pub yaw_enu: Option<f64>,
    /// `circle` radius (m) and period (s).
    pub circle_radius: f64,
    /// `circle` period (s).
    pub circle_period: f64,
    /// `figure8` half-extents (m) and period (s).
    pub figure8_ax: f64,
    /// `figure8` y half-extent (m).
    pub figure8_ay: f64,
    /// `figure8` period (s).
    pub figure8_period: f64,
    /// Mean speed between waypoints without times (m/s).
    pub waypoint_speed: f64,
    /// An already armed vehicle (e.g. holding in its offboard-loss failsafe after a bridge
    /// restart): `false` (default) refuses it; `true` takes it over — streams the
    /// controller's own setpoints from where the vehicle is (never the zero-thrust
    /// proof-of-life stream), switches to OFFBOARD without re-arming, then flies the plan
    /// from the current position.
    pub takeover_armed: bool,
    /// `adp-bridge serve` only: `on_command` (default: idle until SIGUSR1 or
    /// MAV_CMD_MISSION_START) or `at_boot` (fly once when the autopilot is first ready).
    pub start: StartMode,
}

impl Default for MissionConfig {
    fn default() -> Self {
        MissionConfig {
            trajectory: "paper".into(),
            altitude: 9.0,
            duration_s: None,
            climb_s: 8.0,
            hold_s: 3.0,
            end: EndAction::Land,
            on_shutdown: EndAction::Land,
            land_timeout_s: 60.0,
            resume_within_s: 10.0,
            handover_watch_s: 300.0,
            rejoin_s: 3.0,
            max_resumes: 3,
            yaw_enu: None,
            circle_radius: 3.0,
            circle_period: 20.0,
            figure8_ax: 4.0,
            figure8_ay: 2.0,
            figure8_period: 20.0,
            waypoint_speed: 1.0,
            takeover_armed: false,
            start: StartMode::OnCommand,
        }
    }
}

/// Geofence box (ENU, m, relative to the local origin). Breach → hold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Geofence {
    /// Check it.
    pub enabled: bool,
    /// Lower corner `[x, y, z]` (ENU).
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Default for Geofence {
    fn default() -> Self {
        Geofence {
            enabled: true,
            min: [-40.0, -40.0, -2.0],
            max: [40.0, 40.0, 30.0],
        }
    }
}

impl Geofence {
    /// Inside (or disabled)?
    pub fn contains(&self, p: &[f64; 3]) -> bool {
        !self.enabled || (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

pub use crate::control::ObserverInput;
pub use crate::control::guard::GuardConfig;

/// Control loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// `on_position` (default) or `fixed_rate`.
    pub trigger: StepTrigger,
    /// Rate for `fixed_rate` (Hz).
    pub rate_hz: f64,
    /// What the observer is told was applied: `measured` (default) or `command`.
    pub observer_input: ObserverInput,
    /// Lead through the inner loop (s): the command is `u + τ u̇` so the applied acceleration
    /// follows the law despite the autopilot's attitude lag (`control::LeadCompensation`),
    /// horizontally; the vertical axis leads by the motors' lag (identified, or
    /// `vehicle.thrust_tau_s`). Default `vehicle.attitude_lag_s`; 0 = off (both).
    pub lead_s: Option<f64>,
    /// Compensate the link's delay: the law acts on the state predicted over the round trip
    /// (`control::delay`), measured with TIMESYNC unless `delay_ms` is given.
    pub compensate_delay: bool,
    /// A fixed round trip (ms) to compensate instead of the measured one.
    pub delay_ms: Option<f64>,
    /// Identify the inner loop in flight (`control::delay::LagEstimator`): the attitude loop's
    /// lag (commanded vs measured attitude) for the delay prediction, the motors' lag
    /// (commanded collective vs measured vertical acceleration) for the observer and the
    /// prediction; false: `vehicle.attitude_lag_s` and `vehicle.thrust_tau_s` as given.
    pub identify_lag: bool,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            trigger: StepTrigger::OnPosition,
            rate_hz: 50.0,
            observer_input: ObserverInput::Measured,
            lead_s: None,
            compensate_delay: true,
            delay_ms: None,
            identify_lag: true,
        }
    }
}

/// Everything `adp-bridge fly` needs, as written (file, defaults, flags): nothing checked yet.
/// The daemon takes a [`Config`] (`Config::try_from(raw)`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawConfig {
    /// Connection address (rust-mavlink or MAVSDK style).
    pub connect: String,
    /// `px4` or `ardupilot`.
    pub profile: Profile,
    /// Talk only to this system id; default: the one autopilot heard during discovery
    /// (`link.discovery_s`; several → refused).
    pub target_sysid: Option<u8>,
    /// Vehicle clock rate ÷ wall clock rate (sim `--speed`), scales every wall timeout.
    pub time_scale: f64,
    /// Flight log CSV path.
    pub log: Option<PathBuf>,
    /// Start the IRL critic from this snapshot (JSON, `adp-bridge-irl/2`, or `/1` upgraded; from `critic_out`),
    /// read and checked before anything is sent (`--critic-in`; `super::critic_file`).
    pub critic_in: Option<PathBuf>,
    /// At the end of the flight, write the IRL critic's snapshot here (atomically; `--critic-out`).
    pub critic_out: Option<PathBuf>,
    /// Link and timing.
    pub link: LinkConfig,
    /// Vehicle model.
    pub vehicle: VehicleConfig,
    /// ArduPilot specifics.
    pub ardupilot: ArdupilotConfig,
    /// Mission.
    pub mission: MissionConfig,
    /// Geofence.
    pub geofence: Geofence,
    /// Control loop trigger.
    pub control: ControlConfig,
    /// The composite controller (ESO + DR + ADP); default: the paper's ADP1.
    pub controller: ControllerConfig,
    /// The in-flight stability guard's thresholds (`control::guard`).
    pub guard: GuardConfig,
}

impl Default for RawConfig {
    fn default() -> Self {
        RawConfig {
            connect: crate::link::address::DEFAULT_ADDRESS.into(),
            profile: Profile::Px4,
            target_sysid: None,
            time_scale: 1.0,
            log: None,
            critic_in: None,
            critic_out: None,
            link: LinkConfig::default(),
            vehicle: VehicleConfig::default(),
            ardupilot: ArdupilotConfig::default(),
            mission: MissionConfig::default(),
            geofence: Geofence::default(),
            control: ControlConfig::default(),
            controller: ControllerConfig::flight(),
            guard: GuardConfig::default(),
        }
    }
}

fn pos(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        bail!("config `{name}` must be finite and > 0, got {v}")
    }
}

impl RawConfig {
    /// Parse TOML text.
    pub fn from_toml(text: &str) -> Result<Self> {
        toml::from_str(text).context("parsing the bridge config")
    }

    /// Read a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        Self::from_toml(&text).with_context(|| format!("in {}", path.display()))
    }
}

/// A checked configuration: made only by `Config::try_from(RawConfig)` (see the module docs),
/// the one form `app::run` takes. The sections are the raw ones, every value checked; the
/// trajectory and the signing key are parsed. Its fields repeat [`RawConfig`]'s on purpose
/// (deliberate duplication: a type of its own is what makes "checked" a fact the compiler
/// keeps; `non_exhaustive` stops any construction outside this crate).
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct Config {
    /// Connection address (as given; it normalizes).
    pub connect: String,
    /// `px4` or `ardupilot`.
    pub profile: Profile,
    /// Talk only to this system id; default: the one autopilot heard during discovery
    /// (`link.discovery_s`; several → refused).
    pub target_sysid: Option<u8>,
    /// Vehicle clock rate ÷ wall clock rate (sim `--speed`), scales every wall timeout.
    pub time_scale: f64,
    /// Flight log CSV path (checked writable).
    pub log: Option<PathBuf>,
    /// `critic_in`, read and checked against `controller` (format, cost, P positive definite).
    pub critic_in: Option<super::critic_file::Loaded>,
    /// `critic_out` (checked writable, for an IRL critic that learns).
    pub critic_out: Option<PathBuf>,
    /// Link and timing.
    pub link: LinkConfig,
    /// Vehicle model.
    pub vehicle: VehicleConfig,
    /// ArduPilot specifics.
    pub ardupilot: ArdupilotConfig,
    /// Mission (`mission.trajectory` as written; parsed: [`Config::trajectory`]).
    pub mission: MissionConfig,
    /// Geofence.
    pub geofence: Geofence,
    /// Control loop trigger.
    pub control: ControlConfig,
    /// The composite controller.
    pub controller: ControllerConfig,
    /// The in-flight stability guard.
    pub guard: GuardConfig,
    /// `mission.trajectory`, parsed (a waypoint file read and checked).
    pub trajectory: TrajectorySpec,
    /// The MAVLink 2 signing key (`link.signing_key_file` or `$ADP_MAVLINK_SIGNING_KEY`), read.
    pub signing_key: Option<SigningKey>,
}

impl Config {
    /// The link budget ([`budget::plan`]): the capacity from the address or
    /// `link.bytes_per_s`, the configured rate as the ceiling, the slowest rate the
    /// stale-telemetry rule accepts as the floor ([`budget::min_position_hz`]), ODOMETRY on PX4
    /// (its reset counter), signing's bytes if on.
    pub fn link_plan(&self) -> Result<budget::Plan, budget::TooSlow> {
        let cap = budget::Capacity::of(&self.connect, self.link.bytes_per_s);
        let wanted = budget::Wanted {
            ceiling_hz: self.link.telemetry_rate_hz,
            min_hz: budget::min_position_hz(self.link.stale_telemetry_ms, self.link.dt_max_ms),
            fixed_setpoint_hz: (self.control.trigger == StepTrigger::FixedRate)
                .then_some(self.control.rate_hz),
            odometry: self.profile == Profile::Px4,
            signed: self.signing_key.is_some(),
            margin: self.link.budget_margin,
        };
        budget::plan(&cap, &wanted)
    }
}

impl TryFrom<RawConfig> for Config {
    type Error = anyhow::Error;

    /// Check ranges and consistency section by section (errors name the key), parse the
    /// trajectory, check the log path and read the signing key. (The plan against the geofence
    /// is the mission's check: `mission::check_config_plan`.)
    fn try_from(raw: RawConfig) -> Result<Self> {
        crate::link::address::normalize(&raw.connect)?;
        pos("time_scale", raw.time_scale)?;
        check_link(&raw.link, raw.profile, raw.controller.dt_max)?;
        let v = &raw.vehicle;
        check_vehicle(v)?;
        let m = &raw.mission;
        check_mission(m)?;
        check_geofence(&raw.geofence)?;
        check_control(&raw.control)?;
        raw.controller.validate().context("config `controller`")?;
        raw.guard.validate().context("config `guard`")?;
        let trajectory = TrajectorySpec::parse(&m.trajectory, m.waypoint_speed)
            .context("config `mission.trajectory`")?;
        // The vehicle's limits are valid; the plan against the geofence is the mission's
        // check, on this checked config (`mission::check_config_plan`).
        limits(v, max_thrust_from_hover(v, v.hover_thrust)).context("config `vehicle`")?;
        if let Some(p) = &raw.log {
            FlightLog::check_writable(p).context("config `log`")?;
        }
        let critic_in = raw
            .critic_in
            .as_deref()
            .map(|p| super::critic_file::read(p, &raw.controller))
            .transpose()?;
        if let Some(p) = &raw.critic_out {
            super::critic_file::check_out(p, &raw.controller)?;
        }
        let signing_key = crate::link::signing::resolve(
            raw.link.signing_key_file.as_deref(),
            raw.link.require_signing,
        )
        .context("MAVLink signing")?;
        Ok(Config {
            connect: raw.connect,
            profile: raw.profile,
            target_sysid: raw.target_sysid,
            time_scale: raw.time_scale,
            log: raw.log,
            critic_in,
            critic_out: raw.critic_out,
            link: raw.link,
            vehicle: raw.vehicle,
            ardupilot: raw.ardupilot,
            mission: raw.mission,
            geofence: raw.geofence,
            control: raw.control,
            controller: raw.controller,
            guard: raw.guard,
            trajectory,
            signing_key,
        })
    }
}

/// `[link]`: rates, timeouts and steps in range and consistent with the profile and the controller's largest step.
fn check_link(l: &LinkConfig, profile: Profile, controller_dt_max: f64) -> Result<()> {
    pos("link.telemetry_rate_hz", l.telemetry_rate_hz)?;
    pos("link.stale_telemetry_ms", l.stale_telemetry_ms)?;
    pos("link.heartbeat_timeout_ms", l.heartbeat_timeout_ms)?;
    pos("link.connect_timeout_s", l.connect_timeout_s)?;
    pos("link.ready_timeout_s", l.ready_timeout_s)?;
    if l.rate_request == RateRequest::StreamGroups && profile != Profile::Ardupilot {
        bail!(
            "config `link.rate_request = \"stream_groups\"` is ArduPilot's (PX4 ignores REQUEST_DATA_STREAM): set profile = \"ardupilot\""
        );
    }
    pos("link.discovery_s", l.discovery_s)?;
    if l.discovery_s >= l.connect_timeout_s {
        bail!("config `link.discovery_s` must be < `link.connect_timeout_s`");
    }
    pos("link.command_timeout_ms", l.command_timeout_ms)?;
    pos("link.dt_min_ms", l.dt_min_ms)?;
    pos("link.dt_max_ms", l.dt_max_ms)?;
    if l.command_retries == 0 {
        bail!("config `link.command_retries` must be ≥ 1");
    }
    if l.dt_min_ms >= l.dt_max_ms {
        bail!("config `link.dt_min_ms` must be < `link.dt_max_ms`");
    }
    if l.setpoint_warmup_s < 1.0 {
        bail!("config `link.setpoint_warmup_s` must be ≥ 1 s (PX4 needs > 1 s of setpoints)");
    }
    if l.telemetry_rate_hz < 50.0 {
        bail!("config `link.telemetry_rate_hz` must be ≥ 50 Hz");
    }
    if let Some(b) = l.bytes_per_s
        && !(b.is_finite() && b > 0.0)
    {
        bail!("config `link.bytes_per_s` must be > 0 (or left out: unlimited), got {b}");
    }
    if !(l.budget_margin.is_finite() && (0.0..0.9).contains(&l.budget_margin)) {
        bail!(
            "config `link.budget_margin` must be in [0, 0.9), got {}",
            l.budget_margin
        );
    }
    // The observer's rule w0 · dt ≤ 1 is the controller's own (checked with it, below, for
    // every step up to `controller.dt_max`); here only: the nominal step is accepted.
    let dt_max = (l.dt_max_ms / 1000.0).min(controller_dt_max);
    if 1.0 / l.telemetry_rate_hz > dt_max {
        bail!(
            "config `link.telemetry_rate_hz` = {} Hz: its period is longer than the largest \
             step the loop takes ({:.0} ms, link.dt_max_ms / controller.dt_max)",
            l.telemetry_rate_hz,
            dt_max * 1e3
        );
    }
    Ok(())
}

/// `[vehicle]`: mass, thrust range and lags physical.
fn check_vehicle(v: &VehicleConfig) -> Result<()> {
    pos("vehicle.mass_kg", v.mass_kg)?;
    pos("vehicle.gravity", v.gravity)?;
    pos("vehicle.hover_thrust_fallback", v.hover_thrust_fallback)?;
    if v.hover_thrust_fallback >= 1.0 {
        bail!(
            "config `vehicle.hover_thrust_fallback` must be in (0, 1), got {}",
            v.hover_thrust_fallback
        );
    }
    if let Some(h) = v.hover_thrust
        && !(h > 0.0 && h < 1.0)
    {
        bail!("config `vehicle.hover_thrust` must be in (0, 1), got {h}");
    }
    if !(v.max_tilt_deg > 0.0 && v.max_tilt_deg < 90.0) {
        bail!("config `vehicle.max_tilt_deg` must be in (0, 90)");
    }
    let weight = v.mass_kg * v.gravity;
    if !(v.min_thrust_n.is_finite() && v.min_thrust_n >= 0.0 && v.min_thrust_n < weight) {
        bail!(
            "config `vehicle.min_thrust_n` must be in [0, m·g = {weight:.1} N), got {}",
            v.min_thrust_n
        );
    }
    if let Some(m) = v.max_thrust_n {
        pos("vehicle.max_thrust_n", m)?;
        if m <= weight {
            bail!(
                "config `vehicle.max_thrust_n` = {m} N cannot lift the vehicle: it must exceed m·g = {weight:.1} N"
            );
        }
    }
    if !(v.thrust_tau_s.is_finite() && (0.0..=1.0).contains(&v.thrust_tau_s)) {
        bail!("config `vehicle.thrust_tau_s` must be in [0, 1] s");
    }
    if !(v.attitude_lag_s.is_finite() && (0.0..=2.0).contains(&v.attitude_lag_s)) {
        bail!("config `vehicle.attitude_lag_s` must be in [0, 2] s");
    }
    Ok(())
}

/// `[mission]`: durations, altitudes and trajectory parameters in range.
fn check_mission(m: &MissionConfig) -> Result<()> {
    pos("mission.climb_s", m.climb_s)?;
    pos("mission.land_timeout_s", m.land_timeout_s)?;
    if !(m.resume_within_s.is_finite() && m.resume_within_s >= 0.0) {
        bail!(
            "config `mission.resume_within_s` must be finite and ≥ 0, got {}",
            m.resume_within_s
        );
    }
    if !(m.handover_watch_s.is_finite() && m.handover_watch_s >= 0.0) {
        bail!(
            "config `mission.handover_watch_s` must be finite and ≥ 0, got {}",
            m.handover_watch_s
        );
    }
    pos("mission.rejoin_s", m.rejoin_s)?;
    if let Some(d) = m.duration_s {
        pos("mission.duration_s", d)?;
    }
    if !(m.hold_s.is_finite() && m.hold_s >= 0.0) {
        bail!(
            "config `mission.hold_s` must be finite and ≥ 0, got {}",
            m.hold_s
        );
    }
    pos("mission.altitude", m.altitude)?;
    pos("mission.waypoint_speed", m.waypoint_speed)?;
    pos("mission.circle_radius", m.circle_radius)?;
    pos("mission.figure8_ax", m.figure8_ax)?;
    pos("mission.figure8_ay", m.figure8_ay)?;
    pos("mission.figure8_period", m.figure8_period)?;
    if !(m.circle_period.is_finite() && m.circle_period != 0.0) {
        bail!("config `mission.circle_period` must be finite and ≠ 0 (negative runs clockwise)");
    }
    if let Some(y) = m.yaw_enu
        && !y.is_finite()
    {
        bail!("config `mission.yaw_enu` must be finite");
    }
    Ok(())
}

/// `[geofence]`: a box with its minimum below its maximum on every axis.
fn check_geofence(g: &Geofence) -> Result<()> {
    if (0..3).any(|i| !(g.min[i].is_finite() && g.max[i].is_finite() && g.min[i] < g.max[i])) {
        bail!("config `geofence.min` must be below `geofence.max` on every axis");
    }
    Ok(())
}

/// `[control]`: the loop's rate, lead and fixed delay in range.
fn check_control(c: &ControlConfig) -> Result<()> {
    pos("control.rate_hz", c.rate_hz)?;
    if let Some(h) = c.lead_s
        && !(h.is_finite() && (0.0..=1.0).contains(&h))
    {
        bail!("config `control.lead_s` must be in [0, 1] s, got {h}");
    }
    if let Some(d) = c.delay_ms
        && !(d.is_finite() && (0.0..=1000.0 * crate::control::delay::MAX_DELAY_S).contains(&d))
    {
        bail!(
            "config `control.delay_ms` must be in [0, {:.0}] ms, got {d}",
            1000.0 * crate::control::delay::MAX_DELAY_S
        );
    }
    Ok(())
}

/// Full-scale thrust (N) for a hover thrust `hover` (else the configured fallback).
pub fn max_thrust_from_hover(v: &VehicleConfig, hover: Option<f64>) -> f64 {
    crate::link::frames::max_thrust_from_hover(
        v.mass_kg,
        v.gravity,
        hover.unwrap_or(v.hover_thrust_fallback),
    )
}

/// The allocation limits of `v` with full-scale thrust `full_scale_n`.
pub fn limits(
    v: &VehicleConfig,
    full_scale_n: f64,
) -> Result<AllocationLimits, crate::control::ControlError> {
    let l = AllocationLimits {
        mass: v.mass_kg,
        gravity: v.gravity,
        max_tilt_rad: v.max_tilt_deg.to_radians(),
        min_thrust_n: v.min_thrust_n,
        max_thrust_n: v.max_thrust_n.map_or(full_scale_n, |m| m.min(full_scale_n)),
    };
    l.validate()?;
    Ok(l)
}

impl Config {
    /// The lead through the inner loop (s): `control.lead_s`, default the attitude loop's lag.
    pub fn lead_s(&self) -> f64 {
        self.control.lead_s.unwrap_or(self.vehicle.attitude_lag_s)
    }

    /// How the link's delay is compensated, in words.
    pub fn compensation(&self) -> String {
        match (self.control.compensate_delay, self.control.delay_ms) {
            (false, _) => "off".into(),
            (true, Some(ms)) => format!("fixed round trip {ms:.0} ms (control.delay_ms)"),
            (true, None) => "the measured round trip".into(),
        }
    }

    /// A wall-clock duration for `secs` of vehicle time.
    pub fn wall(&self, secs: f64) -> std::time::Duration {
        std::time::Duration::from_secs_f64((secs / self.time_scale).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(raw: RawConfig) -> Result<Config> {
        Config::try_from(raw)
    }

    #[test]
    fn defaults_validate() {
        check(RawConfig::default()).unwrap();
    }

    #[test]
    fn shipped_config_parses_and_validates() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/bridge.toml");
        check(RawConfig::load(Path::new(path)).unwrap()).unwrap();
    }

    #[test]
    fn the_shipped_config_holds_exactly_the_defaults() {
        // configs/bridge.toml says "the values below are the defaults": keep it true.
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/bridge.toml");
        assert_eq!(
            RawConfig::load(Path::new(path)).unwrap(),
            RawConfig::default()
        );
    }

    #[test]
    fn every_scenario_parses_and_validates() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/scenarios");
        let mut n = 0;
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let c = RawConfig::load(&p).unwrap_or_else(|e| panic!("{}: {e:#}", p.display()));
                check(c).unwrap_or_else(|e| panic!("{}: {e:#}", p.display()));
                n += 1;
            }
        }
        assert!(n >= 5);
        // the waypoint scenario's file builds a trajectory
        let wp = Path::new(dir).join("square.csv");
        let w = super::super::trajectory::waypoints_file(&wp, 1.0, 0.0).unwrap();
        assert!(crate::control::Reference::duration(&w).unwrap() > 15.0);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_rejected() {
        assert!(RawConfig::from_toml("nonsense = 1").is_err());
        let mut c = RawConfig::default();
        c.link.setpoint_warmup_s = 0.5;
        assert!(check(c).is_err());
        let c = RawConfig {
            connect: "udp:1".into(),
            ..Default::default()
        };
        assert!(check(c).is_err());
        let c = RawConfig::from_toml("[vehicle]\nhover_thrust = 1.5").unwrap();
        assert!(check(c).is_err());
    }

    fn err(raw: RawConfig) -> String {
        format!("{:#}", check(raw).expect_err("must be rejected"))
    }

    #[test]
    fn an_unknown_trajectory_lists_the_valid_names() {
        let mut c = RawConfig::default();
        c.mission.trajectory = "spiral".into();
        let e = err(c);
        assert!(e.contains("`spiral`"), "{e}");
        assert!(e.contains("paper, hover, circle, figure8"), "{e}");
    }

    #[test]
    fn bad_waypoint_files_are_rejected_with_the_line() {
        let dir = std::env::temp_dir().join(format!("adp-cfg-wp-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (name, text, want) in [
            ("one.csv", "0,0,5\n", "at least 2 waypoints"),
            ("bad.csv", "0,0,5\n1,x,5\n", "line 2"),
            ("short.csv", "0,0,5\n1,1\n", "line 2"),
            ("bad.toml", "points = 3\n", "parsing"),
        ] {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            let mut c = RawConfig::default();
            c.mission.trajectory = p.display().to_string();
            let e = err(c);
            assert!(e.contains(want), "{name}: {e}");
        }
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn limits_log_and_key_are_checked() {
        let mut c = RawConfig::default();
        c.vehicle.max_thrust_n = Some(15.0); // below m·g = 19.6 N
        assert!(err(c).contains("max_thrust_n"));
        // (the plan against the geofence: `mission::tests`)
        let c = RawConfig {
            log: Some("/proc/adp-bridge-nope/flight.csv".into()),
            ..Default::default()
        };
        assert!(err(c).contains("log"));
        let mut c = RawConfig::default();
        c.link.signing_key_file = Some("/nonexistent/key.hex".into());
        assert!(err(c).contains("signing"));
    }

    #[test]
    fn wall_time_scales() {
        let c = check(RawConfig {
            time_scale: 4.0,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(c.wall(1.0), std::time::Duration::from_millis(250));
    }

    #[test]
    fn geofence_box() {
        let g = Geofence::default();
        assert!(g.contains(&[0.0, 0.0, 5.0]));
        assert!(!g.contains(&[0.0, 0.0, 50.0]));
    }
}

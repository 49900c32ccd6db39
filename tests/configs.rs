//! Every file in `configs/` goes through the real loaders (bridge: `RawConfig::load` +
//! `Config::try_from` + the mission plan it describes; sim: `FileConfig::from_toml`), and every invalid
//! config is rejected with a message that names the key and the reason.

use std::path::{Path, PathBuf};

use adp_bridge::app::mission::FlyPlan;
use adp_bridge::app::{Config, RawConfig, config};
use adp_bridge::control::Vec3;
use adp_sim::config::FileConfig;

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("dir entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            files(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn is_sim(p: &Path) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("sim"))
}

/// The plan a validated bridge config would fly, from the ground at the origin, heading north.
fn plan(cfg: &Config) -> anyhow::Result<FlyPlan> {
    let v = &cfg.vehicle;
    let full = config::max_thrust_from_hover(v, v.hover_thrust);
    let limits = config::limits(v, full).map_err(|e| anyhow::anyhow!("allocation limits: {e}"))?;
    FlyPlan::new(
        &cfg.mission,
        &cfg.trajectory,
        Vec3::zeros(),
        std::f64::consts::FRAC_PI_2,
        limits,
        full,
    )
}

/// Load and validate (the daemon's one step).
fn load(p: &Path) -> anyhow::Result<Config> {
    Config::try_from(RawConfig::load(p)?)
}

#[test]
fn every_file_in_configs_loads() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut all = Vec::new();
    files(&root.join("configs"), &mut all);
    let (mut bridge, mut sim, mut data) = (0, 0, 0);
    for p in &all {
        let name = p.strip_prefix(root).unwrap_or(p).display().to_string();
        match p.extension().and_then(|e| e.to_str()) {
            Some("toml") if is_sim(p) => {
                let text = std::fs::read_to_string(p).expect("read");
                FileConfig::from_toml(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
                sim += 1;
            }
            Some("toml") => {
                let cfg = load(p).unwrap_or_else(|e| panic!("{name}: {e:#}"));
                // The mission it describes must build (trajectory files resolve from the
                // package root, like `adp-bridge fly` run from the repository).
                plan(&cfg).unwrap_or_else(|e| panic!("{name}: mission: {e:#}"));
                bridge += 1;
            }
            // Waypoint files: loaded through a mission that names them.
            Some("csv") => {
                let mut raw = RawConfig::default();
                raw.mission.trajectory = p.display().to_string();
                let cfg = Config::try_from(raw).unwrap_or_else(|e| panic!("{name}: {e:#}"));
                plan(&cfg).unwrap_or_else(|e| panic!("{name}: {e:#}"));
                data += 1;
            }
            // Identified inner-loop models (scripts/px4_identify.py fit): the numbers the
            // bridge's and the sim's defaults come from.
            Some("json") => {
                let text = std::fs::read_to_string(p).expect("read");
                let v: serde_json::Value =
                    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
                for key in ["wn_rad_s", "zeta", "delay_s"] {
                    assert!(
                        v["attitude"][key].as_f64().is_some_and(f64::is_finite),
                        "{name}: attitude.{key}"
                    );
                }
                data += 1;
            }
            _ => panic!("{name}: unknown kind of file in configs/ (teach tests/configs.rs)"),
        }
    }
    println!(
        "configs/: {} files: {bridge} bridge configs, {sim} sim configs, {data} waypoint files",
        all.len()
    );
    assert!(bridge >= 1 && sim >= 1);
}

/// Bridge: `toml` is rejected (parse or validate) with a message containing every `needle`.
fn bridge_rejects(toml: &str, needles: &[&str]) -> String {
    let msg = match RawConfig::from_toml(toml).and_then(Config::try_from) {
        Err(e) => format!("{e:#}"),
        Ok(c) => match plan(&c) {
            Err(e) => format!("{e:#}"),
            Ok(_) => panic!("accepted: {toml:?}"),
        },
    };
    for n in needles {
        assert!(msg.contains(n), "{toml:?}: message {msg:?} lacks {n:?}");
    }
    msg
}

fn sim_rejects(toml: &str, needles: &[&str]) -> String {
    let msg = match FileConfig::from_toml(toml) {
        Err(e) => e,
        Ok(_) => panic!("sim accepted: {toml:?}"),
    };
    for n in needles {
        assert!(msg.contains(n), "{toml:?}: message {msg:?} lacks {n:?}");
    }
    msg
}

#[test]
fn invalid_bridge_configs_are_rejected_naming_key_and_reason() {
    let cases: &[(&str, &[&str])] = &[
        ("nonsense = 1", &["unknown field", "nonsense"]),
        ("[link]\nbogus = 1", &["unknown field", "bogus"]),
        (
            "[controller]\nkp = [-1.0, 1.0, 1.0]",
            &["controller", "kp", "> 0", "-1"],
        ),
        ("[controller]\nkv = [1.0, 0.0, 1.0]", &["kv", "> 0"]),
        ("[controller]\nw0 = -10.0", &["w0", "> 0"]),
        // w0 · dt too large for the ESO discretisation (100 Hz telemetry, dt_max 20 ms).
        ("[controller]\nw0 = 80.0", &["w0", "dt"]),
        ("[controller]\ndt_max = 0.2", &["w0", "dt_max", "<= 1"]),
        ("[controller.critic]\nc = -1.0", &["critic.c", "> 0"]),
        (
            "[controller.critic]\nbogus = 1.0",
            &["unknown field", "bogus"],
        ),
        ("[controller]\nkind = \"pid\"", &["unknown variant", "pid"]),
        (
            "[vehicle]\nmax_tilt_deg = 95.0",
            &["vehicle.max_tilt_deg", "(0, 90)"],
        ),
        ("[vehicle]\nmax_tilt_deg = 0.0", &["vehicle.max_tilt_deg"]),
        ("[vehicle]\nmass_kg = -2.0", &["vehicle.mass_kg", "> 0"]),
        ("[vehicle]\nmass_kg = nan", &["vehicle.mass_kg", "finite"]),
        (
            "[vehicle]\nhover_thrust = 1.5",
            &["vehicle.hover_thrust", "(0, 1)"],
        ),
        (
            "[vehicle]\nmax_thrust_n = -5.0",
            &["vehicle.max_thrust_n", "> 0"],
        ),
        (
            "[link]\nstale_telemetry_ms = 0.0",
            &["link.stale_telemetry_ms", "> 0"],
        ),
        (
            "[link]\ntelemetry_rate_hz = 10.0",
            &["link.telemetry_rate_hz", "50 Hz"],
        ),
        (
            "[link]\ntelemetry_rate_hz = \"fast\"",
            &["telemetry_rate_hz", "invalid type"],
        ),
        (
            "[link]\ncommand_retries = 0",
            &["link.command_retries", "≥ 1"],
        ),
        (
            "[link]\ncommand_retries = -1",
            &["command_retries", "invalid value"],
        ),
        (
            "[link]\nsetpoint_warmup_s = 0.5",
            &["link.setpoint_warmup_s", "1 s"],
        ),
        (
            "[link]\ndt_min_ms = 120.0",
            &["link.dt_min_ms", "link.dt_max_ms"],
        ),
        ("[mission]\naltitude = -1.0", &["mission.altitude", "> 0"]),
        ("[mission]\nclimb_s = 0.0", &["mission.climb_s", "> 0"]),
        ("[mission]\nend = \"crash\"", &["unknown variant", "crash"]),
        ("[mission]\ntrajectory = \"nowhere.csv\"", &["nowhere.csv"]),
        (
            "[geofence]\nmin = [0.0, 0.0, 0.0]\nmax = [0.0, 1.0, 1.0]",
            &["geofence.min", "geofence.max"],
        ),
        ("connect = \"udp:1\"", &["udp:1"]),
        ("time_scale = 0.0", &["time_scale", "> 0"]),
        ("[control]\nrate_hz = -50.0", &["control.rate_hz", "> 0"]),
    ];
    for (toml, needles) in cases {
        let msg = bridge_rejects(toml, needles);
        println!("{toml:?} → {msg}");
    }
    println!("{} invalid bridge configs rejected", cases.len());
}

#[test]
fn invalid_sim_configs_are_rejected_naming_key_and_reason() {
    let cases: &[(&str, &[&str])] = &[
        ("bogus = 1", &["unknown field", "bogus"]),
        ("[sim]\nbogus = 1", &["unknown field", "bogus"]),
        ("[sim]\nsysid = 0", &["sysid", "1..=255"]),
        ("[sim]\nsysid = 300", &["sysid", "invalid value"]),
        ("[sim]\nmode = \"ACRO\"", &["unknown variant", "ACRO"]),
        ("[sim.vehicle]\ntau = -0.05", &["tau", "> 0"]),
        (
            "[sim.vehicle]\nhover_thrust = 1.5",
            &["hover_thrust", "(0, 1]"],
        ),
        ("[sim.vehicle]\ndt = 0.1", &["dt", "(0, 0.02]"]),
        ("[sim.vehicle.params]\nmass = -2.0", &["mass"]),
        (
            "[sim.px4]\nCOM_OF_LOSS_T = -1.0",
            &["COM_OF_LOSS_T", "0..60"],
        ),
        ("[sim.px4]\nCOM_OBL_RC_ACT = 9", &["COM_OBL_RC_ACT", "0..7"]),
        (
            "[sim.px4]\nMPC_THR_HOVER = 0.0",
            &["MPC_THR_HOVER", "(0, 1]"],
        ),
        (
            "[sim]\nposition_control_rate_hz = 5.0",
            &["position_control_rate_hz"],
        ),
        (
            "[sim.telemetry]\nFOO = 10.0",
            &["telemetry.FOO", "not a streamed message"],
        ),
        ("[server]\nspeed = 0.0", &["server.speed", "> 0"]),
        ("[server]\nbind = \"nowhere\"", &["bind", "invalid"]),
    ];
    for (toml, needles) in cases {
        let msg = sim_rejects(toml, needles);
        println!("{toml:?} → {msg}");
    }
    println!("{} invalid sim configs rejected", cases.len());
}

/// The sim's position-control gains, limits and disturbance parameters, with the full key path.
#[test]
fn sim_position_control_gains_are_validated() {
    let cases: &[(&str, &[&str])] = &[
        (
            "[sim.position_control]\nxy_p = -1.0",
            &["sim.position_control.xy_p", "> 0", "-1"],
        ),
        (
            "[sim.position_control]\nz_vel_i = -0.1",
            &["sim.position_control.z_vel_i", ">= 0"],
        ),
        (
            "[sim.position_control]\ntilt_max_deg = 120.0",
            &["sim.position_control.tilt_max_deg", "90"],
        ),
        (
            "[sim.position_control]\nthr_min = 0.9\nthr_max = 0.5",
            &["thr_min", "thr_max"],
        ),
        (
            "[sim.disturbance]\nkind = \"constant\"",
            &["disturbance", "force"],
        ),
        (
            "[sim.disturbance]\nkind = \"gusts\"\nseed = 1\nrms = 1.0\nmax_freq_hz = 0.01",
            &["sim.disturbance.max_freq_hz", "0.05"],
        ),
        (
            "[sim.disturbance]\nkind = \"gusts\"\nseed = 1\nrms = -1.0\nmax_freq_hz = 1.0",
            &["sim.disturbance.rms", ">= 0"],
        ),
        ("[sim.vehicle]\ntau = 0.0", &["sim.vehicle.tau", "> 0"]),
        (
            "[sim.vehicle.params]\nmass = -1.0",
            &["sim.vehicle.params.mass", "> 0"],
        ),
    ];
    for (toml, needles) in cases {
        let msg = sim_rejects(toml, needles);
        println!("{toml:?} → {msg}");
    }
}

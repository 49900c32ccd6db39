//! `configs/sim.toml` documents every key of adp-sim's config file (`FileConfig`: `[server]`,
//! `[sim]` and its tables): a key added to a config type and not to the file fails here. The
//! bridge's `configs/bridge.toml`: `tests/config_keys.rs`.

// The parser is the bridge's test helper, included as a file: adp-sim never depends on
// adp-bridge, and one parser decides for both files what "documented" means.
#[path = "../../tests/util/doc_keys.rs"]
mod doc_keys;

use adp_sim::config::FileConfig;
use doc_keys::{key_paths, undocumented};
use std::path::Path;

fn sim_toml() -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/sim.toml");
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("reading {}: {e}", p.display()))
}

fn file_default() -> serde_json::Value {
    serde_json::to_value(FileConfig::default()).expect("FileConfig serializes")
}

#[test]
fn config_keys_every_sim_key_is_in_configs_sim_toml() {
    let keys = key_paths(&file_default());
    for k in [
        "server.bind",
        "sim.vehicle.px4.wn",
        "sim.px4.MPC_THR_HOVER",
        "sim.telemetry",
    ] {
        assert!(
            keys.contains(k),
            "FileConfig's key paths lack {k}: {keys:?}"
        );
    }
    let missing = undocumented(&file_default(), &sim_toml());
    assert!(
        missing.is_empty(),
        "configs/sim.toml does not list {} key(s) of FileConfig: {missing:?}; add each under its \
         [table] with its default and a one-line comment (commented out if it has no default)",
        missing.len()
    );
}

#[test]
fn config_keys_a_key_removed_from_sim_toml_is_reported() {
    let text = sim_toml();
    let cut: String = text
        .lines()
        .filter(|l| !l.starts_with("xy_vel_d =") && !l.starts_with("# MPC_THR_HOVER ="))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_ne!(cut, text, "the lines to remove are in configs/sim.toml");
    assert_eq!(
        undocumented(&file_default(), &cut),
        vec![
            "sim.position_control.xy_vel_d".to_string(),
            "sim.px4.MPC_THR_HOVER".to_string()
        ]
    );
}

/// The file says it lists every option "with its default": it parses to `FileConfig::default()`
/// exactly (a default changed in the code and not in the file fails).
#[test]
fn config_keys_sim_toml_is_the_defaults() {
    let cfg = FileConfig::parse(&sim_toml()).expect("configs/sim.toml parses");
    assert_eq!(cfg, FileConfig::default());
}

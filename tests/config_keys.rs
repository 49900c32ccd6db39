//! `configs/bridge.toml` documents every key of the bridge's config (`RawConfig`, its sections
//! and the controller's `[controller.critic]`, `[controller.adp2]`): a key added to a config
//! type and not to the file fails here. adp-sim's `configs/sim.toml`: `sim/tests/config_keys.rs`.

use std::path::Path;

use adp_bridge::app::RawConfig;

use crate::util::doc_keys::{documented_keys, key_paths, undocumented};

fn bridge_toml() -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/bridge.toml");
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("reading {}: {e}", p.display()))
}

fn raw_default() -> serde_json::Value {
    serde_json::to_value(RawConfig::default()).expect("RawConfig serializes")
}

#[test]
fn config_keys_every_bridge_key_is_in_configs_bridge_toml() {
    let keys = key_paths(&raw_default());
    // The walk reaches the nested tables: a sanity check on the walk, not on the file.
    for k in [
        "connect",
        "link.stale_telemetry_ms",
        "controller.critic.eps",
        "controller.adp2.f2",
    ] {
        assert!(keys.contains(k), "RawConfig's key paths lack {k}: {keys:?}");
    }
    let missing = undocumented(&raw_default(), &bridge_toml());
    assert!(
        missing.is_empty(),
        "configs/bridge.toml does not list {} key(s) of RawConfig: {missing:?}; add each under \
         its [table] with its default and a one-line comment (commented out if it has no default)",
        missing.len()
    );
}

#[test]
fn config_keys_a_key_removed_from_bridge_toml_is_reported() {
    let text = bridge_toml();
    // Drop one set key and one commented-out one: both must be reported, by their full path.
    let cut: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("eps =") && !l.starts_with("# duration_s ="))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_ne!(cut, text, "the lines to remove are in configs/bridge.toml");
    assert_eq!(
        undocumented(&raw_default(), &cut),
        vec![
            "controller.critic.eps".to_string(),
            "mission.duration_s".to_string()
        ]
    );
}

#[test]
fn config_keys_documented_keys_reads_tables_and_commented_keys() {
    let keys = documented_keys(
        "top = 1\n# opt = \"x\"   # a comment\n[a.b]   # table comment\nk = [1, 2]\n  # (prose = not a key)\n#   c = 2\n# prose line\n",
    );
    let want = ["a.b", "a.b.c", "a.b.k", "opt", "top"];
    assert_eq!(keys.into_iter().collect::<Vec<_>>(), want);
}

/// The file says "the values below are the defaults": the set keys parse to
/// `RawConfig::default()` exactly (a default changed in the code and not in the file fails).
#[test]
fn config_keys_bridge_toml_is_the_defaults() {
    let raw = RawConfig::from_toml(&bridge_toml()).expect("configs/bridge.toml parses");
    assert_eq!(raw, RawConfig::default());
}

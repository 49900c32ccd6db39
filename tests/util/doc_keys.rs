//! Every config key documented: the key paths of a config type (from its serialized default)
//! against the keys a documented TOML file names, set or commented out. Plain std + serde_json,
//! so adp-sim's tests include this file too (`sim/tests/config_keys.rs`, `#[path]`) without
//! depending on adp-bridge.

use std::collections::BTreeSet;

/// Every key path (`a.b.c`) of a serialized config: one per leaf. `null` (an `Option` left
/// unset by default) is a leaf, so optional keys count; so is a table that is empty by default
/// (a map such as `[sim.telemetry]`).
pub fn key_paths(value: &serde_json::Value) -> BTreeSet<String> {
    fn walk(prefix: &str, v: &serde_json::Value, out: &mut BTreeSet<String>) {
        match v {
            serde_json::Value::Object(m) if !m.is_empty() => {
                for (k, child) in m {
                    let path = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&path, child, out);
                }
            }
            _ => {
                out.insert(prefix.to_string());
            }
        }
    }
    let mut out = BTreeSet::new();
    walk("", value, &mut out);
    out
}

/// A bare TOML key (`[A-Za-z0-9_-]+`) at the start of `s`, followed by `=`.
fn bare_key(s: &str) -> Option<&str> {
    let end = s
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '-'))
        .unwrap_or(s.len());
    let (key, rest) = s.split_at(end);
    (!key.is_empty() && rest.trim_start().starts_with('=')).then_some(key)
}

/// Every key path a documented TOML file names: each `[table]` header, and each `key = …`
/// line under it, also when commented out (`# key = …`: an optional key shown with its
/// default or an example).
pub fn documented_keys(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut table = String::new();
    for line in text.lines() {
        let s = line.trim_start();
        let uncommented = s.strip_prefix('#').map(str::trim_start);
        // A table header, or a commented-out example of one (`# [[sim.estimator_resets]]`).
        if let Some(t) = table_header(s).or_else(|| uncommented.and_then(table_header)) {
            table = t;
            out.insert(table.clone());
            continue;
        }
        if s.starts_with('[') {
            continue;
        }
        let s = uncommented.unwrap_or(s);
        if let Some(key) = bare_key(s) {
            out.insert(if table.is_empty() {
                key.to_string()
            } else {
                format!("{table}.{key}")
            });
        }
    }
    out
}

/// The table a header line names: `[a.b]` or `[[a.b]]` (an array of tables), alone on its line
/// but for a trailing comment.
fn table_header(s: &str) -> Option<String> {
    let (open, close) = if s.starts_with("[[") {
        ("[[", "]]")
    } else {
        ("[", "]")
    };
    let rest = s.strip_prefix(open)?;
    let end = rest.find(close)?;
    let after = rest[end + close.len()..].trim_start();
    (after.is_empty() || after.starts_with('#')).then(|| rest[..end].trim().to_string())
}

/// The key paths of `value` that `text` does not name.
pub fn undocumented(value: &serde_json::Value, text: &str) -> Vec<String> {
    let documented = documented_keys(text);
    key_paths(value)
        .into_iter()
        .filter(|k| !documented.contains(k))
        .collect()
}

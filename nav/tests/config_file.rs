//! configs/nav.toml is the documented default config: it must parse, equal
//! the serde defaults, and spell out every key (so it never drifts from the
//! code or silently leans on a default).
use lpnav_nav::NavConfig;
use std::collections::BTreeSet;
use std::path::PathBuf;

fn config_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs/nav.toml")
}

/// Every dotted key path in a TOML value; array-of-table entries are indexed.
fn key_paths(value: &toml::Value, prefix: &str, out: &mut BTreeSet<String>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                out.insert(path.clone());
                key_paths(v, &path, out);
            }
        }
        toml::Value::Array(a) if a.iter().all(toml::Value::is_table) => {
            for (i, v) in a.iter().enumerate() {
                key_paths(v, &format!("{prefix}[{i}]"), out);
            }
        }
        _ => {}
    }
}

#[test]
fn nav_toml_equals_the_defaults() {
    let cfg = NavConfig::load(config_path()).expect("configs/nav.toml loads");
    assert_eq!(cfg, NavConfig::default());
}

#[test]
fn nav_toml_spells_out_every_key() {
    let text = std::fs::read_to_string(config_path()).expect("configs/nav.toml readable");
    let file: toml::Value = toml::from_str(&text).expect("valid TOML");
    let defaults = toml::Value::try_from(NavConfig::default()).expect("defaults serialise");
    let (mut in_file, mut in_code) = (BTreeSet::new(), BTreeSet::new());
    key_paths(&file, "", &mut in_file);
    key_paths(&defaults, "", &mut in_code);
    let missing: Vec<_> = in_code.difference(&in_file).collect();
    let extra: Vec<_> = in_file.difference(&in_code).collect();
    assert!(missing.is_empty() && extra.is_empty(), "missing from nav.toml: {missing:?}; unknown: {extra:?}");
}

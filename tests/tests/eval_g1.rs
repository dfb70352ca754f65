//! `lpnav eval` on the G1 body: the same command as on the proxy, with the
//! MuJoCo G1 walked by a backbone checkpoint (here an untrained one: the
//! robot falls, T1 never succeeds and the tables must say so, not fail).
use lpnav_model::{BackboneActorCritic, BackboneConfig, NamedState};
use lpnav_tests::repo_root;
use std::process::Command;

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");

#[test]
fn eval_runs_end_to_end_on_the_g1_body() {
    let dir = tempfile::tempdir().expect("tempdir");
    tch::manual_seed(11);
    let cfg = BackboneConfig { obs_layout: lpnav_deploy::weights::runtime_layout(), ..Default::default() };
    let weights = dir.path().join("backbone.safetensors");
    BackboneActorCritic::new(cfg, tch::Device::Cpu).expect("backbone").save_safetensors(&weights, "backbone", 1).expect("write");
    let out_dir = dir.path().join("eval-g1");
    let out = Command::new(DRIVER)
        .current_dir(repo_root())
        .args(["eval", "--config", "configs/eval/smoke.toml", "--body", "g1", "--backbone"])
        .arg(&weights)
        .args(["--episodes", "2", "--envs", "2", "--out"])
        .arg(&out_dir)
        .output()
        .expect("run lpnav eval");
    let log = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "lpnav eval --body g1 failed:\n{log}");
    let records = lpnav_report::read_records_jsonl(out_dir.join("episodes.jsonl")).expect("records");
    assert!(!records.is_empty());
    assert!(records.iter().all(|r| r.body == "g1"), "every episode ran on the G1");
    let tables = std::fs::read_to_string(out_dir.join("tables.md")).expect("tables.md");
    assert!(tables.contains("Table II") && tables.contains("Table III"), "{tables}");
    assert!(out_dir.join("config.toml").is_file(), "resolved config next to the results");
    // An untrained backbone cannot walk the routes: the calibration row says so.
    assert!(tables.contains("T1 never succeeded") || records.iter().any(|r| r.result.success()), "{tables}");
}

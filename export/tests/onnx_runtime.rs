//! `lpnav export` checked by onnxruntime (the project venv's, pinned in
//! scripts/setup.sh): on 200 observations recorded from a MuJoCo rollout of
//! the G1, the ONNX policy gives tch's deterministic actions within 1e-5,
//! and deploy.yaml parses (PyYAML) to the simulator's own joint tables.
//! Skips the Python half with a notice when the venv is absent.
use lpnav_model::{ActorCritic, BackboneActorCritic, BackboneConfig, NamedState, NormalizerConfig};
use lpnav_sim::env::{EnvConfig, VecEnv};
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

const ROWS: usize = 200;

/// The project venv's python (onnxruntime is pinned there by
/// `LPNAV_PYTHON=1 scripts/setup.sh`, which `scripts/test.sh` runs); its
/// absence fails the test instead of passing it unchecked.
fn python() -> PathBuf {
    let path = std::env::var_os("LPNAV_PYTHON_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.deps/pyvenv/bin/python"));
    assert!(path.exists(), "the project venv's python is missing at {}: run `LPNAV_PYTHON=1 scripts/setup.sh`", path.display());
    path
}

fn write_f32(path: &Path, values: &[f32]) {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, bytes).expect("write f32 file");
}

fn tensor_rows(values: &[f32], cols: usize) -> Tensor {
    Tensor::from_slice(values).reshape([(values.len() / cols) as i64, cols as i64])
}

/// A backbone with random weights whose normaliser holds the statistics of
/// its own rollout, and the 200 actor observations of that rollout.
fn rollout_network(cfg: &EnvConfig, ray_normalizer: Option<NormalizerConfig>) -> (BackboneActorCritic, Vec<f32>) {
    lpnav_model::runtime::set_threads(1).expect("threads");
    tch::manual_seed(11);
    let config =
        BackboneConfig { obs_layout: lpnav_deploy::weights::runtime_layout(), ray_normalizer, ..Default::default() };
    let mut net = BackboneActorCritic::new(config, Device::Cpu).expect("network");
    // Larger action means than a fresh network's (its output layer may start
    // scaled down to ~0.01): the comparison must see actions of useful size.
    let mut state = net.state_dict().expect("state");
    let mean = state.get("actor.mean.weight").expect("mean weight").clone();
    let scaled: Vec<f32> = mean.to_f32_vec().iter().map(|w| w * 50.0).collect();
    state.insert("actor.mean.weight", lpnav_model::HostTensor::f32(mean.shape.clone(), scaled));
    net.load_state_dict(&state).expect("load scaled");
    let model = lpnav_sim::scene::load_training_model(cfg.obstacle_pool, &lpnav_sim::scene::default_cache_dir())
        .expect("training model");
    let mut env = VecEnv::new(&model, cfg, 1).expect("env");
    let (obs_dim, critic_dim) = (net.dims().obs, net.dims().critic_obs);
    let (mut obs, mut critic) = (Vec::with_capacity(ROWS * obs_dim), Vec::with_capacity(ROWS * critic_dim));
    for _ in 0..ROWS {
        obs.extend_from_slice(&env.obs);
        critic.extend_from_slice(&env.critic_obs);
        // Sampled actions: the robot moves, so the rows differ.
        let act = net.act(&tensor_rows(&env.obs, obs_dim), &tensor_rows(&env.critic_obs, critic_dim));
        let action = lpnav_model::to_f32_vec(&act.action).expect("action");
        env.step(&action).expect("step");
    }
    net.update_normalizers(&tensor_rows(&obs, obs_dim), &tensor_rows(&critic, critic_dim)).expect("normaliser");
    (net, obs)
}

/// Exports `net` to `dir/export`, has onnxruntime run its policy.onnx on
/// `obs` next to tch's actions from the weights as deploy loads them, checks
/// they agree to 1e-5 and returns the check script's JSON report.
fn export_and_check(net: &BackboneActorCritic, obs: &[f32], cfg: &EnvConfig, dir: &Path) -> serde_json::Value {
    let weights = dir.join("backbone.safetensors");
    net.save_safetensors(&weights, "backbone", 42).expect("save weights");
    let out = dir.join("export");
    let summary = lpnav_export::export(&weights, &out, cfg).expect("export");
    println!("{summary}");
    assert_eq!(summary.version, 42);
    assert!(out.join("policy.onnx").is_file() && out.join("deploy.yaml").is_file());

    let (loaded, _) = lpnav_deploy::weights::load_backbone(&weights).expect("load");
    let (obs_dim, action_dim) = (loaded.dims().obs, loaded.dims().action);
    let actions = loaded.act_deterministic(&tensor_rows(&obs, obs_dim)).to_kind(Kind::Float);
    let actions = lpnav_model::to_f32_vec(&actions).expect("actions");
    write_f32(&out.join("obs.f32"), &obs);
    write_f32(&out.join("tch_actions.f32"), &actions);

    let python = python();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_onnx.py");
    let run = std::process::Command::new(&python)
        .arg(&script)
        .arg(&out)
        .args([ROWS.to_string(), obs_dim.to_string(), action_dim.to_string()])
        .output()
        .expect("run python");
    assert!(run.status.success(), "onnxruntime check failed: {}", String::from_utf8_lossy(&run.stderr));
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).expect("json from the check");
    println!(
        "onnxruntime: inputs {} outputs {} max |diff| batched {} single-row {} (max |action| {})",
        v["inputs"], v["outputs"], v["max_abs_diff_batched"], v["max_abs_diff_single"], v["max_abs_action"]
    );
    assert_eq!(v["inputs"], serde_json::json!([["obs", ["batch", 289], "tensor(float)"]]));
    assert_eq!(v["outputs"], serde_json::json!([["actions", ["batch", 29], "tensor(float)"]]));
    assert_eq!(v["producer"], "lpnav-export");
    assert_eq!(v["metadata"]["lpnav.version"], "42");
    for key in ["max_abs_diff_batched", "max_abs_diff_single"] {
        let diff = v[key].as_f64().expect("diff");
        assert!(diff <= 1e-5, "{key} = {diff} > 1e-5");
    }
    // A meaningful comparison: the actions are not all ~0.
    assert!(v["max_abs_action"].as_f64().expect("max action") > 0.05, "{}", v["max_abs_action"]);
    v
}

#[test]
fn a_ray_normaliser_is_folded_into_the_onnx_graph_too() {
    let cfg = EnvConfig::default();
    let ray_norm = NormalizerConfig { epsilon: 1.0, clip: 10.0 };
    let (net, obs) = rollout_network(&cfg, Some(ray_norm));
    assert_eq!(net.ray_normalizer().map(|n| n.count()), Some(ROWS as f64));
    let dir = tempfile::tempdir().expect("tempdir");
    let v = export_and_check(&net, &obs, &cfg, dir.path());
    assert_eq!(v["inputs"], serde_json::json!([["obs", ["batch", 289], "tensor(float)"]]));
}

#[test]
fn onnxruntime_gives_tchs_actions_and_deploy_yaml_has_the_sims_tables() {
    let cfg = EnvConfig::default();
    let (net, obs) = rollout_network(&cfg, None);
    assert_eq!(net.actor_normalizer().count(), ROWS as f64);
    let dir = tempfile::tempdir().expect("tempdir");
    let v = export_and_check(&net, &obs, &cfg, dir.path());

    // deploy.yaml says what the simulator trains with.
    let d = &v["deploy"];
    let tables = lpnav_export::deploy_yaml::RobotTables::from_sim(&cfg).expect("tables");
    let floats = |x: &serde_json::Value| -> Vec<f64> { x.as_array().expect("list").iter().map(|v| v.as_f64().expect("number")).collect() };
    let names: Vec<String> = d["joint_names"].as_array().expect("names").iter().map(|n| n.as_str().expect("str").to_string()).collect();
    assert_eq!(names, tables.joint_names);
    assert_eq!(names.len(), 29);
    lpnav_deploy::unitree::check_motor_order(&names).expect("Unitree motor order");
    assert_eq!(d["joint_ids_map"], serde_json::json!((0..29).collect::<Vec<_>>()));
    // serde_json's default float parser may be 1 ulp off (no float_roundtrip):
    // equal to 1e-12 relative is equal here.
    let same = |what: &str, got: Vec<f64>, want: &[f64]| {
        assert_eq!(got.len(), want.len(), "{what}");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= 1e-12 * w.abs().max(1.0), "{what}[{i}]: {g} in deploy.yaml, {w} in the sim");
        }
    };
    same("stiffness", floats(&d["stiffness"]), &tables.stiffness);
    same("damping", floats(&d["damping"]), &tables.damping);
    same("default_joint_pos", floats(&d["default_joint_pos"]), &tables.default_joint_pos);
    let action = &d["actions"]["JointPositionAction"];
    same("scale", floats(&action["scale"]), &tables.action_scale);
    same("offset", floats(&action["offset"]), &tables.default_joint_pos);
    assert_eq!(d["step_dt"].as_f64(), Some(cfg.physics_dt * f64::from(cfg.decimation)));
    assert_eq!(d["sim_dt"].as_f64(), Some(cfg.physics_dt));
    assert_eq!(d["decimation"].as_u64(), Some(u64::from(cfg.decimation)));
    let layout = lpnav_sim::obs::backbone_actor();
    let terms = d["observations"].as_object().expect("observations");
    // serde_json keeps the file's order (preserve_order is off: compare as sets + sizes).
    assert_eq!(terms.len(), layout.terms.len());
    for t in &layout.terms {
        let entry = &terms[t.name];
        assert_eq!(entry["size"].as_u64(), Some(t.size as u64), "{}", t.name);
        assert_eq!(entry["scale"].as_array().map(Vec::len), Some(t.size), "{}", t.name);
    }
    assert_eq!(terms["gait_phase"]["params"]["period"].as_f64().map(|p| p as f32), Some(cfg.gait_period_s));
    assert_eq!(d["policy"]["input"], "obs");
    assert_eq!(d["policy"]["output"], "actions");
    assert_eq!(d["policy"]["opset"].as_i64(), Some(lpnav_export::onnx::OPSET));
}

#[test]
fn foreign_or_corrupt_weights_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let cfg = EnvConfig::default();

    // Another observation layout: refused with the differing term.
    tch::manual_seed(1);
    let config = BackboneConfig { obs_layout: "backbone_actor:v1:other=289|backbone_critic:v1:x=371".into(), ..Default::default() };
    let foreign = BackboneActorCritic::new(config, Device::Cpu).expect("network");
    let path = dir.path().join("foreign.safetensors");
    foreign.save_safetensors(&path, "backbone", 1).expect("save");
    let err = lpnav_export::export(&path, &out, &cfg).expect_err("foreign layout refused").to_string();
    assert!(err.contains("foreign.safetensors") && err.contains("layout mismatch"), "{err}");

    // Not a safetensors file at all.
    let corrupt = dir.path().join("corrupt.safetensors");
    std::fs::write(&corrupt, b"not weights").expect("write");
    let err = lpnav_export::export(&corrupt, &out, &cfg).expect_err("corrupt refused").to_string();
    assert!(err.contains("corrupt.safetensors"), "{err}");
    assert!(!out.join("policy.onnx").exists(), "nothing written on failure");

    // A bad [env] in the config names the file.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[env]\nphysics_dt = \"fast\"\n").expect("write");
    let err = lpnav_export::read_env_config(&bad).expect_err("bad config").to_string();
    assert!(err.contains("bad.toml") && err.contains("[env]"), "{err}");
}

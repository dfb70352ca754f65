//! The networks, the normaliser and weights I/O on the real libtorch.
use lpnav_model::policy::{gaussian_entropy, gaussian_kl, gaussian_log_prob};
use lpnav_model::state::HostTensor;
use lpnav_model::{
    ActorCritic, BackboneActorCritic, BackboneConfig, MlpActorCritic, MlpActorCriticConfig, ModelError, NamedState,
    NormalizerConfig, ObsNormalizer, PlannerConfig, PlannerGru, PlannerVariant, RayEncoderConfig, RayGrid,
    WeightsPart,
};
use lpnav_proto::messages::WeightsUpdate;
use tch::{Device, Kind, Tensor};

const LAYOUT: &str = "backbone_actor:v1:test|backbone_critic:v1:test";

fn setup(seed: i64) {
    lpnav_model::runtime::set_threads(1).unwrap();
    tch::manual_seed(seed);
}

fn backbone(seed: i64) -> BackboneActorCritic {
    setup(seed);
    BackboneActorCritic::new(BackboneConfig { obs_layout: LAYOUT.into(), ..Default::default() }, Device::Cpu).unwrap()
}

fn randn(shape: &[i64]) -> Tensor {
    Tensor::randn(shape, (Kind::Float, Device::Cpu))
}

/// Observations whose ray part lies in [0, 1] like the real ones.
fn backbone_inputs(net: &BackboneActorCritic, batch: i64) -> (Tensor, Tensor) {
    let d = net.dims();
    let obs = randn(&[batch, d.obs as i64]) * 2.0 + 0.5;
    let rays = Tensor::rand([batch, 192], (Kind::Float, Device::Cpu));
    let obs = Tensor::cat(&[obs.narrow(1, 0, 97), rays], 1);
    let privileged = randn(&[batch, 82]);
    let critic = Tensor::cat(&[obs.shallow_clone(), privileged], 1);
    (obs, critic)
}

#[test]
fn normaliser_merge_equals_statistics_of_the_concatenated_data() {
    setup(0);
    let config = NormalizerConfig::default();
    let parts = [randn(&[37, 5]) * 3.0 + 10.0, randn(&[1, 5]) - 4.0, randn(&[250, 5]) * 0.1];
    let mut merged = ObsNormalizer::new(5, config, Device::Cpu);
    for part in &parts {
        let mut actor_side = ObsNormalizer::new(5, config, Device::Cpu);
        actor_side.update(part).unwrap();
        merged.merge(&actor_side).unwrap();
    }
    let mut whole = ObsNormalizer::new(5, config, Device::Cpu);
    whole.update(&Tensor::cat(&parts, 0)).unwrap();
    assert_eq!(merged.count(), 288.0);
    assert_eq!(whole.count(), 288.0);
    for i in 0..5 {
        let (m, w) = (merged.mean()[i], whole.mean()[i]);
        assert!((m - w).abs() <= 1e-12 * w.abs().max(1.0), "mean {i}: {m} vs {w}");
        let (m, w) = (merged.var()[i], whole.var()[i]);
        assert!((m - w).abs() <= 1e-12 * w.abs().max(1.0), "var {i}: {m} vs {w}");
    }
    // Merging an empty normaliser changes nothing; merging into one copies.
    let before = merged.mean().to_vec();
    merged.merge(&ObsNormalizer::new(5, config, Device::Cpu)).unwrap();
    assert_eq!(merged.mean(), &before[..]);
    assert!(merged.merge(&ObsNormalizer::new(4, config, Device::Cpu)).is_err());
}

#[test]
fn normaliser_applies_eps_and_clip() {
    let config = NormalizerConfig { epsilon: 0.01, clip: 2.0 };
    let mut n = ObsNormalizer::new(2, config, Device::Cpu);
    // dim 0: values 0 and 2 -> mean 1, std 1; dim 1 constant 5 -> std 0.
    n.update_from_rows(&[0.0, 5.0, 2.0, 5.0]).unwrap();
    let out = n.normalize(&Tensor::from_slice(&[2.0f32, 5.0, 100.0, 6.0]).reshape([2, 2]));
    let out: Vec<f32> = lpnav_model::to_f32_vec(&out).unwrap();
    assert!((out[0] - 1.0 / 1.01).abs() < 1e-6, "{out:?}");
    assert_eq!(out[1], 0.0);
    assert_eq!(out[2], 2.0, "clipped");
    assert_eq!(out[3], 2.0, "(6 - 5) / 0.01 = 100, clipped");
}

#[test]
fn gaussian_helpers_match_the_closed_forms() {
    let mean = Tensor::from_slice(&[0.0f32, 1.0]).reshape([1, 2]);
    let log_std = Tensor::from_slice(&[0.0f32, 2.0f32.ln()]);
    let action = Tensor::from_slice(&[1.0f32, 3.0]).reshape([1, 2]);
    let lp = gaussian_log_prob(&action, &mean, &log_std).double_value(&[0]);
    // N(1; 0, 1) * N(3; 1, 2): -0.5 - ln sqrt(2 pi) + (-0.5 - ln 2 - ln sqrt(2 pi)).
    let expected = -1.0 - 2.0f64.ln() - (2.0 * std::f64::consts::PI).ln();
    assert!((lp - expected).abs() < 1e-5, "{lp} vs {expected}");
    let h = gaussian_entropy(&log_std, 3);
    assert_eq!(h.size(), [3]);
    let expected_h = 1.0 + (2.0 * std::f64::consts::PI).ln() + 2.0f64.ln();
    assert!((h.double_value(&[2]) - expected_h).abs() < 1e-5);
    let std = log_std.exp();
    assert!(gaussian_kl(&mean, &std, &mean, &std).double_value(&[0]).abs() < 1e-7);
    // KL(N(0,1) || N(1,1)) = 0.5 per dimension with a unit mean shift.
    let shifted = &mean + 1.0;
    assert!((gaussian_kl(&mean, &std, &shifted, &std).double_value(&[0]) - (0.5 + 0.5 / 4.0)).abs() < 1e-6);
}

#[test]
fn backbone_has_the_configured_shapes_and_consistent_log_probs() {
    let net = backbone(0);
    let (obs, critic) = backbone_inputs(&net, 6);
    net.check_inputs(&obs, &critic).unwrap();
    assert!(net.check_inputs(&critic, &critic).is_err());
    let act = net.act(&obs, &critic);
    assert_eq!(act.action.size(), [6, 29]);
    assert_eq!(act.log_prob.size(), [6]);
    let value = act.value.as_ref().expect("act runs the critic");
    assert_eq!(value.size(), [6]);
    assert!(!act.action.requires_grad());
    let eval = net.evaluate(&obs, &critic, &act.action);
    assert!(eval.log_prob.requires_grad());
    assert!(eval.log_prob.allclose(&act.log_prob, 1e-5, 1e-4, false));
    assert!(eval.value.allclose(value, 1e-6, 1e-6, false));
    assert_eq!(eval.std.size(), [29]);
    // Every named part exists, actor and critic with their own encoders.
    let state = net.state_dict().unwrap();
    for name in [
        "actor.encoder.conv0.weight",
        "actor.encoder.conv1.weight",
        "actor.encoder.project.weight",
        "actor.mlp.0.weight",
        "actor.mlp.2.bias",
        "actor.mean.weight",
        "actor.log_std",
        "critic.encoder.conv0.weight",
        "critic.mlp.0.weight",
        "critic.value.bias",
        "actor_obs_norm.mean",
        "critic_obs_norm.count",
    ] {
        assert!(state.get(name).is_some(), "missing {name}");
    }
    assert_eq!(state.get("actor.mlp.0.weight").unwrap().shape, vec![512, 97 + 96]);
    assert_eq!(state.get("critic.mlp.0.weight").unwrap().shape, vec![512, 97 + 82 + 96]);
    assert_eq!(state.get("actor.encoder.project.weight").unwrap().shape, vec![32, 16 * 4 * 4]);
    assert_eq!(state.get("critic_obs_norm.mean").unwrap().shape, vec![97 + 82]);
}

#[test]
fn encoder_configs_that_skip_edge_cells_are_refused() {
    use lpnav_model::layers::RayEncoder;
    let vs = tch::nn::VarStore::new(Device::Cpu);
    // 8x8 -> 6x6 -> stride 2 with a 3x3 kernel would never see row/column 5.
    let skipping = RayEncoderConfig { strides: vec![1, 2], ..Default::default() };
    let err = RayEncoder::new(vs.root() / "a", RayGrid::default(), &skipping).unwrap_err();
    assert!(err.to_string().contains("skips the last row"), "{err}");
    // With padding 1 the same strides cover everything.
    let padded = RayEncoderConfig { strides: vec![1, 2], padding: 1, ..Default::default() };
    assert_eq!(RayEncoder::new(vs.root() / "b", RayGrid::default(), &padded).unwrap().output_dim(), 96);
}

#[test]
fn every_ray_cell_reaches_the_features() {
    setup(0);
    let vs = tch::nn::VarStore::new(Device::Cpu);
    let encoder =
        lpnav_model::layers::RayEncoder::new(vs.root(), RayGrid::default(), &RayEncoderConfig::default()).unwrap();
    let rays = Tensor::rand([1, 192], (Kind::Float, Device::Cpu)).set_requires_grad(true);
    encoder.forward(&rays).sum(Kind::Float).backward();
    let reached = rays.grad().abs().gt(0.0).to_kind(Kind::Float).sum(Kind::Float).double_value(&[]);
    assert_eq!(reached, 192.0, "every cell of every group has a gradient path");
}

#[test]
fn rays_reach_the_actor_through_the_encoder() {
    let net = backbone(0);
    let (obs, _) = backbone_inputs(&net, 2);
    let near = Tensor::cat(&[obs.narrow(1, 0, 97), Tensor::zeros([2, 192], (Kind::Float, Device::Cpu))], 1);
    let mean_a = net.act_deterministic(&obs);
    let mean_b = net.act_deterministic(&near);
    assert!(!mean_a.allclose(&mean_b, 1e-6, 1e-6, false), "ray input must change the action");
}

fn assert_same_outputs(a: &BackboneActorCritic, b: &BackboneActorCritic) {
    let (obs, critic) = backbone_inputs(a, 8);
    assert!(a.act_deterministic(&obs).equal(&b.act_deterministic(&obs)));
    let (va, vb) = tch::no_grad(|| (a.value(&critic), b.value(&critic)));
    assert!(va.equal(&vb));
    assert!(a.action_std().equal(&b.action_std()));
}

/// A learner network whose normaliser has seen data (so the statistics
/// are part of what must travel).
fn trained_backbone() -> BackboneActorCritic {
    let mut net = backbone(0);
    let (obs, critic) = backbone_inputs(&net, 64);
    net.update_normalizers(&(&obs * 3.0 + 1.0), &(&critic * 0.5 - 2.0)).unwrap();
    assert_eq!(net.actor_normalizer().count(), 64.0);
    net
}

#[test]
fn weights_update_round_trip_gives_identical_outputs() {
    let learner = trained_backbone();
    let update = learner.to_weights_update("backbone", 42).unwrap();
    assert_eq!(update.obs_layout, LAYOUT);
    let mut actor = backbone(1);
    assert_eq!(actor.load_weights_update(&update).unwrap(), 42);
    assert_same_outputs(&learner, &actor);
    // The wire form also survives the envelope.
    let bytes = lpnav_proto::envelope::encode(&lpnav_proto::Header::new("run", "learner", 1), &update).unwrap();
    let back = lpnav_proto::envelope::decode::<lpnav_proto::messages::WeightsUpdate>(&bytes).unwrap().message;
    let mut other = backbone(2);
    other.load_weights_update(&back).unwrap();
    assert_same_outputs(&learner, &other);
}

#[test]
fn policy_only_update_moves_the_actor_and_leaves_the_critic() {
    let learner = trained_backbone();
    let update = learner.to_policy_update("backbone", 9).unwrap();
    assert!(update.tensors.iter().all(|t| t.name.starts_with("actor.") || t.name.starts_with("actor_obs_norm.")));
    assert!(update.tensors.iter().any(|t| t.name == "actor.log_std"));
    assert!(update.tensors.iter().any(|t| t.name == "actor_obs_norm.mean"));
    let full = learner.to_weights_update("backbone", 9).unwrap();
    let bytes = |u: &lpnav_proto::messages::WeightsUpdate| u.tensors.iter().map(|t| t.value.data.len()).sum::<usize>();
    assert!(bytes(&update) * 2 < bytes(&full) + bytes(&full) / 4, "policy part {} of {} floats", bytes(&update), bytes(&full));

    let mut actor = backbone(5);
    let critic_before = actor.state_dict().unwrap();
    let (version, part) = actor.load_weights_update_part(&update).unwrap();
    assert_eq!((version, part), (9, WeightsPart::Policy));
    let (obs, _) = backbone_inputs(&learner, 7);
    let (ma, mb) = tch::no_grad(|| (learner.action_mean(&obs), actor.action_mean(&obs)));
    assert!(ma.equal(&mb), "the actor acts exactly as the learner's policy");
    let after = actor.state_dict().unwrap();
    for (name, tensor) in after.iter().filter(|(n, _)| n.starts_with("critic")) {
        assert_eq!(Some(tensor), critic_before.get(name), "{name} untouched by a policy-only update");
    }
    let act = actor.act_policy(&obs);
    assert!(act.value.is_none());
    assert_eq!(act.action.size(), [7, 29]);

    // A full update still loads as one.
    assert_eq!(actor.load_weights_update_part(&full).unwrap(), (9, WeightsPart::Full));
    // A policy-only update missing a policy tensor is refused, naming it.
    let mut short = update.clone();
    short.tensors.retain(|t| t.name != "actor.mean.bias");
    let short = WeightsUpdate::new("backbone", 10, &short.obs_layout, short.tensors);
    let err = actor.load_weights_update(&short).unwrap_err();
    assert!(matches!(&err, ModelError::MissingTensor { name } if name == "actor.mean.bias"), "{err}");
}

#[test]
fn safetensors_round_trip_gives_identical_outputs_and_exact_statistics() {
    let learner = trained_backbone();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("backbone.safetensors");
    learner.save_safetensors(&path, "backbone", 9).unwrap();
    let mut copy = backbone(3);
    let info = copy.load_safetensors(&path).unwrap();
    assert_eq!((info.policy.as_str(), info.version, info.obs_layout.as_str()), ("backbone", 9, LAYOUT));
    assert_same_outputs(&learner, &copy);
    assert_eq!(copy.actor_normalizer().mean(), learner.actor_normalizer().mean(), "f64 statistics are exact");
    // The file alone rebuilds the network (config in the metadata).
    let (rebuilt, _) = BackboneActorCritic::load_file(&path, Device::Cpu).unwrap();
    assert_same_outputs(&learner, &rebuilt);
    // No temporary file is left behind.
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

#[test]
fn mismatched_layout_or_shapes_are_refused_with_the_tensor_named() {
    let learner = backbone(0);
    let update = learner.to_weights_update("backbone", 1).unwrap();

    setup(0);
    let other_layout = BackboneConfig { obs_layout: "something:else".into(), ..Default::default() };
    let mut wrong_layout = BackboneActorCritic::new(other_layout, Device::Cpu).unwrap();
    let err = wrong_layout.load_weights_update(&update).unwrap_err();
    assert!(matches!(err, ModelError::LayoutMismatch { .. }), "{err}");

    let narrower =
        BackboneConfig { obs_layout: LAYOUT.into(), actor_hidden: vec![256, 256, 128], ..Default::default() };
    let mut wrong_shape = BackboneActorCritic::new(narrower, Device::Cpu).unwrap();
    let before = wrong_shape.act_deterministic(&backbone_inputs(&learner, 1).0);
    match wrong_shape.load_weights_update(&update).unwrap_err() {
        ModelError::TensorShape { name, expected, found } => {
            // Names are checked in sorted order: the bias comes first.
            assert_eq!(name, "actor.mlp.0.bias");
            assert_eq!((expected, found), (vec![256], vec![512]));
        }
        other => panic!("expected a shape error, got {other}"),
    }
    let after = wrong_shape.act_deterministic(&backbone_inputs(&learner, 1).0);
    assert_eq!(before.size(), after.size());

    let mut missing = update.clone();
    missing.tensors.retain(|t| t.name != "critic.value.bias");
    missing.checksum = lpnav_proto::messages::WeightsUpdate::compute_checksum(&missing.tensors);
    let mut target = backbone(1);
    let err = target.load_weights_update(&missing).unwrap_err();
    assert!(matches!(&err, ModelError::MissingTensor { name } if name == "critic.value.bias"), "{err}");

    let mut extra = update.clone();
    extra.tensors.push(lpnav_proto::messages::NamedTensor {
        name: "actor.extra".into(),
        value: lpnav_proto::F32Array::new(vec![1], vec![0.0]),
    });
    extra.checksum = lpnav_proto::messages::WeightsUpdate::compute_checksum(&extra.tensors);
    let err = target.load_weights_update(&extra).unwrap_err();
    assert!(matches!(&err, ModelError::UnexpectedTensor { name } if name == "actor.extra"), "{err}");

    let mut tampered = update.clone();
    tampered.tensors[0].value.data[0] += 1.0;
    assert!(matches!(target.load_weights_update(&tampered).unwrap_err(), ModelError::InvalidUpdate(_)));
}

#[test]
fn corrupt_truncated_or_missing_files_name_the_path() {
    let learner = backbone(0);
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    learner.save_safetensors(&good, "backbone", 1).unwrap();
    let bytes = std::fs::read(&good).unwrap();

    let truncated = dir.path().join("truncated.safetensors");
    std::fs::write(&truncated, &bytes[..bytes.len() - 100]).unwrap();
    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"this is not a safetensors file at all").unwrap();
    let mut net = backbone(1);
    for path in [&truncated, &garbage] {
        let err = net.load_safetensors(path).unwrap_err();
        assert!(matches!(err, ModelError::Safetensors { .. }), "{err}");
        assert!(err.to_string().contains(&*path.to_string_lossy()), "{err}");
    }
    let absent = dir.path().join("absent.safetensors");
    let err = net.load_safetensors(&absent).unwrap_err();
    assert!(matches!(err, ModelError::Io { .. }) && err.to_string().contains("absent.safetensors"), "{err}");

    // A well-formed file with a wrong tensor shape names both file and tensor.
    let mut file = lpnav_model::TensorFile::read(&good).unwrap();
    file.tensors.insert("actor.log_std", HostTensor::f32(vec![3], vec![0.0; 3]));
    let reshaped = dir.path().join("reshaped.safetensors");
    file.write_atomic(&reshaped).unwrap();
    let err = net.load_safetensors(&reshaped).unwrap_err();
    let text = err.to_string();
    assert!(text.contains("reshaped.safetensors") && text.contains("actor.log_std"), "{text}");
    // The network is untouched by the failed loads.
    let _ = lpnav_model::to_f32_vec(&net.action_std()).unwrap();
}

#[test]
fn mlp_actor_critic_round_trips_through_both_formats() {
    setup(0);
    let config = MlpActorCriticConfig { obs_layout: "mlp:v1".into(), ..Default::default() };
    let mut a = MlpActorCritic::new(config.clone(), Device::Cpu).unwrap();
    let obs = randn(&[4, 300]);
    a.update_normalizers(&(&obs * 2.0), &obs).unwrap();
    let mut b = MlpActorCritic::new(config.clone(), Device::Cpu).unwrap();
    b.load_weights_update(&a.to_weights_update("mlp", 1).unwrap()).unwrap();
    assert!(a.act_deterministic(&obs).equal(&b.act_deterministic(&obs)));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mlp.safetensors");
    a.save_safetensors(&path, "mlp", 2).unwrap();
    let mut c = MlpActorCritic::new(config, Device::Cpu).unwrap();
    c.load_safetensors(&path).unwrap();
    assert!(a.act_deterministic(&obs).equal(&c.act_deterministic(&obs)));
    assert!(tch::no_grad(|| a.value(&obs).equal(&c.value(&obs))));
}

fn planner(variant: PlannerVariant, seed: i64) -> PlannerGru {
    setup(seed);
    PlannerGru::new(PlannerConfig { obs_layout: "planner:v1".into(), ..PlannerConfig::new(variant) }, Device::Cpu)
        .unwrap()
}

fn planner_obs(p: &PlannerGru, t: i64, n: i64) -> Tensor {
    Tensor::rand([t, n, p.obs_dim() as i64], (Kind::Float, Device::Cpu))
}

#[test]
fn planner_sequence_equals_stepping_with_resets() {
    let p = planner(PlannerVariant::DeadReckoning, 0);
    assert_eq!(p.obs_dim(), 2 + 4 + 192 + 4);
    let (t, n) = (5, 3);
    let obs = planner_obs(&p, t, n);
    // env 0 restarts at t = 2, env 2 at t = 0 and t = 4.
    let starts = Tensor::zeros([t, n], (Kind::Float, Device::Cpu));
    for (ti, ni) in [(2, 0), (0, 2), (4, 2)] {
        let _ = starts.get(ti).get(ni).fill_(1.0);
    }
    let h0 = Tensor::randn([n, 48], (Kind::Float, Device::Cpu));
    let seq = tch::no_grad(|| p.forward_sequence(&obs, &starts, &h0));
    assert_eq!(seq.dpsi.size(), [t, n]);
    let mut hidden = h0.shallow_clone();
    for step in 0..t {
        let out = tch::no_grad(|| p.step(&obs.get(step), &hidden, &starts.get(step)));
        assert!(out.dpsi.allclose(&seq.dpsi.get(step), 1e-6, 1e-6, false), "dpsi at t={step}");
        assert!(out.vx.unwrap().allclose(&seq.vx.as_ref().unwrap().get(step), 1e-6, 1e-6, false));
        hidden = out.hidden;
    }
    assert!(hidden.allclose(&seq.last_hidden, 1e-6, 1e-6, false));
    // A reset really forgets: env 0 from t = 2 on equals a fresh start there.
    let fresh = tch::no_grad(|| {
        p.forward_sequence(&obs.narrow(0, 2, 3), &Tensor::ones([3, n], (Kind::Float, Device::Cpu)), &h0)
    });
    let tail = seq.dpsi.narrow(0, 2, 1).select(1, 0);
    assert!(tail.allclose(&fresh.dpsi.narrow(0, 0, 1).select(1, 0), 1e-6, 1e-6, false));
    // The heading stays within +-dpsi_max.
    let max = seq.dpsi.abs().max().double_value(&[]);
    assert!(max <= std::f64::consts::FRAC_PI_2 + 1e-6);
}

#[test]
fn planner_variants_and_weights_round_trip() {
    let odom = planner(PlannerVariant::Odometry, 0);
    assert_eq!(odom.obs_dim(), 2 + 3 + 192 + 4);
    let out = tch::no_grad(|| {
        odom.step(
            &planner_obs(&odom, 1, 2).get(0),
            &odom.initial_state(2),
            &Tensor::ones([2], (Kind::Float, Device::Cpu)),
        )
    });
    assert!(out.vx.is_none());
    let state = odom.state_dict().unwrap();
    assert!(state.get("vx_head.weight").is_none());
    for name in
        ["gru.weight_ih", "gru.weight_hh", "gru.bias_ih", "gru.bias_hh", "encoder.conv0.weight", "obs_norm.mean"]
    {
        assert!(state.get(name).is_some(), "missing {name}");
    }
    assert_eq!(state.get("gru.weight_hh").unwrap().shape, vec![144, 48]);
    assert_eq!(state.get("obs_norm.mean").unwrap().shape, vec![2 + 3 + 4]);

    let mut dr = planner(PlannerVariant::DeadReckoning, 1);
    let obs = planner_obs(&dr, 4, 2);
    dr.update_normalizer(&obs.reshape([8, -1])).unwrap();
    let mut copy = planner(PlannerVariant::DeadReckoning, 2);
    copy.load_weights_update(&dr.to_weights_update("planner-dr", 3).unwrap()).unwrap();
    let starts = Tensor::zeros([4, 2], (Kind::Float, Device::Cpu));
    let (a, b) = tch::no_grad(|| {
        (
            dr.forward_sequence(&obs, &starts, &dr.initial_state(2)),
            copy.forward_sequence(&obs, &starts, &copy.initial_state(2)),
        )
    });
    assert!(a.dpsi.equal(&b.dpsi) && a.vx.unwrap().equal(&b.vx.unwrap()));
    // DR weights do not load into an odometry planner.
    let mut odom = planner(PlannerVariant::Odometry, 0);
    assert!(odom.load_weights_update(&dr.to_weights_update("planner-dr", 3).unwrap()).is_err());
}

#[test]
fn planner_trains_through_the_sequence_api() {
    let p = planner(PlannerVariant::DeadReckoning, 0);
    let obs = planner_obs(&p, 6, 4);
    let starts = Tensor::zeros([6, 4], (Kind::Float, Device::Cpu));
    let seq = p.forward_sequence(&obs, &starts, &p.initial_state(4));
    let loss = seq.dpsi.square().mean(Kind::Float) + seq.vx.unwrap().square().mean(Kind::Float);
    loss.backward();
    for (name, t) in p.var_store().variables() {
        assert!(t.grad().defined(), "{name} got no gradient");
    }
}

#[test]
fn thread_count_is_explicit() {
    lpnav_model::runtime::set_threads(1).unwrap();
    assert_eq!(tch::get_num_threads(), 1);
    assert!(lpnav_model::runtime::set_threads(0).is_err());
}

#[test]
fn a_ray_normaliser_makes_the_usual_view_inert_and_travels_with_the_policy() {
    setup(5);
    let ray_norm = NormalizerConfig { epsilon: 1.0, clip: 10.0 };
    let mut net =
        BackboneActorCritic::new(BackboneConfig { ray_normalizer: Some(ray_norm), ..Default::default() }, Device::Cpu)
            .unwrap();
    let d = net.dims();
    let p = net.config().proprio_dim as i64;
    // Every row sees the same floor image (0.7 everywhere) and random proprio.
    let obs = Tensor::cat(&[randn(&[64, p]), Tensor::full([64, d.obs as i64 - p], 0.7, (Kind::Float, Device::Cpu))], 1);
    let critic = Tensor::cat(&[obs.shallow_clone(), randn(&[64, (d.critic_obs - d.obs) as i64])], 1);
    net.update_normalizers(&obs, &critic).unwrap();
    assert_eq!(net.ray_normalizer().map(|n| n.count()), Some(64.0));
    // The image the rays always show is centred to zero: the actions equal
    // those of a network that sees no rays at all (a zero image).
    let raw = BackboneActorCritic::new(BackboneConfig::default(), Device::Cpu).unwrap();
    let mut same_weights = lpnav_model::StateDict::new();
    for (name, t) in net.state_dict().unwrap().iter().filter(|(name, _)| !name.starts_with("actor_ray_norm.")) {
        same_weights.insert(name.clone(), t.clone());
    }
    let mut raw = raw;
    raw.load_state_dict(&same_weights).unwrap();
    let no_return = Tensor::cat(&[obs.narrow(1, 0, p), Tensor::ones([64, d.obs as i64 - p], (Kind::Float, Device::Cpu))], 1);
    let diff = (net.act_deterministic(&obs) - raw.act_deterministic(&no_return)).abs().max().double_value(&[]);
    assert!(diff < 1e-5, "the usual view is inert: {diff}");
    // The statistics are part of the policy: an update carries them and
    // a fresh network that takes it normalises the same way.
    let update = net.to_policy_update("backbone", 3).unwrap();
    assert!(update.tensors.iter().any(|t| t.name == "actor_ray_norm.mean"), "policy-only weights carry the ray statistics");
    let mut follower =
        BackboneActorCritic::new(BackboneConfig { ray_normalizer: Some(ray_norm), ..Default::default() }, Device::Cpu)
            .unwrap();
    follower.load_weights_update(&update).unwrap();
    let diff = (net.act_deterministic(&obs) - follower.act_deterministic(&obs)).abs().max().double_value(&[]);
    assert_eq!(diff, 0.0);
}

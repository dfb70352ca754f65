//! A policy loaded from its own weights message computes the same
//! log-probabilities as the original (what the learner's ratio relies on).
use lpnav_model::{ActorCritic, BackboneActorCritic, BackboneConfig, NamedState};
use tch::{Device, Kind, Tensor};

#[test]
fn wire_loaded_policy_matches_the_learner_bit_for_bit_enough() {
    tch::manual_seed(3);
    let cfg = BackboneConfig { obs_layout: "x".into(), ..Default::default() };
    let mut learner = BackboneActorCritic::new(cfg.clone(), Device::Cpu).unwrap();
    let obs = Tensor::rand([256, cfg.obs_dim() as i64], (Kind::Float, Device::Cpu)) * 3.0 - 1.0;
    let critic = Tensor::rand([256, cfg.critic_obs_dim() as i64], (Kind::Float, Device::Cpu)) * 3.0 - 1.0;
    // Move the normaliser away from its initial state, as training does.
    learner.update_normalizers(&obs, &critic).unwrap();
    let update = learner.to_weights_update("backbone", 1).unwrap();
    let mut actor = BackboneActorCritic::new(cfg, Device::Cpu).unwrap();
    actor.load_weights_update(&update).unwrap();
    let act = actor.act(&obs, &critic);
    let eval = learner.evaluate(&obs, &critic, &act.action);
    let diff = (&eval.log_prob - &act.log_prob).abs().max().double_value(&[]);
    assert!(diff < 1e-3, "log-prob mismatch between actor and learner: {diff}");
}
